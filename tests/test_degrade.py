"""The attacks: shape, dtype, range, seeds, identity at level 0, and harder with every level."""

from __future__ import annotations

import numpy as np
import pytest

from driveguard.degrade import ARTIFACTS, LEVELS, NOISES, Attack, degrade, degrade_pair, variance


@pytest.fixture(scope="module")
def image():
    """A smooth synthetic frame: gradients and a few blocks, (64, 128, 3) float32."""
    y, x = np.mgrid[0:64, 0:128].astype(np.float32)
    img = np.stack([x / 128, y / 64, 0.5 + 0.3 * np.sin(x / 9)], axis=2).astype(np.float32)
    img[20:40, 30:60] = (0.9, 0.2, 0.1)
    return img


def _psnr(a, b):
    return 10 * np.log10(1.0 / max(float(np.mean((a - b) ** 2)), 1e-12))


@pytest.mark.parametrize("noise", NOISES)
@pytest.mark.parametrize("artifact", [*ARTIFACTS, None])
def test_every_attack_keeps_shape_dtype_range_and_is_seeded(image, noise, artifact):
    attack = Attack(level=3, noise=noise, artifact=artifact)
    a = attack.apply(image, np.random.default_rng(5))
    b = attack.apply(image, np.random.default_rng(5))
    c = attack.apply(image, np.random.default_rng(6))
    assert a.shape == image.shape and a.dtype == np.float32
    assert a.min() >= 0.0 and a.max() <= 1.0
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert not np.array_equal(a, image)


@pytest.mark.parametrize("noise", NOISES)
def test_level_zero_is_the_identity(image, noise):
    assert np.array_equal(
        Attack(level=0, noise=noise, artifact="blank").apply(image, np.random.default_rng(1)), image
    )


@pytest.mark.parametrize("noise", NOISES)
@pytest.mark.parametrize("artifact", [*ARTIFACTS, None])
def test_psnr_falls_as_the_level_rises(image, noise, artifact):
    # averaged over seeds, since artifact counts are drawn from each level's range
    psnrs = [
        np.mean(
            [
                _psnr(Attack(level, noise, artifact).apply(image, np.random.default_rng(s)), image)
                for s in range(6)
            ]
        )
        for level in LEVELS[1:]
    ]
    assert all(a > b for a, b in zip(psnrs, psnrs[1:])), psnrs


def test_the_papers_sigma_reading():
    assert variance(1) == pytest.approx(0.01) and variance(4) == pytest.approx(0.16)


def test_a_pair_gets_the_same_attack_with_independent_draws(image):
    prev, cur, attack = degrade_pair(image, image, 4, seed=3)
    assert not np.array_equal(prev, cur)
    _, _, again = degrade_pair(image, image, 4, seed=3)
    assert again == attack and degrade(image, 2, 7)[1] == degrade(image, 2, 7)[1]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"level": 5}, "level must be one of"),
        ({"level": 1, "noise": "pink"}, "unknown noise 'pink'"),
        ({"level": 1, "artifact": "smudge"}, "unknown artifact 'smudge'"),
    ],
)
def test_bad_attacks_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Attack(**kwargs)
