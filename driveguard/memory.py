"""Freed memory kept for reuse: what makes torch fast on a CPU under glibc.

glibc's malloc gives every allocation above its mmap threshold (which it raises to at most
32 MiB) pages of its own, unmapped again when freed, and hands the free top of its heap back to
the system above its trim threshold. A training step of a restorer at batch 8 allocates and
frees full-resolution activations of 25-50 MiB each, so every step the kernel maps and zeroes
those pages again (STAE at 256x128 crops: 1.2 million page faults in a run of 13 steps).
With mmap off and the trim threshold at its largest, freed memory stays in the heap and the
next step takes it again: 1.3x the training images/s of `driveguard bench --train` on 2
cores (1.6x for the step alone), as much as preloading tcmalloc gives, with no library to
install; 3.5x STAE's frames/s at batch 8 in `driveguard bench`.

The cost: a process keeps its peak memory until it exits. `DRIVEGUARD_MALLOC=system` leaves
glibc as it is (to measure the difference, or where memory is short).
"""

from __future__ import annotations

import ctypes
import os

ENV = "DRIVEGUARD_MALLOC"
CHOICES = ("keep", "system")
# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_INT_MAX = 2**31 - 1


def malloc_mode() -> str:
    """`DRIVEGUARD_MALLOC`: keep (the default) or system."""
    mode = os.environ.get(ENV, "keep")
    if mode not in CHOICES:
        raise ValueError(f"{ENV}={mode!r}; use {' or '.join(CHOICES)} (or leave it unset: keep)")
    return mode


def keep_freed_memory() -> bool:
    """Ask the C library to keep freed memory for reuse (see the module's text). True where it
    took effect; False with DRIVEGUARD_MALLOC=system or a C library without glibc's mallopt."""
    if malloc_mode() == "system":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):  # not glibc (macOS, Windows)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _INT_MAX))
