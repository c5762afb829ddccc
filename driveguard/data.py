"""Torch datasets over a simdata dataset: (degraded, clean) frames, and (previous, current) pairs.

Reads only through simdata.dataset. For training, 1 pair in 4 is clean (level 0) and the
rest are attacked at levels 1-4; the clean frame, its degraded copy and the previous frame
get the same geometric (crop, rotation, zoom) and photometric (HSV jitter, gamma)
augmentation; the attack comes after it, so lines stay straight. Every draw comes from a
generator seeded by (seed, epoch, index): the same seed gives the same samples in any
worker, and a resumed run sees the data an uninterrupted one would.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from driveguard.degrade import (
    CLEAN_SHARE,
    DEFAULT_PROFILE,
    LEVELS,
    Profile,
    degrade,
    degrade_pair,
    get_profile,
    to_float,
)
from simdata.dataset import SPLITS, Dataset


@dataclass(frozen=True)
class Augment:
    """Training augmentation ranges."""

    rotation_deg: float = 5.0
    zoom: tuple[float, float] = (1.0, 1.2)
    hue_deg: float = 6.0
    # the restorer's training sets its own (TrainConfig.saturation)
    saturation: tuple[float, float] = (0.8, 1.2)
    value: tuple[float, float] = (0.8, 1.2)
    gamma: tuple[float, float] = (0.8, 1.25)


def _geometry(rng: np.random.Generator, size: tuple[int, int], crop: tuple[int, int], aug: Augment):
    """One affine map (2x3) from a frame of `size` (W, H) to a crop of `crop` (W, H)."""
    w, h = size
    cw, ch = crop
    zoom = rng.uniform(*aug.zoom)
    angle = rng.uniform(-aug.rotation_deg, aug.rotation_deg)
    # the crop's centre, kept far enough from the borders for the zoomed, rotated crop
    cx = rng.uniform(cw / (2 * zoom), w - cw / (2 * zoom))
    cy = rng.uniform(ch / (2 * zoom), h - ch / (2 * zoom))
    m = cv2.getRotationMatrix2D((cx, cy), angle, zoom)
    m[0, 2] += cw / 2 - cx
    m[1, 2] += ch / 2 - cy
    return m


def _photometric(images: list[np.ndarray], rng: np.random.Generator, aug: Augment) -> list[np.ndarray]:
    """The same hue turn, saturation, value and gamma change for every image of a sample.
    `images` are float32 RGB in [0, 1], for which OpenCV's hue is in degrees, 0-360 (it is
    0-180 only for 8-bit images)."""
    dh = rng.uniform(-aug.hue_deg, aug.hue_deg)
    ds, dv, gamma = rng.uniform(*aug.saturation), rng.uniform(*aug.value), rng.uniform(*aug.gamma)
    out = []
    for img in images:
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        hsv[..., 0] = (hsv[..., 0] + dh) % 360.0
        hsv[..., 1] = np.clip(hsv[..., 1] * ds, 0.0, 1.0)
        hsv[..., 2] = np.clip(hsv[..., 2] * dv, 0.0, 1.0)
        rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        out.append(np.clip(rgb, 0.0, 1.0) ** gamma)
    return [o.astype(np.float32) for o in out]


def _tensor(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))


class FrameCache:
    """Decoded frames kept in memory, so that each PNG is decoded once per run, not once per
    use (a 512x256 RGB PNG takes about 3 ms to decode, as long as the rest of a sample).
    About 0.4 MB per 512x256 RGB frame: 0.6 GB for the 1440 train frames of `make dataset`."""

    def __init__(self, dataset: Dataset, layers: tuple[str, ...], enabled: bool = True) -> None:
        self.dataset, self.layers, self.enabled = dataset, layers, enabled
        self.frames: dict[tuple[str, int], dict[str, np.ndarray]] = {}

    def load(self, episode, index: int) -> dict[str, np.ndarray]:
        key = (episode.key, index)
        frame = self.frames.get(key)
        if frame is None:
            frame = self.dataset.load_frame(episode, index, self.layers)
            if self.enabled:
                self.frames[key] = frame
        return frame


def load_split(root, split: str, first: int = 0, limit: int | None = None):
    """(dataset, [(episode, frame index)], (W, H)) of a split, raising when it has no episodes.

    `first` skips each episode's first frames (1 when a previous frame is needed); `limit`
    keeps an evenly spaced subset of about that many items (for evaluation).
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; use one of {SPLITS}")
    dataset = Dataset(root)
    episodes = dataset.episodes(split)
    if not episodes:
        raise ValueError(
            f"split {split!r} of {root} has no episodes (towns: {dataset.info.splits.get(split) or 'none'})"
        )
    items = [(e, i) for e in episodes for i in range(first, e.n_frames)]
    if limit is not None:
        items = items[:: max(1, len(items) // limit)]
    return dataset, items, (dataset.info.camera["width"], dataset.info.camera["height"])


def check_crop(crop: tuple[int, int] | None, size: tuple[int, int]) -> None:
    """Crops must fit the frames and have sides divisible by 16 (the models halve 4 times)."""
    if crop is not None and (crop[0] > size[0] or crop[1] > size[1]):
        raise ValueError(
            f"crop {crop[0]}x{crop[1]} is larger than the frames ({size[0]}x{size[1]}); "
            "choose a smaller --crop"
        )
    if crop is not None and (crop[0] % 16 or crop[1] % 16):
        raise ValueError(f"crop {crop[0]}x{crop[1]} must have sides divisible by 16")


class _Frames(TorchDataset):
    """Shared sampling: load frames, augment them alike, attack them, make tensors."""

    def __init__(
        self,
        *,
        temporal: bool,
        crop,
        level,
        augment: bool,
        seed: int,
        size: tuple[int, int],
        attacks: str | Profile = DEFAULT_PROFILE,
        clean: float = CLEAN_SHARE,
        aug: Augment | None = None,
    ) -> None:
        if level is not None and level not in LEVELS:
            raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
        if not 0.0 <= clean <= 1.0:
            raise ValueError(f"clean must be a share in [0, 1], got {clean!r}")
        check_crop(crop, size)
        self.size, self.attacks, self.clean = size, get_profile(attacks), clean
        self.temporal, self.crop, self.level, self.augment = temporal, crop, level, augment
        self.seed, self.epoch, self.aug = seed, 0, aug or Augment()

    def set_epoch(self, epoch: int) -> None:
        """Draw new augmentations and attacks for another epoch."""
        self.epoch = epoch

    def _load(self, index: int) -> list[np.ndarray]:
        """[current] or [current, previous], (H, W, 3) float32 at self.size."""
        raise NotImplementedError

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.sample(index)

    def sample(self, index: int, whole: bool = False) -> dict[str, torch.Tensor]:
        """Sample `index` of this epoch; `whole`: of the frame's own size, zoomed in and turned
        as a crop is (training's finish), whatever `crop` is. Each sample draws from its own
        generator, so samples can be made in any order, by any thread, with the same bytes."""
        rng = np.random.default_rng([self.seed, self.epoch, index])
        frames = self._load(index)
        crop = self.size if whole else self.crop
        if crop is not None:
            if self.augment:
                m = _geometry(rng, self.size, crop, self.aug)
                frames = [
                    cv2.warpAffine(f, m, crop, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
                    for f in frames
                ]
            else:
                x0, y0 = (self.size[0] - crop[0]) // 2, (self.size[1] - crop[1]) // 2
                frames = [f[y0 : y0 + crop[1], x0 : x0 + crop[0]] for f in frames]
        if self.augment:
            frames = _photometric(frames, rng, self.aug)
        level = self.level
        if level is None:
            level = 0 if rng.random() < self.clean else int(rng.integers(1, 5))
        sample = {"clean": _tensor(frames[0]), "level": torch.tensor(level)}
        if self.temporal:
            previous, current, _ = degrade_pair(frames[1], frames[0], level, rng, self.attacks)
            sample["previous"] = _tensor(previous)
        else:
            current, _ = degrade(frames[0], level, rng, self.attacks)
        sample["degraded"] = _tensor(current)
        return sample


class RestorationFrames(_Frames):
    """(degraded, clean[, previous degraded]) samples from one split of a simdata dataset.

    Args:
        root: the dataset folder.
        split: train, val or test.
        temporal: also give the previous frame (for STAE); samples start at each episode's
            second frame.
        crop: (W, H) of training crops; None keeps whole frames (evaluation).
        level: a fixed attack level (evaluation); None draws level 0 for a share `clean` of
            the samples (1 in 4 by default), else levels 1-4.
        augment: apply the training augmentation.
        seed: base seed of every random draw.
        limit: keep an evenly spaced subset of about this many frames (to evaluate on a subset).
        attacks: the attack profile (paper or strong; see driveguard.degrade).
        cache: keep decoded frames in memory (for training, which visits each one per epoch).
        aug: the augmentation's ranges (default: Augment()).
    """

    def __init__(
        self,
        root,
        split: str,
        *,
        temporal: bool = False,
        crop: tuple[int, int] | None = None,
        level: int | None = None,
        augment: bool = False,
        seed: int = 0,
        limit: int | None = None,
        attacks: str | Profile = DEFAULT_PROFILE,
        cache: bool = False,
        clean: float = CLEAN_SHARE,
        aug: Augment | None = None,
    ) -> None:
        self.dataset, self.items, size = load_split(root, split, first=1 if temporal else 0, limit=limit)
        self.cache = FrameCache(self.dataset, ("rgb",), enabled=cache)
        super().__init__(
            temporal=temporal,
            crop=crop,
            level=level,
            augment=augment,
            seed=seed,
            size=size,
            attacks=attacks,
            clean=clean,
            aug=aug,
        )

    def __len__(self) -> int:
        return len(self.items)

    def _load(self, index: int) -> list[np.ndarray]:
        episode, i = self.items[index]
        frames = [to_float(self.cache.load(episode, i)["rgb"])]
        if self.temporal:
            frames.append(to_float(self.cache.load(episode, i - 1)["rgb"]))
        return frames


def evaluation_frames(
    root, level: int, *, seed: int, frames: int, attacks: str | Profile
) -> RestorationFrames:
    """The test town's whole frames at `level` that `driveguard eval` scores, each with its
    previous frame (for STAE): its rows, gated ones included, and its detection report read
    these, so a clean frame the detector flags is one a gated row restores."""
    return RestorationFrames(
        root, "test", temporal=True, level=level, seed=seed, limit=frames, attacks=attacks
    )


CITYSCAPES_FOLDERS = ("leftImg8bit_sequence", "leftImg8bit")
CITYSCAPES_SPLITS = {"train": "train", "val": "val", "test": "test"}


class CityscapesFrames(_Frames):
    """Frames of a Cityscapes folder on disk, sampled like RestorationFrames (we cannot ship it).

    Reads `leftImg8bit_sequence/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png` (whose
    30-frame snippets give STAE its previous frames) or, without sequences,
    `leftImg8bit/<split>/...` (then STAE's previous frame is the frame itself). City folders
    stay in Cityscapes' own train/val/test, as towns stay in theirs. Frames are resized to
    `size` (W, H), by default our 512x256, before cropping.
    """

    def __init__(
        self,
        root,
        split: str,
        *,
        temporal: bool = False,
        crop: tuple[int, int] | None = None,
        level: int | None = None,
        augment: bool = False,
        seed: int = 0,
        size: tuple[int, int] = (512, 256),
        attacks: str | Profile = DEFAULT_PROFILE,
        clean: float = CLEAN_SHARE,
        aug: Augment | None = None,
    ) -> None:
        if split not in CITYSCAPES_SPLITS:
            raise ValueError(f"unknown split {split!r}; use one of {tuple(CITYSCAPES_SPLITS)}")
        root = Path(root)
        folder = next((root / f / split for f in CITYSCAPES_FOLDERS if (root / f / split).is_dir()), None)
        if folder is None:
            raise FileNotFoundError(
                f"{root} has no leftImg8bit_sequence/{split} or leftImg8bit/{split} folder; "
                "point --cityscapes at the folder that holds them"
            )
        super().__init__(
            temporal=temporal,
            crop=crop,
            level=level,
            augment=augment,
            seed=seed,
            size=size,
            attacks=attacks,
            clean=clean,
            aug=aug,
        )
        self.paths = sorted(folder.glob("*/*_leftImg8bit.png"))
        if not self.paths:
            raise ValueError(f"no *_leftImg8bit.png images under {folder}")
        self.sequence = folder.parent.name == "leftImg8bit_sequence"

    def __len__(self) -> int:
        return len(self.paths)

    def _read(self, path) -> np.ndarray:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(f"cannot read {path}")
        img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        return to_float(np.ascontiguousarray(img[:, :, ::-1]))

    def previous_path(self, index: int):
        """The frame before `index` in its snippet (the frame itself when there is none)."""
        path = self.paths[index]
        city, seq, frame = path.name.split("_")[:3]
        prev = path.with_name(f"{city}_{seq}_{int(frame) - 1:06d}_leftImg8bit.png")
        return prev if self.sequence and prev.is_file() else path

    def _load(self, index: int) -> list[np.ndarray]:
        frames = [self._read(self.paths[index])]
        if self.temporal:
            frames.append(self._read(self.previous_path(index)))
        return frames


class Joined(TorchDataset):
    """Several sample sources as one (our towns and Cityscapes); set_epoch reaches them all."""

    def __init__(self, parts: list[_Frames]) -> None:
        self.parts, self.epoch = parts, 0
        self.offsets = np.cumsum([0] + [len(p) for p in parts])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        for part in self.parts:
            part.set_epoch(epoch)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.sample(index)

    def sample(self, index: int, whole: bool = False) -> dict[str, torch.Tensor]:
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return self.parts[k].sample(index - int(self.offsets[k]), whole)
