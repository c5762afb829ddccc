"""Procedural, seamlessly tileable textures for roads, pavements, plants, walls and facades (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

KINDS = ("tower", "apartment", "house", "shop", "old")
WALL_TEXTURES = ("plaster", "brick", "concrete", "glass")
_GAUSS = NormalDist()

# Every texture function takes `size` (edge in px, a power of two in 16..2048) and a non-negative
# `seed`, and returns (size, size, 3) uint8 RGB. They are pure (the same arguments give the same bytes)
# and tile seamlessly: all noise is shaped in Fourier space or laid on periodic cell grids, so it wraps.
# Feature sizes scale with `size`, so a larger texture is the same surface at a finer resolution
# (at 256 px: asphalt, soil, grass and leaves cover about 4 m, paving with 32 px slabs about 3 m, brick
# about 1.5 m; concrete and bark are sized for 128 px).


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _check_int(name: str, value: object, low: int, high: int) -> None:
    if not _is_int(value) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


def _check_size(size: object) -> None:
    if not _is_int(size) or not 16 <= size <= 2048 or size & (size - 1):
        raise ValueError(f"size must be a power of two between 16 and 2048, got {size!r}")


def _check_fraction(name: str, value: object, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) or not low <= value <= high:
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")


def _check_rgb(name: str, rgb: object) -> None:
    if not (
        isinstance(rgb, tuple | list | np.ndarray)
        and len(rgb) == 3
        and all(_is_int(c) and 0 <= c <= 255 for c in rgb)
    ):
        raise ValueError(f"{name} must be three integers in [0, 255], got {rgb!r}")


def _rng(seed: object, salt: int) -> np.random.Generator:
    # The salt keeps e.g. asphalt(seed=0) and concrete(seed=0) from sharing the same noise.
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.default_rng([salt, int(seed)])


def _freqs(shape: tuple[int, int], angle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    fy, fx = np.fft.fftfreq(shape[0])[:, None], np.fft.rfftfreq(shape[1])[None, :]
    c, s = np.cos(angle), np.sin(angle)
    return c * fy - s * fx, s * fy + c * fx


def _spectral(rng: np.random.Generator, gain: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Zero-mean, unit-variance white noise shaped by `gain` in Fourier space, so periodic by construction.

    White noise has a white spectrum, so it is drawn there directly, saving a forward FFT.
    """
    n = np.fft.irfft2(rng.standard_normal((*gain.shape, 2)).view(np.complex128)[..., 0] * gain, s=shape)
    n -= n.mean()
    return n / (n.std() + 1e-12)


def _noise(
    rng: np.random.Generator, shape: tuple[int, int], sy: float, sx: float | None = None, angle: float = 0.0
) -> np.ndarray:
    """Noise with a Gaussian spectrum: blobs about `sy` x `sx` px, turned by `angle` (periodic)."""
    fy, fx = _freqs(shape, angle)
    sx = sy if sx is None else sx
    return _spectral(rng, np.exp(-2.0 * np.pi**2 * ((sy * fy) ** 2 + (sx * fx) ** 2)), shape)


def _fbm(rng: np.random.Generator, shape: tuple[int, int], alpha: float = 1.6) -> np.ndarray:
    """1/f^alpha noise: the many-scale, cloudy tone variation of weathered surfaces (periodic)."""
    fy, fx = _freqs(shape)
    # Flattened below 3 cycles per tile, else one tile-sized blob dominates and the tiling shows.
    gain = (fy**2 + fx**2 + (3.0 / min(shape)) ** 2) ** (-alpha / 2)
    gain[0, 0] = 0.0
    return _spectral(rng, gain, shape)


def _cells(rng: np.random.Generator, shape: tuple[int, int], cell: float):
    """Periodic Worley cells, one jittered point per `cell` px: the distance to the nearest point, its id,
    the pixel's offset (dy, dx) from it, and the number of cells."""
    h, w = shape
    ny, nx = max(1, round(h / cell)), max(1, round(w / cell))
    ch, cw = h / ny, w / nx
    jy, jx = rng.random((ny, nx)), rng.random((ny, nx))
    y, x = np.arange(h) + 0.5, np.arange(w) + 0.5
    cy, cx = (y // ch).astype(int), (x // cw).astype(int)
    f1, best = np.full(shape, np.inf), np.zeros(shape, np.int8)
    for k in range(9):
        iy, ix = cy + k // 3 - 1, cx + k % 3 - 1
        # Unwrapped cell indices put each point's periodic image on the correct side of the border;
        # gathering rows then columns is far cheaper than 2-D fancy indexing.
        dy = y[:, None] - (np.take(jy[iy % ny], ix % nx, axis=1) + iy[:, None]) * ch
        dx = x[None, :] - (np.take(jx[iy % ny], ix % nx, axis=1) + ix[None, :]) * cw
        d = dy * dy + dx * dx  # squared: the square root is taken once, at the end
        best = np.where(d < f1, np.int8(k), best)
        f1 = np.minimum(f1, d)
    iy, ix = cy[:, None] + best // 3 - 1, cx[None, :] + best % 3 - 1
    my, mx = iy % ny, ix % nx
    dy, dx = y[:, None] - (jy[my, mx] + iy) * ch, x[None, :] - (jx[my, mx] + ix) * cw
    return np.sqrt(f1), my * nx + mx, dy, dx, ny * nx


def _smooth(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a + (np.asarray(b, float) - a) * t[..., None]


def _tint(rgb: tuple[int, int, int], lum: np.ndarray) -> np.ndarray:
    return np.asarray(rgb, float) * lum[..., None]


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def asphalt(size: int = 256, *, seed: int = 0, wear: float = 0.3) -> np.ndarray:
    """Dark grey asphalt: aggregate speckle, large-scale tone, and cracks, patches and stains with wear.

    Args:
        wear: 0 (fresh) .. 1 (old): how much of the surface is cracked, patched and stained.
    """
    _check_size(size)
    _check_fraction("wear", wear, 0.0, 1.0)
    rng, shape, k = _rng(seed, 1), (size, size), size / 256
    tone, sand, grit = _fbm(rng, shape, 1.8), _noise(rng, shape, 0.5 * k), _noise(rng, shape, 0.8 * k)
    lum = 1.0 + 0.045 * tone + 0.05 * _noise(rng, shape, 2.5 * k) + 0.10 * sand
    # Aggregate: sparse light stones and dark voids, a pixel or two across (the two tails of one field).
    lum += 0.45 * _smooth(grit, 1.7, 2.7) - 0.35 * _smooth(-grit, 1.9, 2.9)
    # Cracks follow the zero lines of smooth noise (a closed, periodic network; |n| / |grad n| is the
    # distance in px to the line); a coarser field decides where the surface has cracked at all.
    c = _noise(rng, shape, 14 * k) + 0.15 * _noise(rng, shape, 2.0 * k) + 0.05 * sand
    grad = np.hypot(c - np.roll(c, 1, 0), c - np.roll(c, 1, 1)) + 1e-6
    line = np.clip(1.0 - np.abs(c) / grad / (0.6 + 0.7 * wear), 0.0, 1.0)
    thr = _GAUSS.inv_cdf(1.0 - 0.6 * wear) if wear > 0 else 9.0
    damage = line * _smooth(_noise(rng, shape, 22 * k), thr - 0.25, thr + 0.25)
    damage = 0.6 * damage + 0.22 * wear * _smooth(_noise(rng, shape, 7 * k), 1.4, 2.8)  # + oil and tyre marks
    # Utility-cut patches: fresher, darker asphalt with its own grain, no cracks, and a sealed seam.
    idx, patch, seam = np.arange(size), np.zeros(shape, bool), np.zeros(shape, bool)
    for _ in range(rng.poisson(2.5 * wear)):
        (y0, x0), (ph, pw) = rng.integers(0, size, 2), rng.integers(size // 8, size // 2, 2)
        m = (((idx - y0) % size) < ph)[:, None] & (((idx - x0) % size) < pw)[None, :]
        seam |= m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        patch |= m
    fresh = 0.8 + 0.08 * sand.T + 0.25 * _smooth(grit.T, 1.8, 2.8)  # transposed: grain unrelated to the old
    lum = np.where(patch, fresh, lum * (1.0 - damage)) * np.where(seam, 0.72, 1.0)
    warm = _smooth(tone, -2.0, 2.0)  # faint warm/cool cast of the binder, following the large-scale tone
    return _u8(_mix(_tint((78, 79, 83), lum), _tint((83, 80, 77), lum), warm))


def paving(
    size: int = 256, *, seed: int = 0, tile_px: int = 32, rgb: tuple[int, int, int] = (160, 158, 152)
) -> np.ndarray:
    """Sidewalk slabs: a grid of square tiles with dark joints, per-tile tone and tilt, and grime.

    Args:
        tile_px: Slab edge in px; must divide `size` so the grid tiles.
        rgb: Mean slab colour.
    """
    _check_size(size)
    _check_rgb("rgb", rgb)
    if not _is_int(tile_px) or not 4 <= tile_px <= size or size % tile_px:
        raise ValueError(f"tile_px must be an integer in [4, {size}] dividing size={size}, got {tile_px!r}")
    rng, shape, k, n = _rng(seed, 2), (size, size), size / 256, size // tile_px
    within = (np.arange(size) + 0.5) % tile_px
    edge = np.minimum(within, tile_px - within)  # px to the nearest joint centre line; joints straddle
    d = np.minimum(edge[:, None], edge[None, :])  # the texture border, so the wrap seam is mid-joint.
    half = max(0.7, tile_px / 36)
    joint = np.clip(half + 0.5 - d, 0.0, 1.0)
    t = np.arange(size) // tile_px
    tone = np.where(rng.random((n, n)) < 0.08, -0.12, 0.0) + rng.normal(0.0, 0.04, (n, n))
    slope = rng.normal(0.0, 0.04, (2, n, n))  # slabs never lie quite flat: a faint per-slab gradient
    u = (within - tile_px / 2) / tile_px
    lum = 1.0 + tone[t[:, None], t[None, :]] + slope[0][t[:, None], t[None, :]] * u[:, None]
    lum += slope[1][t[:, None], t[None, :]] * u[None, :]
    lum += 0.05 * _noise(rng, shape, 0.6 * k) + 0.03 * _noise(rng, shape, 3 * k)
    grime = _smooth(_fbm(rng, shape, 1.5), -0.2, 2.0)
    lum *= 1.0 - 0.10 * np.exp(-(d - half) / 1.5).clip(0, 1) - 0.16 * grime  # worn slab edges, dirt
    img = _tint(rgb, lum)
    return _u8(_mix(img, np.asarray(rgb) * (0.42 - 0.1 * grime)[..., None], joint))


def concrete(size: int = 128, *, seed: int = 0, rgb: tuple[int, int, int] = (175, 172, 165)) -> np.ndarray:
    """Kerb stones and walls: fine grain, pores, and faint stains and drip marks.

    Args:
        rgb: Mean colour.
    """
    _check_size(size)
    _check_rgb("rgb", rgb)
    return _u8(_concrete_field(_rng(seed, 3), (size, size), rgb, size / 128))


def _concrete_field(
    rng: np.random.Generator, shape: tuple[int, int], rgb: tuple[int, int, int], k: float
) -> np.ndarray:
    lum = 1.0 + 0.04 * _noise(rng, shape, 0.6 * k) + 0.03 * _noise(rng, shape, 2.5 * k)
    lum += 0.04 * _fbm(rng, shape)
    lum -= 0.35 * _smooth(_noise(rng, shape, 0.4 * k), 2.4, 3.4)  # air pores
    lum -= 0.10 * _smooth(_noise(rng, shape, 10 * k), 0.6, 2.2)  # water stains
    lum -= 0.04 * _smooth(_noise(rng, shape, 18 * k, 1.2 * k), 0.0, 2.0)  # vertical drip marks
    return _tint(rgb, lum)


def grass(size: int = 256, *, seed: int = 0) -> np.ndarray:
    """Lawn or verge: blade-scale streaks, clumps, and patches of drier yellow-green."""
    _check_size(size)
    rng, shape, k = _rng(seed, 4), (size, size), size / 256
    # Blades: short streaks in a few directions, keeping the brightest, as tips catch the light.
    blades = np.max([_noise(rng, shape, 1.8 * k, 0.45 * k, a) for a in (0.3, 1.2, 2.2)], axis=0)
    v = 0.55 * blades + 0.3 * _noise(rng, shape, 4 * k) + 0.25 * _fbm(rng, shape, 1.4)
    t = _smooth(v, -1.6, 2.2)[..., None]
    col = (1 - t) * np.array([30.0, 52, 18]) + t * np.array([100.0, 142, 52])
    dry = _smooth(_noise(rng, shape, 14 * k), 0.0, 2.0) * (0.4 + 0.6 * _smooth(blades, -1.0, 1.5))
    col = _mix(col, np.array([128.0, 130, 58]) * (0.75 + 0.4 * t), 0.7 * dry)
    return _u8(col)


def soil(size: int = 256, *, seed: int = 0) -> np.ndarray:
    """Brown earth with clods, damp patches and scattered shaded pebbles."""
    _check_size(size)
    rng, shape, k = _rng(seed, 5), (size, size), size / 256
    lum = 1.0 + 0.10 * _fbm(rng, shape, 1.5) + 0.08 * _noise(rng, shape, 0.6 * k)
    lum += 0.06 * _noise(rng, shape, 2 * k)
    lum -= 0.15 * _smooth(_noise(rng, shape, 14 * k), 0.2, 1.8)  # damp, darker patches
    img = _tint((112, 86, 62), lum)
    f1, ids, dy, dx, n = _cells(rng, shape, 9 * k)
    radius = np.where(rng.random(n) < 0.35, rng.uniform(1.0, 3.5, n) * k, 0.0)[ids]
    stone = _smooth(radius - f1, -0.4, 1.0) * 0.9  # half sunk in the earth, edges blend
    light = 1.0 - 0.3 * (dy + dx) / (radius + 1e-6)  # lit from the top left, flattish
    shades = rng.uniform(0.7, 1.2, (n, 1)) * np.array([1.0, 0.95, 0.88])
    pebble = np.array([122.0, 110, 94]) * shades[ids] * light.clip(0.5, 1.4)[..., None]
    shadow = np.roll(stone, (1, 1), (0, 1)) * (1 - stone)  # contact shadow to the bottom right
    return _u8(_mix(img * (1 - 0.45 * shadow)[..., None], pebble, stone))


def bark(size: int = 128, *, seed: int = 0) -> np.ndarray:
    """Tree bark: raised brown-grey plates split by deep vertical furrows."""
    _check_size(size)
    rng, shape, k = _rng(seed, 6), (size, size), size / 128
    f = _noise(rng, shape, 14 * k, 2.2 * k) + 0.35 * _noise(rng, shape, 4 * k, 0.8 * k)
    furrow = np.exp(-((f / 0.45) ** 2))
    side = f - np.roll(f, 1, 1)  # plate flanks facing the light are brighter
    lum = 1.0 + 0.8 * side.clip(-0.3, 0.3) + 0.08 * _noise(rng, shape, 0.6 * k) - 0.7 * furrow
    lum -= 0.25 * _smooth(_noise(rng, shape, 0.5 * k, 3 * k), 1.8, 2.8) * (1 - furrow)  # cross cracks
    grey = 0.6 * _smooth(_noise(rng, shape, 8 * k), -1.0, 2.0)[..., None]
    col = (1 - grey) * np.array([98.0, 80, 64]) + grey * np.array([118.0, 112, 102])
    return _u8(col * lum.clip(0.15, 1.6)[..., None])


def leaves(size: int = 256, *, seed: int = 0, rgb: tuple[int, int, int] = (70, 105, 40)) -> np.ndarray:
    """Dense foliage for canopies and hedges: lit leaf clumps, darker gaps and yellow-green highlights.

    Args:
        rgb: Mid-tone leaf colour.
    """
    _check_size(size)
    _check_rgb("rgb", rgb)
    rng, shape, k = _rng(seed, 7), (size, size), size / 256
    clump = 0.75 * _noise(rng, shape, 9 * k) + 0.45 * _noise(rng, shape, 3.5 * k)
    lum = np.full(shape, 0.25)  # the dim inside of the canopy, seen between leaves
    # Two layers of leaves, back (darker) then front: a randomly turned ellipse in each Worley cell,
    # lit from above, so each reads as a small leaf rather than a round blob. The back layer reuses
    # the cells transposed and shifted half a cell, which costs nothing and does not line up.
    _, ids, dy, dx, n = _cells(rng, shape, 5 * k)
    half_shift = max(1, round(2.5 * k))
    back = [np.roll(a.T, (half_shift, half_shift), (0, 1)) for a in (ids, dx, dy)]
    for (cid, cdy, cdx), shade, half in ((back, 0.7, 4.5 * k), ((ids, dy, dx), 1.05, 3.8 * k)):
        ang = rng.uniform(0.0, np.pi, n)[cid]
        u, v = cdy * np.cos(ang) + cdx * np.sin(ang), cdx * np.cos(ang) - cdy * np.sin(ang)
        cover = _smooth(1.0 - (u / half) ** 2 - (v / (0.5 * half)) ** 2, 0.0, 0.3)
        leaf = shade * rng.normal(1.0, 0.13, n)[cid] * (1.0 - 0.4 * cdy / half)
        lum = lum + (leaf - lum) * cover
    up = np.roll(clump, max(1, round(3 * k)), 0) - clump  # clump tops face the sky
    lum *= 1.0 + 0.8 * up.clip(-0.5, 0.5)
    depth = _smooth(clump, -1.4, 0.6)  # deep gaps between clumps fall into shadow
    lum *= 0.2 + 0.8 * depth
    col = _tint(rgb, lum.clip(0.0, 2.0))
    sun = _smooth(lum, 1.0, 1.6)
    return _u8(_mix(col, np.asarray(rgb) * [1.6, 1.55, 0.95], 0.6 * sun))


def _brick_field(
    rng: np.random.Generator,
    shape: tuple[int, int],
    rows: int,
    per_row: int,
    rgb: tuple[int, int, int],
    mortar: float,
) -> np.ndarray:
    """Running bond with `rows` courses (even, so the half-brick offset tiles) of `per_row` bricks."""
    h, w = shape
    ch, bw = h / rows, w / per_row
    # Offset half a course and a quarter brick, so the texture's edges cut through bricks, not joints.
    y, x = np.arange(h) + 0.5 + ch / 2, np.arange(w) + 0.5 + bw / 4
    row = (y // ch).astype(int) % rows
    fy = y % ch
    xo = x[None, :] + (row[:, None] % 2) * bw / 2
    col = (xo // bw).astype(int) % per_row
    fx = xo % bw
    dist = np.minimum(np.minimum(fy, ch - fy)[:, None], np.minimum(fx, bw - fx))
    joint = np.clip(mortar / 2 + 0.5 - dist, 0.0, 1.0)
    bid = row[:, None] * per_row + col
    n = rows * per_row
    tone = rng.normal(1.0, 0.07, n) * np.where(rng.random(n) < 0.08, 0.8, 1.0)  # a few over-fired bricks
    hue = 1.0 + rng.normal(0.0, 1.0, (n, 1)) * [0.03, -0.005, -0.035]  # along a burnt-redder axis
    lum = tone[bid] + 0.07 * _noise(rng, shape, 0.6) + 0.04 * _noise(rng, shape, 2.0)
    lum -= 0.12 * np.exp(-(dist - mortar / 2) / 1.2).clip(0, 1)  # rounded arrises
    img = _tint(rgb, lum) * hue[bid]
    # Mortar is recessed: darker just under each brick's lower edge where the brick shades it.
    shade = 1.0 - 0.25 * np.clip(1.0 - fy[:, None] / max(mortar, 1.0), 0, 1)
    mortar_rgb = np.array([182.0, 176, 166]) * (shade * (1 + 0.06 * _noise(rng, shape, 0.5)))[..., None]
    return _mix(img, mortar_rgb, joint)


def brick(size: int = 256, *, seed: int = 0, rgb: tuple[int, int, int] = (150, 75, 55)) -> np.ndarray:
    """Running-bond brick wall with recessed mortar; 256 px covers about 1.5 m x 1.5 m.

    Args:
        rgb: Mean brick colour.
    """
    _check_size(size)
    _check_rgb("rgb", rgb)
    rows, per_row = max(2, 2 * round(size / 25.6)), max(1, round(size / 36.6))
    return _u8(_brick_field(_rng(seed, 8), (size, size), rows, per_row, rgb, max(1.0, size / 160)))


@dataclass(frozen=True)
class FacadeStyle:
    """How a building's walls look: colours, window proportions and wall material."""

    wall_rgb: tuple[int, int, int]
    window_rgb: tuple[int, int, int]  # glass colour by day
    frame_rgb: tuple[int, int, int]
    window_width_frac: float  # fraction of a bay's width that is window (0.2..0.9)
    window_height_frac: float  # fraction of a floor's height that is window (0.2..0.8)
    wall_texture: str  # "plaster" | "brick" | "concrete" | "glass" (curtain wall)
    balconies: bool = False

    def __post_init__(self) -> None:
        for name in ("wall_rgb", "window_rgb", "frame_rgb"):
            _check_rgb(name, getattr(self, name))
        _check_fraction("window_width_frac", self.window_width_frac, 0.2, 0.9)
        _check_fraction("window_height_frac", self.window_height_frac, 0.2, 0.8)
        if self.wall_texture not in WALL_TEXTURES:
            raise ValueError(f"wall_texture must be one of {WALL_TEXTURES}, got {self.wall_texture!r}")


_PLASTER = (
    (226, 216, 192),
    (206, 192, 166),
    (192, 190, 184),
    (232, 229, 220),
    (204, 184, 146),
    (190, 136, 104),
)
_PASTEL = (
    (214, 172, 98),
    (222, 168, 152),
    (168, 192, 206),
    (172, 202, 172),
    (236, 222, 178),
    (226, 148, 118),
    (192, 172, 202),
    (236, 206, 124),
)
_BRICKS = ((150, 75, 55), (122, 72, 52), (186, 156, 110), (104, 62, 50), (160, 96, 70))
_CONCRETES = ((176, 173, 166), (150, 150, 147), (196, 190, 178), (214, 208, 196))
_TINTED = ((58, 84, 100), (46, 72, 76), (88, 98, 110), (40, 50, 66), (52, 78, 92))
_GLASS = ((62, 72, 82), (74, 84, 94), (56, 64, 70), (66, 78, 84))
_METAL = ((60, 62, 66), (150, 152, 156), (40, 40, 42), (110, 112, 116))
_WOOD = ((232, 230, 224), (90, 64, 44), (60, 60, 62), (52, 74, 58), (222, 220, 210))


def _pick(rng: np.random.Generator, palette: tuple, jitter: int = 8) -> tuple[int, int, int]:
    c = np.asarray(palette[rng.integers(len(palette))]) + rng.integers(-jitter, jitter + 1, 3)
    return tuple(int(v) for v in np.clip(c, 0, 255))


# Per kind: wall materials to draw from, window width / height fraction ranges, frame colours and
# the chance of balconies. Towers draw "glass" (a curtain wall) twice as often as concrete.
_KIND_TABLE = {
    "tower": (("glass", "glass", "concrete"), (0.55, 0.85), (0.4, 0.6), _METAL, 0.0),
    "apartment": (
        ("plaster", "plaster", "brick", "concrete"),
        (0.35, 0.55),
        (0.4, 0.55),
        _WOOD + _METAL,
        0.5,
    ),
    "house": (("plaster", "brick"), (0.3, 0.5), (0.35, 0.5), _WOOD, 0.0),
    "shop": (("plaster", "brick", "concrete"), (0.7, 0.9), (0.6, 0.8), _METAL, 0.0),
    "old": (("plaster",), (0.3, 0.45), (0.5, 0.65), _WOOD, 0.3),
}
_WALL_PALETTES = {"plaster": _PLASTER, "brick": _BRICKS, "concrete": _CONCRETES}


def facade_style(rng: np.random.Generator, kind: str) -> FacadeStyle:
    """Draw a facade style for a building kind.

    Args:
        rng: Source of randomness (the caller's, so a town's buildings follow its seed).
        kind: "tower" (glass or concrete office), "apartment", "house", "shop" or "old" (pastel old town).

    Returns:
        A validated FacadeStyle.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown building kind {kind!r}; valid kinds: {list(KINDS)}")
    walls, (w0, w1), (h0, h1), frames, p_balcony = _KIND_TABLE[kind]
    wall = walls[rng.integers(len(walls))]
    if wall == "glass":  # curtain wall: mostly window; the spandrels between are darker glass
        glass, frame = _pick(rng, _TINTED), _pick(rng, _METAL)
        spandrel = tuple(int(0.55 * g + 0.25 * f) for g, f in zip(glass, frame))
        width, height = float(rng.uniform(0.82, 0.9)), float(rng.uniform(0.66, 0.8))
        return FacadeStyle(spandrel, glass, frame, width, height, "glass")
    palette = _PASTEL if kind == "old" else _WALL_PALETTES[wall]
    colours = (
        _pick(rng, palette, 12 if kind == "old" else 8),
        _pick(rng, _TINTED if kind == "tower" else _GLASS),
        _pick(rng, frames),
    )
    width, height = float(rng.uniform(w0, w1)), float(rng.uniform(h0, h1))
    return FacadeStyle(*colours, width, height, wall, bool(rng.random() < p_balcony))


def _window_boxes(
    style: FacadeStyle, floors: int, bays: int, px_per_bay: int, px_per_floor: int
) -> list[tuple[int, int, int, int]]:
    """Window openings (frame included) as (y0, y1, x0, x1), ends exclusive, floor by floor."""
    ww = min(px_per_bay - 2, max(4, round(style.window_width_frac * px_per_bay)))
    wh = min(px_per_floor - 2, max(4, round(style.window_height_frac * px_per_floor)))
    # Sills sit about a third up the storey; balcony doors reach nearly to the slab.
    above = 0.85 if style.balconies else 0.5 if style.wall_texture == "glass" else 0.4
    y0, x0 = round((px_per_floor - wh) * above), (px_per_bay - ww) // 2
    return [
        (i * px_per_floor + y0, i * px_per_floor + y0 + wh, j * px_per_bay + x0, j * px_per_bay + x0 + ww)
        for i in range(floors)
        for j in range(bays)
    ]


def _wall(
    rng: np.random.Generator, style: FacadeStyle, floors: int, bays: int, ppb: int, ppf: int
) -> np.ndarray:
    shape = (floors * ppf, bays * ppb)
    if style.wall_texture == "brick":
        cpf = max(2, 2 * round(ppf / 10))  # courses per storey, even so the bond repeats every storey
        return _brick_field(rng, shape, floors * cpf, bays * max(1, round(ppb / 12)), style.wall_rgb, 1.0)
    if style.wall_texture == "concrete":
        img = _concrete_field(rng, shape, style.wall_rgb, 0.6)
        img[np.arange(shape[0]) % ppf == 0] *= 0.75  # precast panel joints at every floor slab
        img[:, np.arange(shape[1]) % ppb == 0] *= 0.85
        return img
    lum = 1.0 + 0.025 * _noise(rng, shape, 0.6) + 0.03 * _noise(rng, shape, ppf / 6)
    if style.wall_texture == "plaster":
        lum -= 0.06 * _smooth(_noise(rng, shape, ppf * 0.5, ppf * 0.06), 0.0, 2.0)  # rain streaks
        lum -= 0.05 * _smooth(_fbm(rng, shape), 0.0, 2.0)
        if rng.random() < 0.5:  # a string course marks each floor, as on older plastered buildings
            band = (np.arange(shape[0]) % ppf) < max(2, ppf // 20)
            lum[band] *= 1.12
            lum[np.roll(band, 1)] *= 0.85
    return _tint(style.wall_rgb, lum)


def facade(
    style: FacadeStyle,
    *,
    floors: int = 4,
    bays: int = 4,
    px_per_bay: int = 64,
    px_per_floor: int = 64,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """A tileable facade patch `bays` windows wide and `floors` storeys high.

    Args:
        style: Colours and proportions, e.g. from `facade_style`.
        floors, bays: Storeys and window bays in the patch, 1..64 each.
        px_per_bay, px_per_floor: Pixel size of one bay / storey, 8..512 each.
        seed: Non-negative integer; picks per-window variation and which windows are lit.

    Returns:
        (H, W, 3) uint8 colour and (H, W) uint8 night-emission mask (255 on the visible glass of lit
        windows, 0 elsewhere), with H = floors * px_per_floor and W = bays * px_per_bay.
    """
    if not isinstance(style, FacadeStyle):
        raise ValueError(f"style must be a FacadeStyle, got {type(style).__name__}")
    for name, value, high in (
        ("floors", floors, 64),
        ("bays", bays, 64),
        ("px_per_bay", px_per_bay, 512),
        ("px_per_floor", px_per_floor, 512),
    ):
        _check_int(name, value, 1 if high == 64 else 8, high)
    rng, ppb, ppf = _rng(seed, 9), px_per_bay, px_per_floor
    img, curtain = _wall(rng, style, floors, bays, ppb, ppf), style.wall_texture == "glass"
    # One reflection field for the whole face, so sky and neighbours mirror coherently across panes.
    shape = img.shape[:2]
    refl = 0.6 * _noise(rng, shape, ppf * 0.4) + 0.5 * _noise(rng, shape, ppf * 1.2, ppf * 0.12, 0.5)
    if curtain:
        img *= (1.0 + 0.15 * refl)[..., None]
    mask, boxes = np.zeros(img.shape[:2], np.uint8), _window_boxes(style, floors, bays, ppb, ppf)
    lit = set(rng.permutation(len(boxes))[: round(rng.uniform(0.3, 0.5) * len(boxes))].tolist())
    f = max(1, round(min(ppb, ppf) / (64 if curtain else 32)))  # frame bar thickness
    gap, frame = boxes[0][2], np.asarray(style.frame_rgb, float)  # gap: wall px left of each window
    for i, (y0, y1, x0, x1) in enumerate(boxes):
        if not curtain and not style.balconies:  # a stone sill, its shadow, and a rain stain below
            s, bottom = max(1, ppf // 32), (y0 // ppf + 1) * ppf
            sill = img[y1 : y1 + s, x0 - min(s, gap) : x1 + min(s, gap)]
            sill[:] = np.minimum(sill * 1.2 + 20, 255)
            img[y1 + s : y1 + 2 * s, x0:x1] *= 0.7
            stain = np.linspace(0.93, 1.0, max(0, bottom - y1 - 2 * s))
            img[y1 + 2 * s : bottom, x0:x1] *= stain[:, None, None]
        img[y0:y1, x0:x1] = frame * (1.0 + 0.04 * refl[y0:y1, x0:x1, None])
        gy0, gy1, gx0, gx1 = y0 + f, y1 - f, x0 + f, x1 - f
        if gy1 <= gy0 or gx1 <= gx0:
            continue
        img[gy0:gy1, gx0:gx1] = _pane(rng, style, refl[gy0:gy1, gx0:gx1], f, curtain)
        mask[gy0:gy1, gx0:gx1] = 255 if i in lit else 0
        if gx1 - gx0 >= (40 if curtain else 24):  # a mullion splits wide windows
            mx = (gx0 + gx1 - f) // 2
            img[gy0:gy1, mx : mx + f], mask[gy0:gy1, mx : mx + f] = frame, 0
        if gy1 - gy0 >= 28 and not curtain:  # and a transom tall ones
            ty = gy0 + round(0.28 * (gy1 - gy0))
            img[ty : ty + f, gx0:gx1], mask[ty : ty + f, gx0:gx1] = frame, 0
    if style.balconies:
        _balconies(rng, img, mask, boxes, style, ppf, min(gap, max(1, round(0.1 * ppb))))
    return _u8(img), mask


def _pane(
    rng: np.random.Generator, style: FacadeStyle, refl: np.ndarray, f: int, curtain: bool
) -> np.ndarray:
    """One window's glass by day: sky reflection, then bare, blinds, curtains or a pale interior."""
    gh, gw = refl.shape
    t = (np.arange(gh)[:, None] + 0.5) / gh  # 0 at the top of the pane, 1 at the bottom
    pane = _tint(style.window_rgb, rng.uniform(0.85, 1.12) * (1.12 - 0.3 * t + 0.22 * refl))
    pane = _mix(pane, (175, 190, 205), (0.1 + 0.12 * refl - 0.1 * t).clip(0.0, 0.4))  # the sky, mirrored
    variant = rng.choice(4, p=[0.85, 0.1, 0.0, 0.05] if curtain else [0.35, 0.25, 0.25, 0.15])
    if variant == 1:  # blinds lowered part-way, slats showing through the glass
        slats = 0.9 + 0.1 * ((np.arange(gh) // 2) % 2)[:, None, None]
        blind = np.array(_pick(rng, ((210, 205, 190), (180, 180, 178), (200, 190, 160)), 10)) * slats
        pane = np.where((t < rng.uniform(0.15, 1.0))[..., None], 0.7 * blind + 0.3 * pane, pane)
    elif variant == 2:  # curtains drawn to the sides, with folds
        xs, cw = np.arange(gw), max(1, round(gw * rng.uniform(0.15, 0.35)))
        fabric = np.array(_pick(rng, ((225, 220, 205), (170, 60, 55), (80, 95, 130), (200, 180, 140)), 15))
        drape = fabric * (0.85 + 0.15 * np.sin(xs * 2.1))[:, None]
        pane = np.where(((xs < cw) | (xs >= gw - cw))[None, :, None], 0.75 * drape + 0.25 * pane, pane)
    elif variant == 3:  # a pale interior seen through the glass
        pane = 0.55 * pane + 0.45 * np.array([165.0, 150, 125]) * (1.1 - 0.3 * t[..., None])
    else:
        pane *= rng.uniform(0.7, 1.0)
    return pane * (1.0 - 0.35 * np.exp(-(np.arange(gh) + 0.5) / f))[:, None, None]  # the lintel's shadow


def _balconies(
    rng: np.random.Generator,
    img: np.ndarray,
    mask: np.ndarray,
    boxes: list,
    style: FacadeStyle,
    ppf: int,
    margin: int,
) -> None:
    """Slab, railing and the slab's shadow in front of every window, drawn in place (and kept out of
    the emission mask where they hide the glass)."""
    slab_h, rail_h = max(2, ppf // 20), max(3, round(0.3 * ppf))
    solid = rng.random() < 0.4  # a solid parapet, or open metal balusters
    slab = np.minimum(np.asarray(style.wall_rgb, float) * 1.1 + 15, 255)
    rail = slab * 0.92 if solid else np.asarray(_pick(rng, _METAL), float)
    for y0, _, x0, x1 in boxes:
        bottom, xs = (y0 // ppf + 1) * ppf, slice(x0 - margin, x1 + margin)
        top = bottom - slab_h - rail_h
        rh, rw = rail_h, x1 - x0 + 2 * margin
        # Open railings are a top rail and a baluster every third pixel; light shows between them.
        opaque = (np.arange(rw) % 3 == 0)[None, :] | (np.arange(rh) < 2)[:, None] | solid
        img[top : top + rh, xs][opaque], mask[top : top + rh, xs][opaque] = rail, 0
        img[bottom - slab_h : bottom, xs], mask[bottom - slab_h : bottom, xs] = slab, 0
        rows = (bottom + np.arange(3)) % img.shape[0]  # the slab's shadow, wrapping to the top row
        img[rows, xs] *= np.array([0.55, 0.7, 0.85])[:, None, None]
