"""`simdata bench`: frames per second of the full loop, per stage, in a default town with traffic."""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from simdata.camera import Camera
from simdata.dataset import EpisodeWriter
from simdata.dataset.record import annotate
from simdata.render.weather import lighting, preset
from simdata.town.build import build_town, plan_towns
from simdata.world.kinds import load_world, open_traffic

STAGES = ("sim", "scene", "labels_depth", "rgb", "antialias", "weather", "annotate", "png")


def run_bench(
    size: tuple[int, int] = (512, 256),
    frames: int = 100,
    town_dir: Path | None = None,
    weather: str = "ClearNoon",
    warmup_frames: int = 5,
    antialias: str = "fxaa",
) -> dict[str, Any]:
    """Time `frames` frames of sim step + render + annotation (+ PNG writing, reported
    apart), as `simdata record` makes them. Returns the figures."""
    from simdata.render.compat import select_platform  # noqa: PLC0415 - OpenGL when a bench runs
    from simdata.render.renderer import Renderer  # noqa: PLC0415 - OpenGL when a bench runs

    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    with tempfile.TemporaryDirectory(prefix="simdata-bench-") as tmp:
        tmp = Path(tmp)
        if town_dir is None:
            spec = plan_towns(1, seed=0)[0]  # town01: the downtown grid, the busiest style
            build_town(spec, tmp)
            town_dir = tmp / spec.id
        world, atlas, info = load_world(town_dir)
        camera = Camera(*size)
        light = lighting(preset(weather))
        per_frame: dict[str, list[float]] = {stage: [] for stage in STAGES}
        with (
            open_traffic(Path(town_dir), info, 1, 0.1, 60.0) as sim,
            Renderer(world, atlas, camera, antialias=antialias) as renderer,
            EpisodeWriter(tmp / "episode") as writer,
        ):
            sim.add_ego()
            for index in range(frames + warmup_frames):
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
        loop = [sum(per_frame[s][i] for s in STAGES if s != "png") for i in range(frames)]
    ms = {stage: round(1000 * statistics.median(v), 2) for stage, v in per_frame.items()}
    return {
        "size": f"{size[0]}x{size[1]}",
        "frames": frames,
        "platform": select_platform(),
        "town": info.style,
        "weather": weather,
        "antialias": antialias,
        "median_ms": ms,
        "fps_sim_render": round(1.0 / statistics.median(loop), 1),
        "fps_with_png": round(1.0 / statistics.median([a + b for a, b in zip(loop, per_frame["png"])]), 1),
        "fps_mean_sim_render": round(frames / sum(loop), 1),
    }


def format_report(result: dict[str, Any]) -> str:
    lines = [
        f"simdata bench {result['size']}, {result['frames']} frames, {result['platform']}, "
        f"town {result['town']}, {result['weather']}, "
        f"anti-aliasing {result.get('antialias', 'none')}"
    ]
    for stage, value in result["median_ms"].items():
        lines.append(f"  {stage:13s} {value:8.2f} ms")
    lines.append(
        f"  sim+render   {result['fps_sim_render']:8.1f} frames/s (median frame; mean "
        f"{result['fps_mean_sim_render']})"
    )
    lines.append(f"  with PNGs    {result['fps_with_png']:8.1f} frames/s")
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
