"""One episode as a task: what a worker process of `simdata generate`, or a Ray task, runs.

A worker keeps the last two static worlds it built (by the town's contents, so a Ray task's
town, unpacked in a new scratch folder each time, is built once per worker), dies with its
parent, and reports each frame to the parent's progress bar.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import signal
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Any

from simdata.dataset.record import RecordConfig, record_episode
from simdata.world.kinds import load_world

_WORLDS: OrderedDict[str, tuple] = OrderedDict()  # town contents -> load_world's answer
_KEEP_WORLDS = 2


def town_fingerprint(town_dir: Path) -> str:
    """The sha256 of a town folder's files (names and bytes): what its world is built from."""
    digest = hashlib.sha256()
    for path in sorted(p for p in town_dir.iterdir() if p.is_file()):
        digest.update(path.name.encode() + b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _world(town_dir: str):
    """load_world of `town_dir`, built once per process for each town's contents."""
    key = town_fingerprint(Path(town_dir))
    if key not in _WORLDS:
        _WORLDS[key] = load_world(Path(town_dir))
        while len(_WORLDS) > _KEEP_WORLDS:
            _WORLDS.popitem(last=False)
    _WORLDS.move_to_end(key)
    return _WORLDS[key]


# A test hook: the process that records frame N stops itself there (SIGSTOP), so that a test
# can kill a run at a known point instead of racing it.
HOLD_ENV = "SIMDATA_TEST_HOLD_AFTER_FRAMES"
_frames_here = [0]  # frames recorded by this process, for the hold hook
_PROGRESS = None  # a worker's queue to the parent's progress bar (set by init_worker)


def die_with_parent() -> None:
    """Have the kernel kill this process when its parent dies (Linux; elsewhere nothing).

    A worker whose parent was killed (kill -9, an OOM kill) would otherwise live on, holding
    hundreds of MB and the run's files; stopped or busy in C code, it still ends."""
    if not sys.platform.startswith("linux"):
        return
    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() == 1:  # the parent died before the call: nobody is left to signal us
        os._exit(1)


def init_worker(threads: int, progress) -> None:
    global _PROGRESS
    die_with_parent()
    # llvmpipe reads this when the first GL context is made: workers must not fight over cores
    os.environ["LP_NUM_THREADS"] = str(threads)
    _PROGRESS = progress


def record_task(town_dir: str, out_dir: str, config: dict[str, Any], split: str, progress=None) -> str:
    """Record one episode; `progress` (a queue; in a pool worker, the pool's) receives 1 per frame."""
    progress = progress if progress is not None else _PROGRESS
    hold = int(os.environ.get(HOLD_ENV, "0"))

    def on_frame(_i: int) -> None:
        if progress is not None:
            progress.put(1)
        if hold:
            _frames_here[0] += 1
            if _frames_here[0] == hold:
                os.kill(os.getpid(), signal.SIGSTOP)

    record_episode(
        town_dir, out_dir, RecordConfig(**config), split=split, on_frame=on_frame, world=_world(town_dir)
    )
    return out_dir
