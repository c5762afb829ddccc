"""The paper's attacks on camera frames: four noises and four artifacts, at five levels, seeded.

Images are float32 (H, W, 3) in [0, 1]. The paper gives the Gaussian level as sigma^2 = 0,
1, 4, 9, 16 without a unit; we read it as a variance of sigma^2 / 100 on [0, 1] images, so
level 1 is scikit-image's default var = 0.01 and level 4 has sigma = 0.4, as extreme as
salt & pepper at 0.4. Speckle uses the same variance; Poisson uses a peak photon count of
100 / sigma^2. Artifact counts per level follow the paper's table:

    level               0     1       2        3        4
    salt & pepper       0     0.1     0.2      0.3      0.4
    sigma^2 (paper)     0     1       4        9        16
    artifacts (count)   0     1-13    13-25    25-37    37-49
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS = (0, 1, 2, 3, 4)
SALT_PEPPER = (0.0, 0.1, 0.2, 0.3, 0.4)
SIGMA2_PAPER = (0.0, 1.0, 4.0, 9.0, 16.0)
ARTIFACT_COUNTS = ((0, 0), (1, 13), (13, 25), (25, 37), (37, 49))
NOISES = ("gaussian", "speckle", "salt_pepper", "poisson")
ARTIFACTS = ("hlines", "vlines", "stacked", "blank")


def variance(level: int) -> float:
    """Noise variance on [0, 1] images: the paper's sigma^2 / 100."""
    return SIGMA2_PAPER[level] / 100.0


def _check(image: np.ndarray, level: int) -> None:
    if level not in LEVELS:
        raise ValueError(f"attack level must be one of {LEVELS}, got {level!r}")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.float32:
        raise ValueError(f"image must be (H, W, 3) float32 in [0, 1], got {image.dtype} {image.shape}")


# -- noises --------------------------------------------------------------------------------
def gaussian(image: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
    noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(np.sqrt(variance(level)))
    return image + noise


def speckle(image: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
    noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(np.sqrt(variance(level)))
    return image + image * noise


def salt_pepper(image: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
    out = image.copy()
    hit = rng.random(image.shape[:2], dtype=np.float32) < SALT_PEPPER[level]
    salt = rng.random(image.shape[:2], dtype=np.float32) < 0.5
    out[hit & salt] = 1.0
    out[hit & ~salt] = 0.0
    return out


def poisson(image: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
    peak = 100.0 / SIGMA2_PAPER[level]  # photons at full brightness: fewer photons, more noise
    return (rng.poisson(np.clip(image, 0.0, 1.0) * peak) / peak).astype(np.float32)


NOISE_FUNCTIONS = {"gaussian": gaussian, "speckle": speckle, "salt_pepper": salt_pepper, "poisson": poisson}


# -- artifacts -----------------------------------------------------------------------------
def _value(rng: np.random.Generator) -> np.ndarray:
    """What a broken line or region shows: black, white or a random colour."""
    kind = rng.integers(3)
    if kind == 0:
        return np.zeros(3, np.float32)
    if kind == 1:
        return np.ones(3, np.float32)
    return rng.random(3, dtype=np.float32)


def lines(image: np.ndarray, count: int, rng: np.random.Generator, *, vertical: bool) -> np.ndarray:
    out = image.copy()
    size = out.shape[1] if vertical else out.shape[0]
    for _ in range(count):
        at, width = int(rng.integers(size)), int(rng.integers(1, 4))
        if vertical:
            out[:, at : at + width] = _value(rng)
        else:
            out[at : at + width] = _value(rng)
    return out


def stacked(image: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Bands of several parallel lines close together (a stuck readout)."""
    out = image.copy()
    h, w = out.shape[:2]
    for _ in range(count):
        vertical = bool(rng.integers(2))
        size = w if vertical else h
        start, n = int(rng.integers(size)), int(rng.integers(3, 7))
        gap = int(rng.integers(2, 5))
        value = _value(rng)
        for k in range(n):
            at = start + k * gap
            if vertical:
                out[:, at : at + 1] = value
            else:
                out[at : at + 1] = value
    return out


def blank(image: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Rectangles where the frame lost its content."""
    out = image.copy()
    h, w = out.shape[:2]
    for _ in range(count):
        bh = max(1, int(h * rng.uniform(0.03, 0.1)))
        bw = max(1, int(w * rng.uniform(0.03, 0.1)))
        y, x = int(rng.integers(h - bh + 1)), int(rng.integers(w - bw + 1))
        out[y : y + bh, x : x + bw] = _value(rng) if rng.random() < 0.3 else 0.0
    return out


def artifacts(image: np.ndarray, kind: str, count: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "hlines":
        return lines(image, count, rng, vertical=False)
    if kind == "vlines":
        return lines(image, count, rng, vertical=True)
    if kind == "stacked":
        return stacked(image, count, rng)
    if kind == "blank":
        return blank(image, count, rng)
    raise ValueError(f"unknown artifact {kind!r}; valid: {', '.join(ARTIFACTS)}")


@dataclass(frozen=True)
class Attack:
    """One attack: a noise and an artifact kind at a level (the paper combines the two)."""

    level: int
    noise: str = "gaussian"
    artifact: str | None = "hlines"

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"attack level must be one of {LEVELS}, got {self.level!r}")
        if self.noise not in NOISES:
            raise ValueError(f"unknown noise {self.noise!r}; valid: {', '.join(NOISES)}")
        if self.artifact is not None and self.artifact not in ARTIFACTS:
            raise ValueError(f"unknown artifact {self.artifact!r}; valid: {', '.join(ARTIFACTS)}")

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The attacked image, (H, W, 3) float32 in [0, 1]; level 0 returns it unchanged."""
        _check(image, self.level)
        if self.level == 0:
            return image.copy()
        out = NOISE_FUNCTIONS[self.noise](image, self.level, rng)
        if self.artifact is not None:
            lo, hi = ARTIFACT_COUNTS[self.level]
            out = artifacts(out, self.artifact, int(rng.integers(lo, hi + 1)), rng)
        return np.clip(out, 0.0, 1.0).astype(np.float32, copy=False)


def sample_attack(level: int, rng: np.random.Generator) -> Attack:
    """A random noise and artifact kind at `level`."""
    return Attack(level=level, noise=str(rng.choice(NOISES)), artifact=str(rng.choice(ARTIFACTS)))


def degrade(image: np.ndarray, level: int, seed: int | np.random.Generator) -> tuple[np.ndarray, Attack]:
    """Attack one frame with a random attack at `level`; the same seed gives the same output."""
    rng = np.random.default_rng(seed)
    attack = sample_attack(level, rng)
    return attack.apply(image, rng), attack


def degrade_pair(
    previous: np.ndarray, current: np.ndarray, level: int, seed: int | np.random.Generator
) -> tuple[np.ndarray, np.ndarray, Attack]:
    """The same kind and level of attack on two frames, with independent draws, so a blank
    region does not sit in the same place in both (what lets a temporal model fill it)."""
    rng = np.random.default_rng(seed)
    attack = sample_attack(level, rng)
    return attack.apply(previous, rng), attack.apply(current, rng), attack


def to_float(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> float32 in [0, 1]."""
    return image.astype(np.float32) / np.float32(255.0)
