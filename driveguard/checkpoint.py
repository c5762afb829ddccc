"""Checkpoints: written atomically, read without running code, models rebuilt from what they say.

A checkpoint is a dict of tensors and plain values (numbers, strings, lists, dicts): the
model's and optimizer's state, the model's name and `model_args`, the step, the config and
the last metrics. It is read with `torch.load(weights_only=True)`, so a file that carries a
pickled object (which could run code as it is unpickled) is refused, not opened.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

LAST, BEST = "last.pt", "best.pt"


class CheckpointError(ValueError):
    """A file that is not a checkpoint this project can safely read."""


def save(obj: dict[str, Any], path: Path) -> None:
    """Write `obj` to `path` through a temporary file: an interrupted or failing write (a full
    disk, an OSError) leaves the previous checkpoint at `path` as it was."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """The checkpoint at `path`; CheckpointError names the file when it is not a safe, whole one."""
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as err:
        reason = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"{path} holds more than tensors and plain values ({reason}); it was not loaded, since "
            "unpickling it could run code. Load only checkpoints written by driveguard"
        ) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError) as err:
        if isinstance(err, FileNotFoundError):
            raise
        raise CheckpointError(
            f"{path} is not a readable checkpoint (truncated or not written by torch.save: "
            f"{str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__}); "
            "train it again or restore the file"
        ) from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "model_name" not in ckpt:
        raise CheckpointError(f"{path} is not a driveguard checkpoint (no model or model_name in it)")
    return ckpt


def find(run: Path, what: str, fix: str) -> Path:
    """best.pt of the run folder `run`, else last.pt; FileNotFoundError says how to make one."""
    run = Path(run)
    for name in (BEST, LAST):
        if (run / name).is_file():
            return run / name
    raise FileNotFoundError(f"{run} holds no {what} (best.pt or last.pt); {fix}")


@contextmanager
def run_folder(out: Path) -> Iterator[Path]:
    """Make the run folder `out`; a run that fails before writing anything into a folder it made
    takes the folder away again, so a bad input leaves no trace."""
    out = Path(out)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        yield out
    except BaseException:
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
