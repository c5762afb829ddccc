"""driveguard.memory: freed memory kept for reuse, so that big buffers are not mapped anew each step."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from driveguard.memory import ENV, keep_freed_memory, malloc_mode

# Fills and frees a 64 MiB buffer, then prints the bytes free in malloc's heap (glibc's
# mallinfo2): kept, the buffer stays there for the next allocation of its size; with glibc's
# defaults it had pages of its own, handed back to the system when freed.
FREED = """
import ctypes, json
import numpy as np
from driveguard.memory import keep_freed_memory
class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split())]
mallinfo2 = ctypes.CDLL(None).mallinfo2
mallinfo2.restype = MallInfo2
kept = keep_freed_memory()
np.ones(2**24, dtype=np.float32)
print(json.dumps([kept, mallinfo2().fordblks]))
"""


def _freed(mode: str) -> tuple[bool, int]:
    env = {**os.environ, ENV: mode}
    out = subprocess.run([sys.executable, "-c", FREED], env=env, capture_output=True, text=True, check=True)
    kept, free_bytes = json.loads(out.stdout)
    return kept, free_bytes


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt and mallinfo2 are Linux's")
def test_a_freed_big_buffer_stays_in_the_heap_when_kept_and_goes_back_with_system():
    kept, free_bytes = _freed("keep")
    assert kept and free_bytes >= 64 * 2**20
    kept, free_bytes = _freed("system")
    assert not kept and free_bytes < 64 * 2**20


def test_a_mode_that_is_not_known_is_refused_with_the_choices(monkeypatch):
    monkeypatch.setenv(ENV, "tcmalloc")
    with pytest.raises(ValueError, match="DRIVEGUARD_MALLOC='tcmalloc'; use keep or system"):
        keep_freed_memory()
    monkeypatch.delenv(ENV)
    assert malloc_mode() == "keep"
