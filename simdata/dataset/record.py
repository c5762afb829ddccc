"""Records episodes: step the traffic, render the ego camera, write frames in the dataset format.

One frame at a time: sim step -> render -> write. The episode appears under its final name
only when every frame is written (see simdata.dataset.EpisodeWriter).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from simdata import __version__, seeds
from simdata.camera import Camera
from simdata.dataset import EpisodeWriter
from simdata.dataset.config import RecordConfig
from simdata.render.weather import lighting
from simdata.world.kinds import kind_of, load_world, open_traffic

EGO_START_SPEED_MPS, EGO_WAIT_S = 3.0, 40.0
TURN_SHARE = 0.6


def _box_corners(center, size, yaw: float) -> np.ndarray:
    """The 8 corners (8, 3) of an oriented box."""
    length, width, height = size
    c, s = math.cos(yaw), math.sin(yaw)
    dx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2
    dy = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * width / 2
    dz = np.array([-1, -1, -1, -1, 1, 1, 1, 1]) * height / 2
    return np.column_stack([center[0] + c * dx - s * dy, center[1] + s * dx + c * dy, center[2] + dz])


# the 12 edges of a box, as pairs of _box_corners indices
_BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def box2d(camera: Camera, pose: np.ndarray, corners: np.ndarray) -> list[int] | None:
    """The image box (x0, y0, x1, y1) of a 3D box, clipped to the image; the part of the box
    behind the camera's near plane is cut off first, so a box beside the camera still has one.
    None when no part of it is in view."""
    _, z = camera.project(pose, corners)
    points = [corners[z >= camera.near_m]]
    for a, b in _BOX_EDGES:
        if (z[a] - camera.near_m) * (z[b] - camera.near_m) < 0:
            t = (camera.near_m - z[a]) / (z[b] - z[a])
            points.append((corners[a] + t * (corners[b] - corners[a]))[None])
    front = np.concatenate(points)
    if not len(front):
        return None
    uv, _ = camera.project(pose, front)
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, camera.width), min(y1, camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return [int(x0), int(y0), int(x1), int(y1)]


def annotate(frame, camera: Camera, pose: np.ndarray) -> list[dict[str, Any]]:
    """Every actor with at least one pixel in this frame: its instance id, traffic id, class,
    type, 3D box, 2D box (x0, y0, x1, y1) and pixel count, in the order the renderer drew them.

    One rule: an actor is listed exactly when its instance id is on some pixel, so every
    Vehicles and Pedestrian pixel belongs to one listed actor, however far or near.
    """
    counts = np.bincount(frame.instances.ravel(), minlength=1)
    out = []
    for actor in frame.actors:
        pixels = int(counts[actor.instance]) if actor.instance < len(counts) else 0
        if pixels == 0:
            continue
        box = box2d(camera, pose, _box_corners(actor.center, actor.size, actor.yaw_rad))
        out.append(
            {
                "instance": actor.instance,
                "id": actor.id,
                "class": actor.class_name,
                "type": actor.type,
                "box3d": {
                    "center": [round(float(c), 3) for c in actor.center],
                    "size": [round(float(s), 3) for s in actor.size],
                    "yaw": round(float(actor.yaw_rad), 5),
                },
                "box2d": box,
                "pixels": pixels,
            }
        )
    return out


def record_episode(
    town_dir: str | Path,
    out_dir: str | Path,
    config: RecordConfig,
    *,
    split: str = "unassigned",
    on_frame: Callable[[int], None] | None = None,
    world: tuple | None = None,
) -> Path:
    """Run a town's traffic with an ego and write one episode folder in format v2."""
    from simdata.render.renderer import Renderer  # noqa: PLC0415 - keeps OpenGL out of everything else

    town_dir, out_dir = Path(town_dir), Path(out_dir)
    static, atlas, info = world if world is not None else load_world(town_dir)
    camera = config.camera()
    weather_at = config.weather_at()
    dt = 1.0 / config.fps
    ego_warmup_s = min(kind_of(info).ego_warmup_s, config.warmup_s)
    with (
        open_traffic(town_dir, info, config.seed, dt, config.warmup_s - ego_warmup_s) as sim,
        Renderer(static, atlas, camera, antialias=config.antialias) as renderer,
        EpisodeWriter(out_dir) as writer,
    ):
        ego = sim.add_ego()
        if ego_warmup_s:
            sim.drive(ego_warmup_s)
            # frame 0 finds the ego on the move, following traffic, and near enough to a
            # junction to reach it within the episode; there it turns left or right in
            # TURN_SHARE of episodes
            # (the last two are let go after EGO_WAIT_S, moving is not, for another EGO_WAIT_S)
            reach_m = EGO_START_SPEED_MPS * config.frames / config.fps
            for step in range(int(2 * EGO_WAIT_S * config.fps)):
                moving = sim.ego_speed_mps() > EGO_START_SPEED_MPS
                if moving and (
                    step >= EGO_WAIT_S * config.fps
                    or (sim.ego_to_junction_m() < reach_m and sim.ego_leader_m() is not None)
                ):
                    break
                sim.drive(dt)
            if seeds.stream(config.seed, seeds.EGO_TURN).random() < TURN_SHARE:
                sim.route_ego_through_turn()
        next_light = getattr(sim, "ego_next_light", lambda: None)
        t0 = sim.time_s
        for index in range(config.frames):
            snap = sim.step()
            if snap.ego is None:
                raise RuntimeError(f"the ego left the simulation at t={snap.time_s:.1f} s")
            t = snap.time_s - t0
            params = weather_at(t)
            light = lighting(params)
            e = snap.ego
            pose = camera.pose(e.center[0], e.center[1], e.yaw_rad)
            frame = renderer.render(snap, pose, light, seed=seeds.frame_seed(config.seed, index))
            meta = {
                "sim_time_s": round(snap.time_s, 4),
                "ego": {
                    "id": e.id,
                    "center": [round(c, 4) for c in e.center],
                    "yaw": round(e.yaw_rad, 6),
                    "speed_mps": round(e.speed_mps, 4),
                    "next_light": next_light(),
                },
                "camera_pose": [[round(float(v), 6) for v in row] for row in pose],
                "weather": params.to_dict(),
                "actors": annotate(frame, camera, pose),
            }
            writer.add_frame(frame.rgb, frame.labels, frame.depth, meta, instances=frame.instances)
            if on_frame is not None:
                on_frame(index)
        weather = (
            {**config.dynamic().schedule(), "start_preset": config.weather_start}
            if config.weather == "dynamic"
            else {"kind": "preset", "preset": config.weather}
        )
        return writer.finish(
            {
                "town": info.id,
                "split": split,
                "seed": config.seed,
                "fps": config.fps,
                "weather": weather,
                "ego": ego,
                "generator_version": __version__,
                "camera": camera.to_dict(),
                "config": asdict(config),
                "town_seed": info.seed,
                "style": info.style,
            }
        )
