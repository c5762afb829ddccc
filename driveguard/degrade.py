"""The paper's attacks on camera frames: four noises and four artifacts, at five levels, seeded.

Images are float32 (H, W, 3) in [0, 1]. The paper's level table:

    level               0     1       2        3        4
    salt & pepper       0     0.1     0.2      0.3      0.4
    sigma^2 (paper)     0     1       4        9        16
    artifacts (count)   0     1-13    13-25    25-37    37-49

It gives sigma^2 without a unit and says only that each noise "is applied stochastically"
and that combinations are "possible". A `Profile` is one reading of all that: the unit of
sigma^2, how the noises of an attack are drawn, how strong each one is, and how large the
artifacts are. Two are named (`PROFILES`):

- `paper` (the default): the reading whose median and bilateral filters come closest to
  the paper's own Table 2 rows on our val town (the search is in docs/attacks.md and
  `driveguard calibrate`);
- `strong`: the first reading, variance sigma^2 / 100 (level 4: sigma 0.4), one noise at
  full strength with full-width lines; far harsher than the paper's.

Gaussian and speckle noise use the variance; Poisson noise a peak of 1 / variance photons
at full brightness; salt & pepper the table's amount.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS = (0, 1, 2, 3, 4)
# share of training samples left clean (level 0): the detector's, and RestorationFrames' default
CLEAN_SHARE = 0.25
# the restorers' (`driveguard train --clean`; 1 in 4 before 2026-12-22): with 0.35 a restorer
# greys a clean frame less (make train's test level-0 PSNR 31.84 -> 33.05 dB, docs/results.md)
RESTORER_CLEAN_SHARE = 0.35
SALT_PEPPER = (0.0, 0.1, 0.2, 0.3, 0.4)
SIGMA2_PAPER = (0.0, 1.0, 4.0, 9.0, 16.0)
ARTIFACT_COUNTS = ((0, 0), (1, 13), (13, 25), (25, 37), (37, 49))
NOISES = ("gaussian", "speckle", "salt_pepper", "poisson")
ARTIFACTS = ("hlines", "vlines", "stacked", "blank")
COMBINE = ("one", "any")
STRENGTH = ("fixed", "upto")


@dataclass(frozen=True)
class Profile:
    """One reading of the paper's level table and of how its attacks are drawn.

    Attributes:
        variance_unit: sigma^2 of the table times this is the noise variance on [0, 1] images.
        combine: "one" draws one noise per attack; "any" applies each noise independently
            with probability 1/2 (at least one), so combinations happen.
        strength: "fixed" applies each noise at its level's value; "upto" draws its variance
            and salt & pepper amount uniformly between 0 and that value.
        artifact_p: the probability that an attack also adds artifacts.
        line_length: (lo, hi) length of a line or stacked band, as a share of the frame side.
        line_width: (lo, hi) width of a line in pixels.
        blank_size: (lo, hi) side of a blank region, as a share of the frame side.
    """

    name: str
    variance_unit: float
    combine: str = "one"
    strength: str = "fixed"
    artifact_p: float = 1.0
    line_length: tuple[float, float] = (1.0, 1.0)
    line_width: tuple[int, int] = (1, 3)
    blank_size: tuple[float, float] = (0.03, 0.1)

    def __post_init__(self) -> None:
        if not self.variance_unit > 0:
            raise ValueError(f"variance_unit must be positive, got {self.variance_unit!r}")
        if self.combine not in COMBINE:
            raise ValueError(f"unknown combine {self.combine!r}; valid: {', '.join(COMBINE)}")
        if self.strength not in STRENGTH:
            raise ValueError(f"unknown strength {self.strength!r}; valid: {', '.join(STRENGTH)}")
        if not 0.0 <= self.artifact_p <= 1.0:
            raise ValueError(f"artifact_p must be in [0, 1], got {self.artifact_p!r}")

    def variance(self, level: int) -> float:
        """Gaussian and speckle variance at full strength on [0, 1] images."""
        return SIGMA2_PAPER[level] * self.variance_unit


STRONG = Profile("strong", variance_unit=1e-2)
# chosen by `driveguard calibrate` on the val town of `make dataset TOWNS=5` (docs/attacks.md)
PAPER = Profile(
    "paper",
    variance_unit=1e-2,
    combine="one",
    strength="upto",
    artifact_p=0.5,
    line_length=(0.05, 0.5),
    line_width=(1, 2),
    blank_size=(0.02, 0.05),
)
PROFILES = {p.name: p for p in (PAPER, STRONG)}
DEFAULT_PROFILE = "paper"


def get_profile(name: str | Profile) -> Profile:
    """A named profile (paper, strong), or the profile itself."""
    if isinstance(name, Profile):
        return name
    if name not in PROFILES:
        raise ValueError(f"unknown attack profile {name!r}; valid: {', '.join(PROFILES)}")
    return PROFILES[name]


def variance(level: int, profile: str | Profile = DEFAULT_PROFILE) -> float:
    """Noise variance on [0, 1] images at `level` under `profile` (both named: sigma^2 / 100)."""
    return get_profile(profile).variance(level)


def _check(image: np.ndarray, level: int) -> None:
    if level not in LEVELS:
        raise ValueError(f"attack level must be one of {LEVELS}, got {level!r}")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.float32:
        raise ValueError(f"image must be (H, W, 3) float32 in [0, 1], got {image.dtype} {image.shape}")


# -- noises: each takes its strength (a variance, or the salt & pepper amount) --------------
def gaussian(image: np.ndarray, var: float, rng: np.random.Generator) -> np.ndarray:
    return image + rng.standard_normal(image.shape, dtype=np.float32) * np.float32(np.sqrt(var))


def speckle(image: np.ndarray, var: float, rng: np.random.Generator) -> np.ndarray:
    return image + image * rng.standard_normal(image.shape, dtype=np.float32) * np.float32(np.sqrt(var))


def salt_pepper(image: np.ndarray, amount: float, rng: np.random.Generator) -> np.ndarray:
    out = image.copy()
    hit = rng.random(image.shape[:2], dtype=np.float32) < amount
    salt = rng.random(image.shape[:2], dtype=np.float32) < 0.5
    out[hit & salt] = 1.0
    out[hit & ~salt] = 0.0
    return out


def poisson(image: np.ndarray, var: float, rng: np.random.Generator) -> np.ndarray:
    peak = 1.0 / max(var, 1e-12)  # photons at full brightness: fewer photons, more noise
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


def _span(size: int, share: tuple[float, float], rng: np.random.Generator) -> tuple[int, int]:
    """A random stretch [start, stop) of a side of `size` pixels, `share` of it long."""
    length = max(1, round(size * rng.uniform(*share)))
    start = int(rng.integers(size - length + 1))
    return start, start + length


def lines(
    image: np.ndarray, count: int, rng: np.random.Generator, *, vertical: bool, profile: Profile = STRONG
) -> np.ndarray:
    out = image.copy()
    h, w = out.shape[:2]
    across, along = (w, h) if vertical else (h, w)
    lo, hi = profile.line_width
    for _ in range(count):
        at, width = int(rng.integers(across)), int(rng.integers(lo, hi + 1))
        a, b = _span(along, profile.line_length, rng)
        if vertical:
            out[a:b, at : at + width] = _value(rng)
        else:
            out[at : at + width, a:b] = _value(rng)
    return out


def stacked(image: np.ndarray, count: int, rng: np.random.Generator, profile: Profile = STRONG) -> np.ndarray:
    """Bands of several parallel lines close together (a stuck readout)."""
    out = image.copy()
    h, w = out.shape[:2]
    for _ in range(count):
        vertical = bool(rng.integers(2))
        across, along = (w, h) if vertical else (h, w)
        start, n = int(rng.integers(across)), int(rng.integers(3, 7))
        gap = int(rng.integers(2, 5))
        value = _value(rng)
        a, b = _span(along, profile.line_length, rng)
        for k in range(n):
            at = start + k * gap
            if vertical:
                out[a:b, at : at + 1] = value
            else:
                out[at : at + 1, a:b] = value
    return out


def blank(image: np.ndarray, count: int, rng: np.random.Generator, profile: Profile = STRONG) -> np.ndarray:
    """Rectangles where the frame lost its content."""
    out = image.copy()
    h, w = out.shape[:2]
    for _ in range(count):
        bh = max(1, int(h * rng.uniform(*profile.blank_size)))
        bw = max(1, int(w * rng.uniform(*profile.blank_size)))
        y, x = int(rng.integers(h - bh + 1)), int(rng.integers(w - bw + 1))
        out[y : y + bh, x : x + bw] = _value(rng) if rng.random() < 0.3 else 0.0
    return out


def artifacts(
    image: np.ndarray, kind: str, count: int, rng: np.random.Generator, profile: Profile = STRONG
) -> np.ndarray:
    if kind == "hlines":
        return lines(image, count, rng, vertical=False, profile=profile)
    if kind == "vlines":
        return lines(image, count, rng, vertical=True, profile=profile)
    if kind == "stacked":
        return stacked(image, count, rng, profile)
    if kind == "blank":
        return blank(image, count, rng, profile)
    raise ValueError(f"unknown artifact {kind!r}; valid: {', '.join(ARTIFACTS)}")


@dataclass(frozen=True)
class Attack:
    """One attack: noises and an artifact kind at a level, read by a profile.

    `strength` holds one factor in [0, 1] per noise (the share of the level's variance or
    salt & pepper amount it gets; all 1 unless the profile draws them); `artifact` None
    adds no artifacts.
    """

    level: int
    noises: tuple[str, ...] = ("gaussian",)
    artifact: str | None = "hlines"
    profile: Profile = STRONG
    strength: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"attack level must be one of {LEVELS}, got {self.level!r}")
        if isinstance(self.noises, str) or not self.noises:
            raise ValueError(f"noises must be a non-empty tuple of names, got {self.noises!r}")
        for noise in self.noises:
            if noise not in NOISES:
                raise ValueError(f"unknown noise {noise!r}; valid: {', '.join(NOISES)}")
        if self.artifact is not None and self.artifact not in ARTIFACTS:
            raise ValueError(f"unknown artifact {self.artifact!r}; valid: {', '.join(ARTIFACTS)}")
        if self.strength is not None and len(self.strength) != len(self.noises):
            raise ValueError(
                f"strength needs one factor per noise, got {self.strength!r} for {self.noises!r}"
            )

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The attacked image, (H, W, 3) float32 in [0, 1]; level 0 returns it unchanged."""
        _check(image, self.level)
        if self.level == 0:
            return image.copy()
        out = image
        for noise, factor in zip(self.noises, self.strength or (1.0,) * len(self.noises)):
            value = SALT_PEPPER[self.level] if noise == "salt_pepper" else self.profile.variance(self.level)
            out = NOISE_FUNCTIONS[noise](out, value * factor, rng)
        if self.artifact is not None:
            lo, hi = ARTIFACT_COUNTS[self.level]
            out = artifacts(out, self.artifact, int(rng.integers(lo, hi + 1)), rng, self.profile)
        return np.clip(out, 0.0, 1.0).astype(np.float32, copy=False)


def sample_attack(level: int, rng: np.random.Generator, profile: str | Profile = DEFAULT_PROFILE) -> Attack:
    """A random attack at `level`, drawn as `profile` says."""
    prof = get_profile(profile)
    if prof.combine == "one":
        noises = (str(rng.choice(NOISES)),)
    else:  # each noise with probability 1/2, at least one
        chosen = rng.random(len(NOISES)) < 0.5
        if not chosen.any():
            chosen[rng.integers(len(NOISES))] = True
        noises = tuple(n for n, c in zip(NOISES, chosen) if c)
    strength = None
    if prof.strength == "upto":
        strength = tuple(float(f) for f in rng.uniform(0.0, 1.0, len(noises)))
    artifact = str(rng.choice(ARTIFACTS))
    if prof.artifact_p < 1.0 and rng.random() >= prof.artifact_p:
        artifact = None
    return Attack(level=level, noises=noises, artifact=artifact, profile=prof, strength=strength)


def degrade(
    image: np.ndarray, level: int, seed: int | np.random.Generator, profile: str | Profile = DEFAULT_PROFILE
) -> tuple[np.ndarray, Attack]:
    """Attack one frame with a random attack at `level`; the same seed gives the same output."""
    rng = np.random.default_rng(seed)
    attack = sample_attack(level, rng, profile)
    return attack.apply(image, rng), attack


def degrade_pair(
    previous: np.ndarray,
    current: np.ndarray,
    level: int,
    seed: int | np.random.Generator,
    profile: str | Profile = DEFAULT_PROFILE,
) -> tuple[np.ndarray, np.ndarray, Attack]:
    """The same kind and level of attack on two frames, with independent draws, so a blank
    region does not sit in the same place in both (what lets a temporal model fill it)."""
    rng = np.random.default_rng(seed)
    attack = sample_attack(level, rng, profile)
    return attack.apply(previous, rng), attack.apply(current, rng), attack


def to_float(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> float32 in [0, 1]."""
    return image.astype(np.float32) / np.float32(255.0)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Float in [0, 1] (clipped) -> uint8, rounded: to_float's inverse."""
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
