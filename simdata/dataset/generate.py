"""`simdata generate`: a whole dataset (towns, episodes in parallel, town-wise splits), resumable.

Each episode is an independent task (its own seed), so the output is the same bytes
whatever the worker count, the backend, or how often the run was interrupted. Complete
episodes are skipped on a rerun; partial ones are redone.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import queue as queue_module
import shutil
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from simdata import __version__, classes, seeds
from simdata.dataset import (
    EPISODE_JSON,
    EPISODES_DIR,
    FORMAT_VERSION,
    INFO_JSON,
    TOWNS_DIR,
    Dataset,
    DatasetInfo,
    default_splits,
    is_complete_episode,
    write_info,
)
from simdata.dataset.config import GenerateConfig, RecordConfig
from simdata.dataset.tasks import init_worker, record_task
from simdata.town.build import build_towns, plan_towns

TIMES = ("Noon", "Sunset", "Night")
WEATHERS = ("Clear", "Cloudy", "Wet", "SoftRain", "HardRain", "Fog")
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class EpisodePlan:
    town: str
    name: str
    config: RecordConfig

    @property
    def key(self) -> str:
        return f"{self.town}/{self.name}"


def plan_episodes(config: GenerateConfig, towns: list[str]) -> list[EpisodePlan]:
    """Every episode of the dataset with its seed and weather.

    In each town, dynamic episodes start from Noon, Sunset and Night in turn, and the preset
    episodes cycle through the times too, so every split sees day, dusk and night. The
    dynamic share holds over the whole dataset (the nearest whole number of episodes),
    spread evenly over the towns in order, so it does not round away town by town.
    """
    plans = []
    n = config.episodes_per_town

    def dynamic(g: int) -> bool:  # episode g of the dataset: does the running share step up?
        share = config.dynamic_fraction
        return math.floor((g + 1) * share + 0.5) > math.floor(g * share + 0.5)

    for t, town in enumerate(towns):
        rng = seeds.town_weathers(config.seed, t)
        for e in range(n):
            time_of_day = TIMES[(e + t) % len(TIMES)]
            weather = str(rng.choice(WEATHERS))
            seed = seeds.episode_seed(config.seed, t, e)
            if dynamic(t * n + e):
                kind, start = "dynamic", f"{weather}{time_of_day}"
            else:
                kind, start = f"{weather}{time_of_day}", None
            record = RecordConfig(
                frames=config.frames_per_episode,
                fps=config.fps,
                width=config.width,
                height=config.height,
                weather=kind,
                weather_start=start,
                seed=seed,
                warmup_s=config.warmup_s,
            )
            plans.append(EpisodePlan(town=town, name=f"ep{e:03d}", config=record))
    return plans


def _episode_matches(folder: Path, plan: EpisodePlan) -> bool:
    try:
        meta = json.loads((folder / EPISODE_JSON).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return meta.get("config") == asdict(plan.config)


def prepare_output(out: Path, config: GenerateConfig, overwrite: bool) -> None:
    """Refuse a folder that holds something else; clear leftovers of interrupted runs."""
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} is a file; give a folder to --out")
    if (out / INFO_JSON).is_file():
        info = Dataset(out).info  # raises on an unknown format version
        if info.config != config.to_dict() and not overwrite:
            differ = sorted(
                k
                for k in set(info.config) | set(config.to_dict())
                if info.config.get(k) != config.to_dict().get(k)
            )
            raise FileExistsError(
                f"{out} holds a different dataset (its {', '.join(differ)} differ from this run's); "
                "use a new --out folder, or pass --overwrite to replace its episodes"
            )
    elif out.is_dir() and any(p for p in out.iterdir() if p.name not in (TOWNS_DIR, EPISODES_DIR)):
        raise FileExistsError(f"{out} is not empty and is not a dataset; choose an empty or new --out folder")
    episodes = out / EPISODES_DIR
    if episodes.is_dir():
        for stale in episodes.glob("*/.*.partial-*"):
            shutil.rmtree(stale)  # a killed run's half episode: never visible, always redone


def _run_local(jobs: list[tuple], workers: int, on_frames: Callable[[int], None]) -> None:
    if workers == 1:
        for job in jobs:
            record_task(*job, progress=_Counter(on_frames))
        return
    ctx = get_context("spawn")  # a fresh interpreter per worker: no forked GL or SUMO state
    threads = max(1, (os.cpu_count() or 1) // workers)
    # the queue reaches the workers as they start (no manager process to outlive the run)
    progress = ctx.Queue()
    with ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=init_worker, initargs=(threads, progress)
    ) as pool:
        futures = [pool.submit(record_task, *job) for job in jobs]
        done = threading.Event()

        def drain() -> None:
            while not done.is_set() or not progress.empty():
                try:
                    on_frames(progress.get(timeout=0.2))
                except queue_module.Empty:
                    continue

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        try:
            for future in futures:
                future.result()
        finally:
            done.set()
            reader.join()
    progress.close()


class _Counter:
    """A queue stand-in for in-process runs: put() reports straight to the progress bar."""

    def __init__(self, on_frames: Callable[[int], None]) -> None:
        self.on_frames = on_frames

    def put(self, n: int) -> None:
        self.on_frames(n)


def generate(
    config: GenerateConfig,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    overwrite: bool = False,
    on_frames: Callable[[int], None] | None = None,
    on_plan: Callable[[int, int], None] | None = None,
) -> DatasetInfo:
    """Build (or finish) the dataset at `out`; returns its info.json record."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use one of {BACKENDS}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    prepare_output(out, config, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    specs = plan_towns(config.towns, seed=config.seed, styles=config.styles)
    build_towns(specs, out / TOWNS_DIR, overwrite=overwrite, workers=min(workers, 2))
    towns = [s.id for s in specs]
    splits = default_splits(towns)
    split_of = {t: s for s, ts in splits.items() for t in ts}
    camera = dataclasses.replace(RecordConfig(), width=config.width, height=config.height).camera()
    info = DatasetInfo(
        format_version=FORMAT_VERSION,
        generator_version=__version__,
        config=config.to_dict(),
        classes=classes.table(),
        camera=camera.to_dict(),
        fps=config.fps,
        splits=splits,
    )
    write_info(out, info)
    plans = plan_episodes(config, towns)
    todo = []
    for plan in plans:
        folder = out / EPISODES_DIR / plan.town / plan.name
        if is_complete_episode(folder) and _episode_matches(folder, plan):
            continue
        if is_complete_episode(folder) and not overwrite:
            raise FileExistsError(
                f"{folder} is a complete episode made with other settings; pass --overwrite to replace it"
            )
        todo.append(plan)
    if on_plan is not None:
        on_plan(len(plans) * config.frames_per_episode, len(todo) * config.frames_per_episode)
    jobs = [
        (
            str(out / TOWNS_DIR / p.town),
            str(out / EPISODES_DIR / p.town / p.name),
            asdict(p.config),
            split_of[p.town],
        )
        for p in todo
    ]
    report = on_frames or (lambda _n: None)
    if backend == "local":
        _run_local(jobs, workers, report)
    else:
        from simdata.dataset.distributed import run_ray  # noqa: PLC0415 - Ray is an optional extra

        run_ray(jobs, address=address, on_frames=report)
    final = dataclasses.replace(info, totals=totals(out, splits), complete=True)
    write_info(out, final)
    return final


def totals(out: Path, splits: dict[str, list[str]]) -> dict[str, Any]:
    """Frames and episodes per split and per town, and episodes per weather kind."""
    dataset = Dataset(out)
    result: dict[str, Any] = {"frames": {}, "episodes": {}, "frames_per_town": {}, "weather": {}}
    for split in splits:
        episodes = dataset.episodes(split)
        result["frames"][split] = sum(e.n_frames for e in episodes)
        result["episodes"][split] = len(episodes)
    for episode in dataset.episodes():
        result["frames_per_town"][episode.town] = (
            result["frames_per_town"].get(episode.town, 0) + episode.n_frames
        )
        weather = Dataset.episode_meta(episode)["weather"]
        kind = "dynamic" if weather["kind"] == "dynamic" else weather["preset"]
        result["weather"][kind] = result["weather"].get(kind, 0) + 1
    return result
