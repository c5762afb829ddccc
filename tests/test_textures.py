"""Procedural textures: shapes, determinism, seamless tiling, plausible colours, facades, validation."""

from __future__ import annotations

import numpy as np
import pytest

from simdata.world import textures as tx

TEXTURES = {
    "asphalt": tx.asphalt,
    "paving": tx.paving,
    "concrete": tx.concrete,
    "grass": tx.grass,
    "soil": tx.soil,
    "bark": tx.bark,
    "leaves": tx.leaves,
    "brick": tx.brick,
}
GREY = (128, 128, 128)


def luminance(img: np.ndarray) -> np.ndarray:
    return img.astype(float) @ np.array([0.299, 0.587, 0.114])


def seam_and_interior(img: np.ndarray, axis: int) -> tuple[float, float]:
    """Mean |difference| across the wrap-around seam, and between neighbouring interior lines."""
    a = np.moveaxis(img.astype(float), axis, 0)
    return float(np.abs(a[-1] - a[0]).mean()), float(np.abs(np.diff(a, axis=0)).mean())


def styles(kind: str, n: int = 6) -> list[tx.FacadeStyle]:
    rng = np.random.default_rng(7)
    return [tx.facade_style(rng, kind) for _ in range(n)]


@pytest.mark.parametrize("name", TEXTURES)
@pytest.mark.parametrize("size", [32, 128])
def test_texture_shape_and_dtype(name, size):
    img = TEXTURES[name](size, seed=1)
    assert img.shape == (size, size, 3)
    assert img.dtype == np.uint8


@pytest.mark.parametrize("name", TEXTURES)
def test_texture_is_deterministic_and_seeded(name):
    fn = TEXTURES[name]
    a, b, c = fn(64, seed=3), fn(64, seed=3), fn(64, seed=4)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


@pytest.mark.parametrize("name", TEXTURES)
@pytest.mark.parametrize("axis", [0, 1])
def test_texture_tiles_without_a_seam(name, axis):
    seam, interior = seam_and_interior(TEXTURES[name](256, seed=2), axis)
    assert seam <= 1.5 * interior, f"{name}: seam {seam:.2f} vs interior {interior:.2f}"


def test_seam_check_catches_a_texture_that_does_not_tile():
    ramp = np.repeat(np.linspace(0, 255, 256)[None, :, None], 256, 0).repeat(3, 2)
    seam, interior = seam_and_interior(ramp, 1)
    assert seam > 1.5 * interior


def test_asphalt_is_dark_grey():
    for wear in (0.0, 0.3, 1.0):
        img = tx.asphalt(128, seed=5, wear=wear).astype(float)
        assert 40 <= luminance(img).mean() <= 110
        saturation = (img.max(-1) - img.min(-1)) / np.maximum(img.max(-1), 1)
        assert saturation.mean() < 0.15


def test_wear_darkens_asphalt_with_cracks():
    fresh, worn = tx.asphalt(128, seed=5, wear=0.0), tx.asphalt(128, seed=5, wear=1.0)
    assert luminance(worn).mean() < luminance(fresh).mean()


@pytest.mark.parametrize("fn", [tx.grass, tx.leaves])
def test_plants_are_green(fn):
    for seed in range(3):
        r, g, b = fn(128, seed=seed).reshape(-1, 3).mean(0)
        assert g > 1.1 * r and g > 1.5 * b


def test_colours_follow_rgb_argument():
    red = tx.brick(64, rgb=(200, 40, 30)).reshape(-1, 3).mean(0)
    blue = tx.brick(64, rgb=(30, 40, 200)).reshape(-1, 3).mean(0)
    assert red[0] > red[2] and blue[2] > blue[0]
    light, dark = tx.paving(64, tile_px=16, rgb=(200, 200, 200)), tx.paving(64, tile_px=16, rgb=(90, 90, 90))
    assert light.mean() > dark.mean()


@pytest.mark.parametrize("kind", tx.KINDS)
def test_facade_style_for_every_kind(kind):
    for style in styles(kind):
        assert isinstance(style, tx.FacadeStyle)
        assert style.wall_texture in tx.WALL_TEXTURES
        assert 0.2 <= style.window_width_frac <= 0.9 and 0.2 <= style.window_height_frac <= 0.8


def test_towers_include_glass_curtain_walls_that_are_mostly_window():
    glass = [s for s in styles("tower", 12) if s.wall_texture == "glass"]
    assert glass
    boxes = tx._window_boxes(glass[0], 4, 4, 64, 64)
    assert sum((y1 - y0) * (x1 - x0) for y0, y1, x0, x1 in boxes) > 0.5 * 256 * 256


def test_unknown_kind_is_named_with_the_valid_ones():
    with pytest.raises(ValueError, match="castle") as info:
        tx.facade_style(np.random.default_rng(0), "castle")
    assert "tower" in str(info.value) and "old" in str(info.value)


@pytest.mark.parametrize("kind", tx.KINDS)
def test_facade_shape_and_emission_mask(kind):
    for seed, style in enumerate(styles(kind, 3)):
        img, mask = tx.facade(style, floors=4, bays=4, px_per_bay=64, px_per_floor=48, seed=seed)
        assert img.shape == (4 * 48, 4 * 64, 3) and img.dtype == np.uint8
        assert mask.shape == (4 * 48, 4 * 64) and mask.dtype == np.uint8
        assert set(np.unique(mask)) <= {0, 255}
        windows = np.zeros(mask.shape, bool)
        for y0, y1, x0, x1 in tx._window_boxes(style, 4, 4, 64, 48):
            windows[y0:y1, x0:x1] = True
        assert not mask[~windows].any(), "emission outside any window"
        lit = (mask == 255).sum() / windows.sum()
        assert 0.05 <= lit <= 0.6, f"lit fraction {lit:.2f}"


def test_mask_sits_on_the_drawn_glass():
    style = tx.FacadeStyle((230, 228, 220), (60, 70, 80), (240, 240, 240), 0.5, 0.5, "plaster")
    img, mask = tx.facade(style, floors=3, bays=5, px_per_bay=40, px_per_floor=40, seed=1)
    assert img.shape == (120, 200, 3)
    glass, wall = luminance(img)[mask == 255], luminance(img)[:4].mean()  # the top rows are wall
    assert glass.size and glass.mean() < 0.7 * wall


def test_facade_is_deterministic_and_lit_windows_depend_on_seed():
    style = styles("apartment", 1)[0]
    a, b = tx.facade(style, seed=2), tx.facade(style, seed=2)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    masks = {tx.facade(style, seed=s)[1].tobytes() for s in range(4)}
    assert len(masks) > 1


@pytest.mark.parametrize("kind", tx.KINDS)
def test_facade_tiles_like_its_own_storey_and_bay_boundaries(kind):
    # The wrap seam should look like the boundary between two interior storeys / bays, no worse.
    for style in styles(kind, 2):
        img = tx.facade(style, floors=3, bays=3, seed=3)[0].astype(float)
        for axis, step in ((0, 64), (1, 64)):
            a = np.moveaxis(img, axis, 0)
            seam = np.abs(a[-1] - a[0]).mean()
            inner = np.mean([np.abs(a[i * step - 1] - a[i * step]).mean() for i in (1, 2)])
            assert seam <= 1.5 * inner + 2.0, f"{kind} axis {axis}: {seam:.1f} vs {inner:.1f}"


@pytest.mark.parametrize("name", TEXTURES)
@pytest.mark.parametrize("size", [0, 15, 100, 4096])
def test_bad_size_is_named(name, size):
    with pytest.raises(ValueError, match=rf"size .*got {size}\b"):
        TEXTURES[name](size)


@pytest.mark.parametrize(
    "call, needle",
    [
        (lambda: tx.asphalt(256.0), "256.0"),
        (lambda: tx.asphalt(True), "True"),
        (lambda: tx.asphalt(wear=1.5), "wear.*1.5"),
        (lambda: tx.grass(seed=-1), "seed.*-1"),
        (lambda: tx.paving(64, tile_px=24), "tile_px.*24"),
        (lambda: tx.paving(64, tile_px=128), "tile_px.*128"),
        (lambda: tx.leaves(rgb=(0, 300, 0)), "rgb.*300"),
        (lambda: tx.brick(rgb=(1, 2)), r"rgb.*\(1, 2\)"),
        (lambda: tx.FacadeStyle(GREY, GREY, GREY, 0.95, 0.5, "plaster"), "window_width_frac.*0.95"),
        (lambda: tx.FacadeStyle(GREY, GREY, GREY, 0.5, 0.1, "plaster"), "window_height_frac.*0.1"),
        (lambda: tx.FacadeStyle(GREY, GREY, GREY, 0.5, 0.5, "marble"), "marble"),
        (lambda: tx.FacadeStyle(GREY, (0, 0, 256), GREY, 0.5, 0.5, "brick"), "window_rgb.*256"),
        (lambda: tx.facade(styles("house", 1)[0], floors=0), "floors.*0"),
        (lambda: tx.facade(styles("house", 1)[0], bays=-2), "bays.*-2"),
        (lambda: tx.facade(styles("house", 1)[0], px_per_bay=4), "px_per_bay.*4"),
    ],
)
def test_bad_arguments_are_named(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()
