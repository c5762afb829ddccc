"""The Gymnasium environments: API conformance, determinism, memory over resets, bad input."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import simdata.envs  # noqa: F401 - registers the environments
from simdata.envs import ACTIONS_BY_NAME

SIZE = "96x48"
SMALL_HIGHWAY = {"lanes_count": 3, "vehicles_count": 10}


def _rss_mb() -> float:
    """Resident memory of this process (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.fixture
def town_env(towns_dir):
    # one at a time: libsumo runs one simulation per process
    env = gym.make("simdata/Town-v0", town=towns_dir / "town05", size=SIZE, warmup_s=5.0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def highway_env():
    env = gym.make("simdata/Highway3D-v0", config=SMALL_HIGHWAY, size=SIZE)
    yield env
    env.close()


def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in ("rgb", "labels", "depth"))


def test_town_env_passes_gymnasiums_checker(town_env):
    check_env(town_env.unwrapped, skip_render_check=True)
    obs, info = town_env.reset(seed=0)
    assert (
        obs["rgb"].shape == (48, 96, 3)
        and obs["labels"].shape == (48, 96)
        and obs["depth"].dtype == np.float32
    )
    assert town_env.observation_space.contains(obs)
    assert {"speed_mps", "lane_index", "collision"} <= set(info)


def test_highway3d_passes_gymnasiums_checker_and_keeps_highway_envs_reward(highway_env):
    check_env(highway_env.unwrapped, skip_render_check=True)
    obs, _ = highway_env.reset(seed=0)
    assert highway_env.observation_space.contains(obs)
    _, reward, terminated, truncated, info = highway_env.step(ACTIONS_BY_NAME["IDLE"])
    assert 0.0 <= reward <= 1.0 and "rewards" in info  # highway-env's own reward terms
    labels = obs["labels"]
    from simdata import classes

    assert {classes.ID["Road"], classes.ID["Sky"], classes.ID["Terrain"]} <= set(np.unique(labels).tolist())


def test_same_seed_same_first_observation(town_env, highway_env):
    for env in (town_env, highway_env):
        a, _ = env.reset(seed=5)
        env.step(ACTIONS_BY_NAME["FASTER"])
        b, _ = env.reset(seed=5)
        assert _same(a, b)
        c, _ = env.reset(seed=6)
        assert not _same(a, c)


def test_meta_actions_drive_the_sumo_ego(town_env):
    speeds = {}
    for name in ("FASTER", "SLOWER"):
        town_env.reset(seed=2)
        for _ in range(40):
            _, reward, terminated, truncated, info = town_env.step(ACTIONS_BY_NAME[name])
            assert -1.0 <= reward <= 1.0
            if terminated or truncated:
                break
        speeds[name] = info.get("speed_mps", 0.0)
    assert speeds["FASTER"] > speeds["SLOWER"] + 2.0


def _rss_growth_mb(env, resets: int) -> float:
    """RSS growth over resets 10..resets-1 (each followed by a step), after 10 resets to settle caches."""
    try:
        for seed in range(10):
            env.reset(seed=seed)
        before = _rss_mb()
        for seed in range(10, resets):
            env.reset(seed=seed)
            env.step(ACTIONS_BY_NAME["IDLE"])
        return _rss_mb() - before
    finally:
        env.close()


@pytest.mark.parametrize("resets", [40, pytest.param(100, marks=pytest.mark.slow)])
def test_resets_keep_memory_flat(towns_dir, resets):
    limit = 40.0 * (resets - 10) / 90  # 40 MB over 90 resets: far below one world or one GL context
    town = gym.make("simdata/Town-v0", town=towns_dir / "town05", size=SIZE, warmup_s=0.0)
    grown = _rss_growth_mb(town, resets)
    assert grown < limit, f"Town-v0: RSS grew {grown:.1f} MB over {resets - 10} resets"
    highway = gym.make("simdata/Highway3D-v0", config=SMALL_HIGHWAY, size=SIZE)
    grown = _rss_growth_mb(highway, resets)
    assert grown < limit, f"Highway3D-v0: RSS grew {grown:.1f} MB over {resets - 10} resets"


def test_close_releases_the_simulation_for_the_next_env(towns_dir):
    for _ in range(2):
        env = gym.make("simdata/Town-v0", town=towns_dir / "town05", size=SIZE, warmup_s=0.0)
        env.reset(seed=0)
        env.close()
        env.close()  # twice is harmless


def test_two_camera_environments_live_side_by_side():
    # one process, two GL contexts: closing one must leave the other drawing
    a = gym.make("simdata/Highway3D-v0", config=SMALL_HIGHWAY, size=SIZE, render_mode="rgb_array")
    b = gym.make("simdata/Highway3D-v0", config=SMALL_HIGHWAY, size=SIZE)
    try:
        first, _ = a.reset(seed=1)
        b.reset(seed=1)
        assert np.array_equal(a.render(), first["rgb"]) and b.render() is None
        a.close()
        again, _ = b.reset(seed=1)
        assert _same(first, again)
    finally:
        a.close()
        b.close()


def test_bad_input_gets_clear_errors(town_env):
    with pytest.raises(ValueError, match="unknown highway-env scenario 'autobahn'"):
        gym.make("simdata/Highway3D-v0", scenario="autobahn")
    with pytest.raises(ValueError, match="size must be WxH.*'256by128'"):
        gym.make("simdata/Highway3D-v0", size="256by128")
    with pytest.raises(ValueError, match="size must be 'WxH'"):
        gym.make("simdata/Highway3D-v0", size=256)
    with pytest.raises(ValueError, match="unknown weather 'Sunny'"):
        gym.make("simdata/Highway3D-v0", weather="Sunny")
    town_env.reset(seed=0)
    for action in (7, -1, "FASTER"):
        with pytest.raises(ValueError, match="outside the action space.*3=FASTER"):
            town_env.step(action)


def test_an_env_is_made_from_gymnasium_alone_with_the_module_prefix():
    """Gymnasium 1.x has no plugin entry points; its "module:id" form imports the module first."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('simdata.envs:simdata/Highway3D-v0', size=(64, 32))\n"
        "print(env.spec.id, env.observation_space['rgb'].shape)\n"
        "env.close()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["simdata/Highway3D-v0", "(32,", "64,", "3)"]
