"""The attacks: shape, dtype, range, seeds, identity at level 0, harder with every level, and
the two profiles (paper milder than strong at every level)."""

from __future__ import annotations

import numpy as np
import pytest

from driveguard.degrade import (
    ARTIFACTS,
    LEVELS,
    NOISES,
    PROFILES,
    Attack,
    Profile,
    degrade,
    degrade_pair,
    get_profile,
    sample_attack,
    variance,
)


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
    attack = Attack(level=3, noises=(noise,), artifact=artifact)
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
        Attack(level=0, noises=(noise,), artifact="blank").apply(image, np.random.default_rng(1)), image
    )


@pytest.mark.parametrize("noise", NOISES)
@pytest.mark.parametrize("artifact", [*ARTIFACTS, None])
def test_psnr_falls_as_the_level_rises(image, noise, artifact):
    # averaged over seeds, since artifact counts are drawn from each level's range
    psnrs = [
        np.mean(
            [
                _psnr(Attack(level, (noise,), artifact).apply(image, np.random.default_rng(s)), image)
                for s in range(6)
            ]
        )
        for level in LEVELS[1:]
    ]
    assert all(a > b for a, b in zip(psnrs, psnrs[1:])), psnrs


def test_the_papers_sigma_reading():
    assert variance(1) == pytest.approx(0.01) and variance(4) == pytest.approx(0.16)
    assert variance(4, "strong") == variance(4, PROFILES["strong"])


def _mean_psnr(image, level, profile, seeds=range(12)):
    return np.mean([_psnr(degrade(image, level, s, profile)[0], image) for s in seeds])


@pytest.mark.parametrize("level", LEVELS[1:])
def test_paper_is_milder_than_strong_at_every_level(image, level):
    assert _mean_psnr(image, level, "paper") > _mean_psnr(image, level, "strong") + 1.0


@pytest.mark.parametrize("profile", list(PROFILES))
def test_each_profile_is_seeded_and_harder_with_every_level(image, profile):
    a, attack = degrade(image, 3, 11, profile)
    b, again = degrade(image, 3, 11, profile)
    assert np.array_equal(a, b) and attack == again and attack.profile.name == profile
    assert not np.array_equal(a, degrade(image, 3, 12, profile)[0])
    psnrs = [_mean_psnr(image, level, profile, range(24)) for level in LEVELS[1:]]
    assert all(x > y for x, y in zip(psnrs, psnrs[1:])), psnrs


def test_profiles_draw_their_noises_as_they_say():
    rng = np.random.default_rng(0)
    strong = [sample_attack(2, rng, "strong") for _ in range(200)]
    assert all(len(a.noises) == 1 and a.strength is None and a.artifact for a in strong)
    combined = Profile("combined", variance_unit=1e-3, combine="any", strength="upto", artifact_p=0.5)
    drawn = [sample_attack(2, rng, combined) for _ in range(400)]
    assert max(len(a.noises) for a in drawn) >= 3 and min(len(a.noises) for a in drawn) == 1
    assert all(0.0 <= f <= 1.0 for a in drawn for f in a.strength)
    assert 0.35 < np.mean([a.artifact is None for a in drawn]) < 0.65


def test_short_artifacts_cover_less_than_full_ones(image):
    short = Profile("short", 1e-2, line_length=(0.05, 0.5), line_width=(1, 2))
    cover = {}
    for name, prof in (("full", get_profile("strong")), ("short", short)):
        hits = [
            np.mean(
                Attack(2, ("gaussian",), "hlines", prof, (0.0,)).apply(image, np.random.default_rng(s))
                != image
            )
            for s in range(8)
        ]
        cover[name] = np.mean(hits)
    assert 0 < cover["short"] < cover["full"] / 2, cover


def test_bad_profiles_are_named():
    with pytest.raises(ValueError, match="unknown attack profile 'mild'; valid: paper, strong"):
        get_profile("mild")
    with pytest.raises(ValueError, match="unknown combine 'all'"):
        Profile("x", 1e-2, combine="all")
    with pytest.raises(ValueError, match="variance_unit must be positive"):
        Profile("x", 0.0)


def test_a_pair_gets_the_same_attack_with_independent_draws(image):
    prev, cur, attack = degrade_pair(image, image, 4, seed=3)
    assert not np.array_equal(prev, cur)
    _, _, again = degrade_pair(image, image, 4, seed=3)
    assert again == attack and degrade(image, 2, 7)[1] == degrade(image, 2, 7)[1]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"level": 5}, "level must be one of"),
        ({"level": 1, "noises": ("pink",)}, "unknown noise 'pink'"),
        ({"level": 1, "noises": "gaussian"}, "noises must be a non-empty tuple"),
        ({"level": 1, "noises": ("gaussian",), "strength": (0.5, 0.5)}, "one factor per noise"),
        ({"level": 1, "artifact": "smudge"}, "unknown artifact 'smudge'"),
    ],
)
def test_bad_attacks_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Attack(**kwargs)
