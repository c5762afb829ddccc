"""The on-disk dataset format (v1): paths, and an episode writer that never leaves half an episode.

No SUMO and no OpenGL here: driveguard reads datasets through this module alone.

    episodes/<town>/<episode>/
        episode.json       town, split, seed, weather, ego id, n_frames, fps, camera
        frames.jsonl       one JSON line per frame
        rgb/000000.png     (H, W, 3) uint8
        labels/000000.png  (H, W) uint8 class ids
        depth/000000.png   (H, W) uint16 centimetres, 0 where nothing was drawn (sky)
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

FORMAT_VERSION = 1
EPISODE_JSON = "episode.json"
FRAMES_JSONL = "frames.jsonl"
RGB_DIR, LABELS_DIR, DEPTH_DIR = "rgb", "labels", "depth"
FRAME_PNG = "{index:06d}.png"
DEPTH_UNIT_M = 0.01  # depth PNGs hold centimetres
MAX_DEPTH_M = 65535 * DEPTH_UNIT_M
PNG_COMPRESSION = 1  # zlib level: fast, and still lossless


def depth_to_png(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) float metres -> (H, W) uint16 centimetres; 0 stays 0 (nothing drawn)."""
    cm = np.rint(np.clip(depth_m, 0.0, MAX_DEPTH_M) / DEPTH_UNIT_M)
    out = cm.astype(np.uint16)
    out[(depth_m > 0) & (out == 0)] = 1  # a drawn pixel never reads as sky
    return out


def depth_from_png(png: np.ndarray) -> np.ndarray:
    """(H, W) uint16 centimetres -> (H, W) float32 metres."""
    return png.astype(np.float32) * DEPTH_UNIT_M


def _write_png(path: Path, image: np.ndarray) -> None:
    if image.ndim == 3:
        image = image[:, :, ::-1]  # OpenCV writes BGR
    if not cv2.imwrite(
        str(path), np.ascontiguousarray(image), [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]
    ):
        raise OSError(f"could not write {path}")


def read_png(path: Path) -> np.ndarray:
    """An RGB, label or depth PNG as written by EpisodeWriter (RGB order for colour)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return image[:, :, ::-1].copy() if image.ndim == 3 else image


class EpisodeWriter:
    """Writes one episode into a hidden folder next to `final`, renamed into place on finish.

        with EpisodeWriter(path) as writer:
            writer.add_frame(rgb, labels, depth_m, meta)
            writer.finish(episode_meta)

    Leaving the block without finish(), or with an exception, removes the partial folder;
    an existing complete episode at `final` is only replaced once the new one is complete.
    """

    def __init__(self, final: str | Path) -> None:
        self.final = Path(final)
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.partial-", dir=self.final.parent))
        for sub in (RGB_DIR, LABELS_DIR, DEPTH_DIR):
            (self.tmp / sub).mkdir()
        self._frames = open(self.tmp / FRAMES_JSONL, "w", encoding="utf-8")  # noqa: SIM115
        self.n_frames = 0
        self._shape: tuple[int, int] | None = None
        self._done = False

    def add_frame(
        self, rgb: np.ndarray, labels: np.ndarray, depth_m: np.ndarray, meta: dict[str, Any]
    ) -> None:
        """Append frame `n_frames`: rgb (H, W, 3) uint8, labels (H, W) uint8, depth (H, W) metres."""
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.dtype} {rgb.shape}")
        if labels.dtype != np.uint8 or labels.shape != rgb.shape[:2]:
            raise ValueError(f"labels must be (H, W) uint8 matching rgb, got {labels.dtype} {labels.shape}")
        if depth_m.shape != rgb.shape[:2]:
            raise ValueError(f"depth must be (H, W) matching rgb, got {depth_m.shape}")
        if self._shape is None:
            self._shape = rgb.shape[:2]
        elif self._shape != rgb.shape[:2]:
            raise ValueError(f"frame size changed from {self._shape} to {rgb.shape[:2]}")
        name = FRAME_PNG.format(index=self.n_frames)
        _write_png(self.tmp / RGB_DIR / name, rgb)
        _write_png(self.tmp / LABELS_DIR / name, labels)
        _write_png(self.tmp / DEPTH_DIR / name, depth_to_png(depth_m))
        self._frames.write(json.dumps({"index": self.n_frames, **meta}, sort_keys=True) + "\n")
        self.n_frames += 1

    def finish(self, episode: dict[str, Any]) -> Path:
        """Write episode.json and move the episode to its final name."""
        self._frames.close()
        info = {"format_version": FORMAT_VERSION, **episode, "n_frames": self.n_frames}
        (self.tmp / EPISODE_JSON).write_text(
            json.dumps(info, indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
        if self.final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.old-", dir=self.final.parent))
            os.replace(self.final, old / self.final.name)
            os.replace(self.tmp, self.final)
            shutil.rmtree(old)
        else:
            os.replace(self.tmp, self.final)
        self._done = True
        return self.final

    def abort(self) -> None:
        if not self._frames.closed:
            self._frames.close()
        if self.tmp.exists():
            shutil.rmtree(self.tmp)

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if not self._done:
            self.abort()


def is_complete_episode(folder: str | Path) -> bool:
    """An episode folder is complete when its episode.json exists (it is written last)."""
    return (Path(folder) / EPISODE_JSON).is_file()
