"""`simdata bench`: frames per second of the full loop, per stage, in a default town with traffic."""

from __future__ import annotations

import json
import math
import os
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from simdata.camera import Camera
from simdata.dataset import EpisodeWriter
from simdata.dataset.record import annotate
from simdata.dataset.tasks import init_worker
from simdata.render.weather import lighting, preset
from simdata.town.build import build_town, plan_towns
from simdata.world.kinds import load_world, open_traffic

STAGES = ("sim", "scene", "labels_depth", "rgb", "antialias", "weather", "annotate", "png")
# the bench's scene must be busy: actors counted within this distance of the camera
CROWD_RADIUS_M = 150.0
_BARRIER = None  # a worker process's start line (set by _init_worker)


def _crowd(snap, eye) -> tuple[int, int]:
    """Vehicles (the ego aside) and pedestrians within CROWD_RADIUS_M of the camera."""
    ego = snap.ego.id if snap.ego is not None else None

    def near(x: float, y: float) -> bool:
        return math.hypot(x - eye[0], y - eye[1]) <= CROWD_RADIUS_M

    vehicles = sum(1 for v in snap.vehicles if v.id != ego and near(v.center[0], v.center[1]))
    return vehicles, sum(1 for p in snap.persons if near(p.position[0], p.position[1]))


def _loop(
    town_dir: str,
    size: tuple[int, int],
    frames: int,
    weather: str,
    warmup_frames: int,
    antialias: str,
    seed: int,
) -> dict[str, Any]:
    """One loop of sim step + render + annotation + PNG writing, as `simdata record` runs
    it: each timed frame's seconds per stage, the timed frames' wall-clock seconds, and the
    crowd around the camera on a few frames."""
    from simdata.render.renderer import Renderer  # noqa: PLC0415 - OpenGL when a bench runs

    t_world = time.perf_counter()
    world, atlas, info = load_world(Path(town_dir))
    world_s = time.perf_counter() - t_world
    camera = Camera(*size)
    light = lighting(preset(weather))
    per_frame: dict[str, list[float]] = {stage: [] for stage in STAGES}
    crowd: list[tuple[int, int]] = []
    counted = set(range(0, frames, max(1, frames // 10)))
    with (
        tempfile.TemporaryDirectory(prefix="simdata-bench-") as tmp,
        open_traffic(Path(town_dir), info, seed, 0.1, 60.0) as sim,
        Renderer(world, atlas, camera, antialias=antialias) as renderer,
        EpisodeWriter(Path(tmp) / "episode") as writer,
    ):
        sim.add_ego()
        start = 0.0
        for index in range(frames + warmup_frames):
            if index == warmup_frames:
                if _BARRIER is not None:
                    _BARRIER.wait()  # every worker times the same stretch of wall-clock time
                start = time.perf_counter()
            t0 = time.perf_counter()
            snap = sim.step()
            t1 = time.perf_counter()
            timings: dict[str, float] = {}
            e = snap.ego
            pose = camera.pose(e.center[0], e.center[1], e.yaw_rad)
            frame = renderer.render(snap, pose, light, timings=timings)
            t2 = time.perf_counter()
            meta = {"actors": annotate(frame, camera, pose)}
            t3 = time.perf_counter()
            writer.add_frame(frame.rgb, frame.labels, frame.depth, meta, instances=frame.instances)
            t4 = time.perf_counter()
            if index >= warmup_frames:
                per_frame["sim"].append(t1 - t0)
                for stage in ("scene", "labels_depth", "rgb", "antialias", "weather"):
                    per_frame[stage].append(timings[stage])
                per_frame["annotate"].append(t3 - t2)
                per_frame["png"].append(t4 - t3)
                if index - warmup_frames in counted:
                    crowd.append(_crowd(snap, pose[:2, 3]))
        wall = time.perf_counter() - start
    return {"per_frame": per_frame, "wall_s": wall, "crowd": crowd, "style": info.style, "world_s": world_s}


def _init_worker(threads: int, barrier) -> None:
    global _BARRIER
    init_worker(threads, None)
    _BARRIER = barrier


def run_bench(
    size: tuple[int, int] = (512, 256),
    frames: int = 100,
    town_dir: Path | None = None,
    weather: str = "ClearNoon",
    warmup_frames: int = 5,
    antialias: str = "fxaa",
    workers: int = 1,
) -> dict[str, Any]:
    """Time `frames` frames of sim step + render + annotation (+ PNG writing, reported
    apart), as `simdata record` makes them. Returns the figures.

    `workers` > 1 runs that many loops at once, each in its own process with its share of
    the cores for llvmpipe, as `simdata generate` records episodes, and adds what they make
    together: the machine's frame rate."""
    from simdata.render.compat import select_platform  # noqa: PLC0415 - OpenGL when a bench runs

    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    platform = select_platform()
    with tempfile.TemporaryDirectory(prefix="simdata-bench-") as tmp:
        if town_dir is None:
            spec = plan_towns(1, seed=0)[0]  # town01: the downtown grid, the busiest style
            build_town(spec, Path(tmp))
            town_dir = Path(tmp) / spec.id
        args = (str(town_dir), size, frames, weather, warmup_frames, antialias)
        if workers == 1:
            loops = [_loop(*args, seed=1)]
        else:
            ctx = get_context("spawn")  # a fresh interpreter per loop: no forked GL or SUMO state
            threads = max(1, (os.cpu_count() or 1) // workers)
            with ProcessPoolExecutor(
                workers, mp_context=ctx, initializer=_init_worker, initargs=(threads, ctx.Barrier(workers))
            ) as pool:
                # each loop its own ego seed, as episodes differ
                loops = [f.result() for f in [pool.submit(_loop, *args, seed=1 + w) for w in range(workers)]]
    per_frame = {stage: [v for loop in loops for v in loop["per_frame"][stage]] for stage in STAGES}

    # per loop: each frame's seconds of sim+render, and with its PNGs
    loop_s = [
        [sum(lp["per_frame"][s][i] for s in STAGES if s != "png") for i in range(frames)] for lp in loops
    ]
    png_s = [[a + b for a, b in zip(ls, lp["per_frame"]["png"])] for ls, lp in zip(loop_s, loops)]
    rates = [1.0 / statistics.median(ls) for ls in loop_s]
    crowd = [c for loop in loops for c in loop["crowd"]]
    result: dict[str, Any] = {
        "size": f"{size[0]}x{size[1]}",
        "frames": frames,
        "workers": workers,
        "platform": platform,
        "town": loops[0]["style"],
        "weather": weather,
        "antialias": antialias,
        # the static world (meshes, textures) a process builds once per town it records
        "world_build_s": round(statistics.median(lp["world_s"] for lp in loops), 2),
        "median_ms": {stage: round(1000 * statistics.median(v), 2) for stage, v in per_frame.items()},
        # per loop (with workers > 1: the median of the loops, each measured beside the others)
        "fps_sim_render": round(statistics.median(rates), 1),
        "fps_with_png": round(statistics.median(1.0 / statistics.median(ps) for ps in png_s), 1),
        "fps_mean_sim_render": round(statistics.median(frames / sum(ls) for ls in loop_s), 1),
        "vehicles_within_150m": int(statistics.median(v for v, _ in crowd)),
        "pedestrians_within_150m": int(statistics.median(p for _, p in crowd)),
    }
    if workers > 1:
        # what the machine makes: each loop's median-frame rate, summed; and the frames of all
        # loops over the slowest loop's wall-clock time, PNGs and all
        result["fps_all_sim_render"] = round(sum(rates), 1)
        result["fps_all_wall"] = round(workers * frames / max(lp["wall_s"] for lp in loops), 1)
    return result


def format_report(result: dict[str, Any]) -> str:
    workers = result.get("workers", 1)
    lines = [
        f"simdata bench {result['size']}, {result['frames']} frames, {result['platform']}, "
        f"town {result['town']}, {result['weather']}, "
        f"anti-aliasing {result.get('antialias', 'none')}"
        + (f", {workers} loops at once" if workers > 1 else "")
    ]
    if "vehicles_within_150m" in result:
        lines.append(
            f"  within 150 m  {result['vehicles_within_150m']} vehicles, "
            f"{result['pedestrians_within_150m']} pedestrians (median frame)"
        )
    if "world_build_s" in result:
        lines.append(f"  world build  {result['world_build_s']:8.2f} s once per town and process")
    for stage, value in result["median_ms"].items():
        lines.append(f"  {stage:13s} {value:8.2f} ms")
    per = "per loop " if workers > 1 else ""
    lines.append(
        f"  sim+render   {result['fps_sim_render']:8.1f} frames/s {per}(median frame; mean "
        f"{result['fps_mean_sim_render']})"
    )
    lines.append(f"  with PNGs    {result['fps_with_png']:8.1f} frames/s {per}".rstrip())
    if workers > 1:
        lines.append(f"  all loops    {result['fps_all_sim_render']:8.1f} frames/s sim+render (median frame)")
        lines.append(f"  all loops    {result['fps_all_wall']:8.1f} frames/s wall clock, with PNGs")
    lines.append(json.dumps(result, sort_keys=True))
    return "\n".join(lines)


ENVS = ("town", "highway3d")


def run_env_bench(
    env: str = "town", size: tuple[int, int] = (256, 128), steps: int = 50, scenario: str = "highway"
) -> dict[str, Any]:
    """Steps per second of simdata/Town-v0 or simdata/Highway3D-v0 (on `scenario`) with the camera at `size`.

    Resets are not timed. For Highway3D the same steps of the bare highway-env scenario (no
    camera) are timed too, so the camera's share shows.
    """
    import gymnasium as gym  # noqa: PLC0415 - only for --env

    from simdata import envs  # noqa: PLC0415 - registers the environments
    from simdata.render.compat import select_platform  # noqa: PLC0415 - OpenGL when a bench runs

    if env not in ENVS:
        raise ValueError(f"unknown environment {env!r}; valid: {', '.join(ENVS)}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    width, height = size

    def timed(make) -> list[float]:
        e = make()
        try:
            e.reset(seed=0)
            out = []
            for i in range(steps):
                action = envs.ACTIONS_BY_NAME["FASTER"] if i < 3 else envs.ACTIONS_BY_NAME["IDLE"]
                t0 = time.perf_counter()
                _, _, terminated, truncated, _ = e.step(action)
                out.append(time.perf_counter() - t0)
                if terminated or truncated:
                    e.reset(seed=i + 1)
        finally:
            e.close()
        return out

    result: dict[str, Any] = {"env": env, "size": f"{width}x{height}", "steps": steps}
    with tempfile.TemporaryDirectory(prefix="simdata-bench-") as tmp:
        if env == "town":
            spec = plan_towns(1, seed=0)[0]
            build_town(spec, Path(tmp))
            per_step = timed(lambda: gym.make("simdata/Town-v0", town=Path(tmp) / spec.id, size=size))
            result["town"] = spec.recipe.name
        else:
            per_step = timed(lambda: gym.make("simdata/Highway3D-v0", scenario=scenario, size=size))
            from simdata.town.highway import make_env  # noqa: PLC0415 - highway-env only for it

            bare = timed(lambda: make_env(scenario))
            result["scenario"] = scenario
            result["highway_env_alone_steps_per_s"] = round(1.0 / statistics.median(bare), 2)
    result["platform"] = select_platform()
    result["median_ms"] = round(1000 * statistics.median(per_step), 1)
    result["steps_per_s"] = round(1.0 / statistics.median(per_step), 2)
    result["mean_steps_per_s"] = round(steps / sum(per_step), 2)
    return result


def format_env_report(result: dict[str, Any]) -> str:
    r = result
    line = (
        f"simdata bench --env {r['env']} {r['size']}, {r['steps']} steps, {r['platform']}: "
        f"{r['steps_per_s']} steps/s (median step {r['median_ms']} ms; mean {r['mean_steps_per_s']})"
    )
    if "highway_env_alone_steps_per_s" in result:
        line += f"; {r['scenario']} without the camera {r['highway_env_alone_steps_per_s']} steps/s"
    return line + "\n" + json.dumps(result, sort_keys=True)
