"""Filter baselines and metrics: they restore, they are chosen on val, and the counts are right."""

from __future__ import annotations

import numpy as np
import pytest

from driveguard.degrade import Attack
from driveguard.filters import FILTERS, choose_parameters, get_filter
from driveguard.metrics import Confusion, colour_kept, image_metrics, relative_drop, with_chroma


@pytest.fixture(scope="module")
def frames():
    y, x = np.mgrid[0:32, 0:64].astype(np.float32)
    clean = np.stack([x / 64, y / 32, np.full_like(x, 0.5)], axis=2).astype(np.float32)
    rng = np.random.default_rng(0)
    noisy = Attack(level=2, noises=("gaussian",), artifact=None).apply(clean, rng)
    previous = Attack(level=2, noises=("gaussian",), artifact=None).apply(clean, rng)
    return clean, noisy, previous


@pytest.mark.parametrize("name", FILTERS)
def test_every_filter_lowers_gaussian_noise(frames, name):
    clean, noisy, previous = frames
    out = get_filter(name)(noisy, previous)
    assert out.shape == clean.shape and out.dtype == np.float32
    assert image_metrics(out, clean)["mse"] < image_metrics(noisy, clean)["mse"]


def test_parameters_are_chosen_by_val_mse(frames):
    clean, noisy, previous = frames
    params = choose_parameters("median", [(noisy, clean, previous)])
    assert params in ({"ksize": 3}, {"ksize": 5})
    with pytest.raises(ValueError, match="unknown filter 'gauss'"):
        choose_parameters("gauss", [])


def test_image_metrics_of_identical_frames(frames):
    clean, _, _ = frames
    m = image_metrics(clean, clean)
    assert m["mse"] == 0 and m["psnr"] == float("inf") and m["ssim"] == pytest.approx(1.0, abs=1e-5)


def test_colour_kept_is_the_share_of_chroma_a_frame_keeps():
    rng = np.random.default_rng(0)
    clean = (0.2 + 0.6 * rng.random((32, 48, 3))).astype(np.float32)
    grey = clean.mean(axis=2, keepdims=True)
    assert colour_kept(clean, clean) == pytest.approx(1.0)
    assert colour_kept(grey + 0.8 * (clean - grey), clean) == pytest.approx(0.8)  # greyed by a fifth
    assert colour_kept(clean * 0 + grey, clean) == pytest.approx(0.0)  # all grey
    assert colour_kept(clean + 0.05, clean) == pytest.approx(1.0)  # brighter, the same colour
    # zero-mean texture inside each 8x8 block leaves the block colours alone
    checker = ((np.arange(32)[:, None] + np.arange(48)) % 2 * 0.2 - 0.1)[..., None] * np.array([1, -1, 0])
    assert colour_kept((clean + checker).astype(np.float32), clean) == pytest.approx(1.0)
    assert colour_kept(np.full((16, 16, 3), 0.5, np.float32), np.full((16, 16, 3), 0.3, np.float32)) == 1.0
    assert image_metrics(clean, clean)["colour"] == pytest.approx(1.0)


def test_with_chroma_keeps_the_brightness_and_takes_the_colour():
    rng = np.random.default_rng(0)
    # colours that stay inside RGB on the grey frame's brightness (no clipping)
    coloured = rng.uniform(0.35, 0.65, (16, 24, 3)).astype(np.float32)
    grey = np.repeat(rng.uniform(0.4, 0.6, (16, 24, 1)), 3, axis=2).astype(np.float32)
    out = with_chroma(grey, coloured)
    assert out.dtype == np.float32 and out.shape == grey.shape
    luma = np.array([0.299, 0.587, 0.114], np.float32)
    # the grey frame's brightness, the coloured frame's colour (each pixel less its grey)
    np.testing.assert_allclose(out @ luma, grey @ luma, atol=2e-3)
    chroma = lambda x: x - x @ luma[:, None]  # noqa: E731
    np.testing.assert_allclose(chroma(out), chroma(coloured), atol=2e-3)
    assert colour_kept(out, coloured) == pytest.approx(1.0, abs=0.01) and colour_kept(grey, coloured) == 0
    np.testing.assert_allclose(with_chroma(coloured, coloured), coloured, atol=3e-4)
    with pytest.raises(ValueError, match="shapes differ"):
        with_chroma(grey, coloured[:8])


def test_confusion_matrix_accuracy_and_iou():
    truth = np.array([[7, 7, 8, 0], [7, 10, 10, 0]])
    pred = np.array([[7, 8, 8, 5], [7, 10, 7, 9]])
    c = Confusion()
    c.add(truth, pred)
    assert c.matrix.sum() == 6  # the two unlabeled pixels are ignored
    assert c.pixel_accuracy() == pytest.approx(4 / 6)
    iou = c.iou()
    assert set(iou) == {7, 8, 10}  # classes absent from the truth are left out of the mean
    assert (
        iou[7] == pytest.approx(2 / 4) and iou[8] == pytest.approx(1 / 2) and iou[10] == pytest.approx(1 / 2)
    )
    assert c.mean_iou() == pytest.approx((0.5 + 0.5 + 0.5) / 3)
    assert relative_drop(0.9, 1.0) == pytest.approx(0.1)


def test_multi_frame_nlm_uses_the_previous_frame(frames):
    clean, noisy, previous = frames
    multi = get_filter("nlm-multi", h=50.0)  # strong enough for this noise, so patches are averaged
    assert not np.array_equal(multi(noisy, previous), get_filter("nlm", h=50.0)(noisy))
    assert not np.array_equal(multi(noisy, previous), multi(noisy, np.zeros_like(previous)))
