"""The on-disk dataset format (v2): paths, an episode writer that never leaves half an episode, a reader.

No SUMO and no OpenGL here: driveguard reads datasets through this module alone.

    episodes/<town>/<episode>/
        episode.json       town, split, seed, weather, ego id, n_frames, fps, camera
        frames.jsonl       one JSON line per frame
        rgb/000000.png     (H, W, 3) uint8
        labels/000000.png  (H, W) uint8 class ids
        depth/000000.png   (H, W) uint16 centimetres, 0 where nothing was drawn (sky)
        instances/000000.png (H, W) uint16 instance ids, 0 where no actor is drawn; each
                           id is the "instance" of one actor in that frame's frames.jsonl

Format v1 (no instances/) is still read.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

from simdata.folders import move_into_place, staging_dir

FORMAT_VERSION = 2
READABLE_FORMATS = (1, 2)  # v1 has no instances/
EPISODE_JSON = "episode.json"
FRAMES_JSONL = "frames.jsonl"
RGB_DIR, LABELS_DIR, DEPTH_DIR, INSTANCES_DIR = "rgb", "labels", "depth", "instances"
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


# layer -> (folder, decoding of its PNG), as Dataset.load_frame returns them
_LAYERS = {
    "rgb": (RGB_DIR, lambda png: png),
    "labels": (LABELS_DIR, lambda png: png),
    "depth": (DEPTH_DIR, depth_from_png),
    "instances": (INSTANCES_DIR, lambda png: png),
}


# The PNG row filter and zlib strategy per kind of image: of OpenCV's choices, the fastest
# at 512x256 that writes files no larger than its default (every filter tried per row), which
# took 12.7 ms a frame for the four images; these take 8.5 ms. PNG is lossless either way.
PNG_FILTERS = {
    "photo": (cv2.IMWRITE_PNG_FILTER_PAETH, cv2.IMWRITE_PNG_STRATEGY_RLE),  # RGB
    "flat": (cv2.IMWRITE_PNG_FILTER_UP, cv2.IMWRITE_PNG_STRATEGY_RLE),  # labels, instance ids
    "smooth": (cv2.IMWRITE_PNG_FILTER_SUB, cv2.IMWRITE_PNG_STRATEGY_DEFAULT),  # depth
}


def write_png(path: Path, image: np.ndarray, kind: str | None = None) -> None:
    """Write an RGB (H, W, 3) or single-channel uint8/uint16 image as PNG, as episodes are.

    `kind` (a key of PNG_FILTERS) picks how it is compressed; None: photo for RGB, flat for
    one channel."""
    kind = kind or ("photo" if image.ndim == 3 else "flat")
    if kind not in PNG_FILTERS:
        raise ValueError(f"unknown PNG kind {kind!r}; valid: {', '.join(PNG_FILTERS)}")
    png_filter, strategy = PNG_FILTERS[kind]
    if image.ndim == 3:
        image = image[:, :, ::-1]  # OpenCV writes BGR
    params = [
        cv2.IMWRITE_PNG_COMPRESSION,
        PNG_COMPRESSION,
        cv2.IMWRITE_PNG_FILTER,
        png_filter,
        cv2.IMWRITE_PNG_STRATEGY,
        strategy,
    ]
    if not cv2.imwrite(str(path), np.ascontiguousarray(image), params):
        raise OSError(f"could not write {path}")


def read_png(path: Path) -> np.ndarray:
    """An RGB, label or depth PNG as written by EpisodeWriter (RGB order for colour)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(
            f"cannot read image {path} (missing, truncated or not a PNG); `simdata check` lists every "
            "such file, and a rerun of `simdata generate` after deleting the episode remakes it"
        )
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
        self.tmp = staging_dir(self.final)
        for sub in (RGB_DIR, LABELS_DIR, DEPTH_DIR, INSTANCES_DIR):
            (self.tmp / sub).mkdir()
        self._frames = open(self.tmp / FRAMES_JSONL, "w", encoding="utf-8")
        self.n_frames = 0
        self._shape: tuple[int, int] | None = None
        self._done = False

    def add_frame(
        self,
        rgb: np.ndarray,
        labels: np.ndarray,
        depth_m: np.ndarray,
        meta: dict[str, Any],
        *,
        instances: np.ndarray,
    ) -> None:
        """Append frame `n_frames`: rgb (H, W, 3) uint8, labels (H, W) uint8, depth (H, W)
        metres, instances (H, W) uint16 (0: no actor)."""
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.dtype} {rgb.shape}")
        if labels.dtype != np.uint8 or labels.shape != rgb.shape[:2]:
            raise ValueError(f"labels must be (H, W) uint8 matching rgb, got {labels.dtype} {labels.shape}")
        if depth_m.shape != rgb.shape[:2]:
            raise ValueError(f"depth must be (H, W) matching rgb, got {depth_m.shape}")
        if instances.dtype != np.uint16 or instances.shape != rgb.shape[:2]:
            raise ValueError(
                f"instances must be (H, W) uint16 matching rgb, got {instances.dtype} {instances.shape}"
            )
        if self._shape is None:
            self._shape = rgb.shape[:2]
        elif self._shape != rgb.shape[:2]:
            raise ValueError(f"frame size changed from {self._shape} to {rgb.shape[:2]}")
        name = FRAME_PNG.format(index=self.n_frames)
        write_png(self.tmp / RGB_DIR / name, rgb)
        write_png(self.tmp / LABELS_DIR / name, labels)
        write_png(self.tmp / DEPTH_DIR / name, depth_to_png(depth_m), kind="smooth")
        write_png(self.tmp / INSTANCES_DIR / name, instances)
        self._frames.write(json.dumps({"index": self.n_frames, **meta}, sort_keys=True) + "\n")
        self.n_frames += 1

    def finish(self, episode: dict[str, Any]) -> Path:
        """Write episode.json and move the episode to its final name."""
        self._frames.close()
        info = {"format_version": FORMAT_VERSION, **episode, "n_frames": self.n_frames}
        (self.tmp / EPISODE_JSON).write_text(
            json.dumps(info, indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
        move_into_place(self.tmp, self.final)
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


# -- the whole dataset ---------------------------------------------------------------------
INFO_JSON = "info.json"
TOWNS_DIR, EPISODES_DIR = "towns", "episodes"
SPLITS = ("train", "val", "test")


def default_splits(towns: list[str]) -> dict[str, list[str]]:
    """The last town is test, the one before it val, the rest train (6 towns: the paper's 4/1/1)."""
    if not towns:
        raise ValueError("a dataset needs at least one town")
    if len(towns) == 1:
        return {"train": list(towns), "val": [], "test": []}
    if len(towns) == 2:
        return {"train": towns[:1], "val": [], "test": towns[1:]}
    return {"train": towns[:-2], "val": [towns[-2]], "test": [towns[-1]]}


def _unsupported(version: Any) -> str:
    return (
        f"dataset format version {version!r} is not supported (this simdata reads formats "
        f"{', '.join(map(str, READABLE_FORMATS))} and writes {FORMAT_VERSION}); regenerate it "
        "with this version of simdata"
    )


# (field, accepted types, in words) of every info.json field
_INFO_TYPES = (
    ("format_version", (int,), "an integer"),
    ("generator_version", (str,), "a string"),
    ("config", (dict,), "an object"),
    ("classes", (list,), "a list"),
    ("camera", (dict,), "an object"),
    ("fps", (int, float), "a number"),
    ("splits", (dict,), "an object"),
    ("totals", (dict,), "an object"),
    ("complete", (bool,), "true or false"),
)


@dataclass(frozen=True)
class DatasetInfo:
    """info.json: what a dataset is and how it was made."""

    format_version: int
    generator_version: str
    # the resolved generation config; a rerun must match it
    config: dict[str, Any]
    classes: list[dict[str, Any]]
    camera: dict[str, Any]
    fps: float
    splits: dict[str, list[str]]
    totals: dict[str, Any] = field(default_factory=dict)
    complete: bool = False

    def __post_init__(self) -> None:
        for name, kinds, what in _INFO_TYPES:
            value = getattr(self, name)
            if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
                raise ValueError(f"{name} must be {what}, got {value!r}")
        if not all(isinstance(t, list) and all(isinstance(x, str) for x in t) for t in self.splits.values()):
            raise ValueError(f"splits must map each split to a list of towns, got {self.splits!r}")
        if self.format_version not in READABLE_FORMATS:
            raise ValueError(_unsupported(self.format_version))
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        unknown = sorted(set(self.splits) - set(SPLITS))
        if unknown:
            raise ValueError(f"unknown split(s) {unknown}; splits are {SPLITS}")
        seen: dict[str, str] = {}
        for split, towns in self.splits.items():
            for town in towns:
                if town in seen:
                    raise ValueError(f"town {town} is in two splits: {seen[town]} and {split}")
                seen[town] = split

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DatasetInfo:
        if not isinstance(data, dict) or "format_version" not in data:
            raise ValueError("not a dataset info.json: it has no format_version")
        if data["format_version"] not in READABLE_FORMATS:
            raise ValueError(_unsupported(data["format_version"]))
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown key(s) {unknown} in info.json")
        return cls(**data)

    def split_of(self, town: str) -> str:
        for split, towns in self.splits.items():
            if town in towns:
                return split
        raise KeyError(f"town {town} is in no split")


def write_info(root: Path, info: DatasetInfo) -> None:
    """Write info.json atomically (temp file, then rename)."""
    tmp = Path(root) / (INFO_JSON + ".tmp")
    tmp.write_text(json.dumps(info.to_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, Path(root) / INFO_JSON)


@dataclass(frozen=True)
class EpisodeRef:
    """One complete episode of a dataset."""

    town: str
    name: str
    split: str
    path: Path
    n_frames: int
    format_version: int = FORMAT_VERSION

    @property
    def key(self) -> str:
        return f"{self.town}/{self.name}"


class Dataset:
    """Reads a dataset (format v1 or v2): towns, splits, episodes, frames and consecutive pairs."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        path = self.root / INFO_JSON
        if not path.is_file():
            raise FileNotFoundError(
                f"{self.root} is not a dataset (no {INFO_JSON}); make one with "
                "`simdata generate` or `make dataset`"
            )
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON: {err}") from err
        try:
            self.info = DatasetInfo.from_dict(data)
        except (ValueError, TypeError, AttributeError) as err:
            raise ValueError(f"{path}: {err}") from None

    @property
    def towns(self) -> list[str]:
        return [t for split in SPLITS for t in self.info.splits.get(split, [])]

    def episodes(self, split: str | None = None, town: str | None = None) -> list[EpisodeRef]:
        """Complete episodes, sorted by town and name (partial folders are never listed)."""
        if split is not None and split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; use one of {SPLITS}")
        out = []
        for t in self.towns:
            if (town is not None and t != town) or (split is not None and self.info.split_of(t) != split):
                continue
            folder = self.root / EPISODES_DIR / t
            if not folder.is_dir():
                continue
            for ep in sorted(folder.iterdir()):
                if ep.name.startswith(".") or not is_complete_episode(ep):
                    continue
                meta = json.loads((ep / EPISODE_JSON).read_text(encoding="utf-8"))
                out.append(
                    EpisodeRef(
                        town=t,
                        name=ep.name,
                        split=self.info.split_of(t),
                        path=ep,
                        n_frames=int(meta["n_frames"]),
                        format_version=int(meta.get("format_version", 1)),
                    )
                )
        return out

    @staticmethod
    def episode_meta(episode: EpisodeRef) -> dict[str, Any]:
        return json.loads((episode.path / EPISODE_JSON).read_text(encoding="utf-8"))

    @staticmethod
    def frames_meta(episode: EpisodeRef) -> list[dict[str, Any]]:
        lines = (episode.path / FRAMES_JSONL).read_text(encoding="utf-8").splitlines()
        return [json.loads(line) for line in lines if line.strip()]

    @staticmethod
    def load_frame(
        episode: EpisodeRef, index: int, layers: tuple[str, ...] = ("rgb", "labels", "depth")
    ) -> dict[str, np.ndarray]:
        """rgb (H, W, 3) uint8, labels (H, W) uint8, depth (H, W) float32 metres (or `layers`
        of them, which may also name instances: (H, W) uint16, format v2 only)."""
        if not 0 <= index < episode.n_frames:
            raise IndexError(f"frame {index} is outside {episode.key} (0..{episode.n_frames - 1})")
        unknown = set(layers) - set(_LAYERS)
        if unknown:
            raise ValueError(f"unknown layers {sorted(unknown)}; valid: {', '.join(_LAYERS)}")
        if "instances" in layers and episode.format_version < 2:
            raise ValueError(
                f"episode {episode.key} is format v{episode.format_version}, which has no "
                "instance ids; regenerate it with this version of simdata"
            )
        name = FRAME_PNG.format(index=index)
        return {
            layer: decode(read_png(episode.path / folder / name))
            for layer, (folder, decode) in _LAYERS.items()
            if layer in layers
        }

    def pairs(self, split: str | None = None):
        """(episode, previous index, current index) for every consecutive pair within an episode."""
        for episode in self.episodes(split):
            for index in range(1, episode.n_frames):
                yield episode, index - 1, index
