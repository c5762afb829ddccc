"""Folders that appear only when complete: build in a hidden sibling, then move into place."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def staging_dir(final: Path) -> Path:
    """A new hidden folder beside `final` to build it in (`.NAME.partial-XXXX`)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))


def move_into_place(staging: Path, final: Path) -> None:
    """Make `staging` become `final`. An existing `final` is set aside first and deleted only
    after the new folder is in place, so at no moment is there no complete folder."""
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=final.parent))
        os.replace(final, old / final.name)
        os.replace(staging, final)
        shutil.rmtree(old)
    else:
        os.replace(staging, final)
