"""`simdata gallery`: one view of a town under every weather preset, as RGB | labels | depth panels."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from simdata.camera import Camera
from simdata.classes import colorize
from simdata.dataset import _write_png
from simdata.episode import load_world, open_traffic
from simdata.weather import PRESETS, lighting, preset


def depth_image(depth_m: np.ndarray, far_m: float = 120.0) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8: near bright, far dark, sky black."""
    scaled = np.clip(1.0 - np.log1p(depth_m) / np.log1p(far_m), 0.0, 1.0)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)[:, :, ::-1]
    rgb[depth_m == 0] = 0
    return rgb


def panel(rgb: np.ndarray, labels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """RGB | colourised labels | depth side by side."""
    return np.hstack([rgb, colorize(labels), depth_image(depth_m)])


def render_gallery(
    town_dir: Path,
    out_dir: Path,
    *,
    size: tuple[int, int] = (512, 256),
    seed: int = 0,
    warmup_s: float = 120.0,
    presets: list[str] | None = None,
) -> list[Path]:
    """Render the same traffic snapshot from the same ego pose under each preset; returns the files."""
    from simdata.render import Renderer  # noqa: PLC0415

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
            path = out_dir / f"{info['id']}_{name}.png"
            _write_png(path, panel(frame.rgb, frame.labels, frame.depth))
            written.append(path)
    return written
