"""Episodes as Ray tasks, for users who outgrow one machine: `simdata generate --backend ray`.

The towns are built once on the driver and shipped to the tasks through Ray's object store;
each task records its episode in a scratch folder and returns the files, which the driver
writes in place atomically. Workers need no shared filesystem, and the bytes are the same
as the local backend's.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from simdata.dataset.tasks import record_task
from simdata.folders import move_into_place, staging_dir


def _import_ray():
    try:
        import ray  # noqa: PLC0415 - Ray is an optional extra
    except ImportError as err:
        raise ImportError(
            "the Ray backend needs Ray: `pip install -e '.[ray]'` (or `pip install ray==2.60.0`)"
        ) from err
    return ray


def read_folder(folder: Path) -> dict[str, bytes]:
    """Every file under `folder`, by path relative to it."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def write_folder(files: dict[str, bytes], final: Path) -> None:
    """Write `files` into a hidden sibling of `final`, then move it into place."""
    tmp = staging_dir(final)
    try:
        for rel, data in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        move_into_place(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def episode_task(
    town_files: dict[str, bytes], town_name: str, config: dict[str, Any], split: str
) -> dict[str, bytes]:
    """Record one episode from shipped town files; returns the episode's files."""

    with tempfile.TemporaryDirectory(prefix="simdata-task-") as scratch:
        town_dir = Path(scratch) / town_name
        write_folder(town_files, town_dir)
        episode_dir = Path(scratch) / "episode"
        record_task(str(town_dir), str(episode_dir), config, split)
        return read_folder(episode_dir)


def run_ray(
    jobs: list[tuple], address: str | None = None, on_frames: Callable[[int], None] | None = None
) -> None:
    """Run (town_dir, out_dir, config, split) jobs as Ray tasks on the cluster at `address`
    (None starts a local Ray instance)."""
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"LP_NUM_THREADS": "1"}},
        )
    try:
        remote = ray.remote(num_cpus=1)(episode_task)
        shipped: dict[str, Any] = {}
        pending = {}
        for town_dir, out_dir, config, split in jobs:
            if town_dir not in shipped:
                shipped[town_dir] = ray.put(read_folder(Path(town_dir)))
            ref = remote.remote(shipped[town_dir], Path(town_dir).name, config, split)
            pending[ref] = (Path(out_dir), config["frames"])
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            out_dir, frames = pending.pop(done[0])
            write_folder(ray.get(done[0]), out_dir)
            if on_frames is not None:
                on_frames(frames)
    finally:
        if started_here:
            ray.shutdown()
