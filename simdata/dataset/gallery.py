"""`simdata gallery`: one view of a town under every weather preset, as RGB | labels | depth
panels; `simdata actors`: each vehicle type and people standing and mid-stride."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from simdata.camera import Camera
from simdata.classes import colorize
from simdata.dataset import write_png
from simdata.dataset.config import WARMUP_S
from simdata.dataset.panels import panel
from simdata.render.weather import PRESETS, lighting, preset
from simdata.snapshot import PersonState, Snapshot, VehicleState
from simdata.town.build import NET_FILE, VTYPES
from simdata.town.network import read_network
from simdata.world import actors
from simdata.world.kinds import load_world, open_traffic


def render_gallery(
    town_dir: Path,
    out_dir: Path,
    *,
    size: tuple[int, int] = (512, 256),
    seed: int = 0,
    warmup_s: float = WARMUP_S,
    presets: list[str] | None = None,
) -> list[Path]:
    """Render the same traffic snapshot from the same ego pose under each preset; returns the files."""
    from simdata.render.renderer import Renderer  # noqa: PLC0415 - OpenGL only when drawing

    names = presets or list(PRESETS)
    for name in names:
        preset(name)  # an unknown name fails before any work
    world, atlas, info = load_world(Path(town_dir))
    camera = Camera(*size)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    with (
        open_traffic(Path(town_dir), info, seed, 0.1, warmup_s) as sim,
        Renderer(world, atlas, camera) as renderer,
    ):
        sim.add_ego()
        for _ in range(30):
            snap = sim.step()
        e = snap.ego
        pose = camera.pose(e.center[0], e.center[1], e.yaw_rad)
        for name in names:
            frame = renderer.render(snap, pose, lighting(preset(name)), seed=seed)
            path = out_dir / f"{info.id}_{name}.png"
            write_png(path, panel(frame.rgb, frame.labels, frame.depth))
            written.append(path)
    return written


ACTOR_LINEUP = ("passenger", "van", "bus", "truck", "motorcycle", "bicycle")


def _straight_lane(town_dir: Path) -> tuple[float, float, float]:
    """(x, y, yaw) at the start of the town's longest straight driving lane."""
    net = read_network(Path(town_dir) / NET_FILE)
    best = max(
        (lane for lane in net.driving_lanes() if len(lane.shape) >= 2),
        key=lambda lane: math.dist(lane.shape[0], lane.shape[1]),
    )
    (x0, y0), (x1, y1) = best.shape[0], best.shape[1]
    return float(x0), float(y0), math.atan2(y1 - y0, x1 - x0)


def render_actors(town_dir: Path, out_path: Path, *, size: tuple[int, int] = (256, 160)) -> Path:
    """Each vehicle type, then people standing and mid-stride, each alone on a road of the
    town under ClearNoon: a row of RGB views over a row of their labels, in one PNG."""
    from simdata.render.renderer import Renderer  # noqa: PLC0415 - OpenGL only when drawing

    world, atlas, _ = load_world(Path(town_dir))
    camera = Camera(*size)
    x, y, yaw = _straight_lane(town_dir)
    fwd, left = (math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))
    pose = camera.pose(x, y, yaw)
    light = lighting(preset("ClearNoon"))
    scenes = []
    for k, kind in enumerate(ACTOR_LINEUP):
        spec = VTYPES[kind]
        length, width, height = (float(spec[a]) for a in ("length", "width", "height"))
        ahead = max(4.0, 1.2 * length)
        # a light paint, so the body's shape shows
        vid = next(
            f"{kind}.{k}.{n}"
            for n in range(100)
            if actors.PAINTS[actors.paint_index(f"{kind}.{k}.{n}")].mean() > 0.4
        )
        vehicle = VehicleState(
            id=vid,
            type=kind,
            vclass=spec["vClass"],
            center=(x + ahead * fwd[0] + 1.0 * left[0], y + ahead * fwd[1] + 1.0 * left[1], height / 2.0),
            yaw_rad=yaw + 2.5,  # turned towards the camera: front and side
            length_m=length,
            width_m=width,
            height_m=height,
            speed_mps=0.0,
            signals=0,
        )
        scenes.append(Snapshot(0.0, (vehicle,), (), {}, None))
    people = []
    for i, want in enumerate((0, 1, -1)):
        pid = f"walker.{i}"
        t = next(t / 10.0 for t in range(100) if actors.stride_of(pid, 1.3, t / 10.0) == want)
        spot = (x + 5.0 * fwd[0] + (i - 1) * 1.1 * left[0], y + 5.0 * fwd[1] + (i - 1) * 1.1 * left[1])
        people.append((t, PersonState(pid, spot, yaw + math.pi / 2, 1.3 if want else 0.0)))
    with Renderer(world, atlas, camera) as renderer:
        frames = [renderer.render(s, pose, light) for s in scenes]
        # one view of the three people, each drawn at the time that shows its stride
        group = [renderer.render(Snapshot(t, (), (p,), {}, None), pose, light) for t, p in people]
    rgb, labels = group[0].rgb.copy(), group[0].labels.copy()
    for g in group[1:]:
        mask = g.instances > 0
        rgb[mask], labels[mask] = g.rgb[mask], g.labels[mask]
    frames.append(dataclasses.replace(group[0], rgb=rgb, labels=labels))
    top = np.hstack([f.rgb for f in frames])
    bottom = np.hstack([colorize(f.labels) for f in frames])
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    write_png(out_path, np.vstack([top, bottom]))
    return out_path
