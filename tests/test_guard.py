"""The Gymnasium wrappers: attack an RGB observation, then guard it with a restorer."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from driveguard.envs import AttackObservation, GuardObservation
from driveguard.metrics import image_metrics
from driveguard.train import TrainConfig, train


class _Gradients(gym.Env):
    """Frames like the tiny training set's (moving gradients, 64x32) as an rgb observation."""

    observation_space = spaces.Dict({"rgb": spaces.Box(0, 255, (32, 64, 3), np.uint8)})
    action_space = spaces.Discrete(2)

    def __init__(self) -> None:
        self.t = 0

    def _obs(self):
        y, x = np.mgrid[0:32, 0:64].astype(np.float32)
        rgb = np.stack([(x + 3 * self.t) % 64 / 64, y / 32, np.full_like(x, 0.4)], axis=2)
        return {"rgb": (rgb * 255).astype(np.uint8)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 20, {}


@pytest.fixture(scope="module")
def restorer(synthetic_dataset, tmp_path_factory):
    """An STAE trained long enough on the tiny set to clean its frames."""

    root = tmp_path_factory.mktemp("guard")
    data = synthetic_dataset(
        root / "ds", {"train": ["town01"], "val": ["town02"], "test": ["town03"]}, frames=12
    )
    cfg = TrainConfig(data=str(data), out=str(root / "stae"), model="stae", max_steps=300, batch_size=4,
                      crop=(64, 32), val_frames=1, device="cpu")  # fmt: skip
    train(cfg, progress=False)
    return root / "stae"


def test_the_wrappers_pass_gymnasiums_checker(restorer):
    env = GuardObservation(AttackObservation(_Gradients(), level=3), run=restorer)
    check_env(env, skip_render_check=True)


def test_guarding_an_attacked_observation_brings_it_closer_to_the_clean_one(restorer):
    attacked = AttackObservation(_Gradients(), level=3)
    guarded = GuardObservation(attacked, run=restorer)
    obs, _ = guarded.reset(seed=0)
    gains = []
    for _ in range(8):
        obs, *_ = guarded.step(0)
        clean = attacked.clean / 255.0  # this step's frame before the attack
        before = image_metrics(guarded.seen / 255.0, clean)["psnr"]  # the attack alone
        after = image_metrics(obs["rgb"] / 255.0, clean)["psnr"]
        gains.append(after - before)
    assert min(gains) > 0, gains


def test_reset_clears_the_previous_frame_and_attacks_are_seeded(restorer):
    attacked = AttackObservation(_Gradients(), level=4)
    a, _ = attacked.reset(seed=3)
    b, _ = attacked.reset(seed=3)
    c, _ = attacked.reset(seed=4)
    assert np.array_equal(a["rgb"], b["rgb"]) and not np.array_equal(a["rgb"], c["rgb"])
    guarded = GuardObservation(_Gradients(), run=restorer)
    first, _ = guarded.reset(seed=0)
    guarded.step(0)
    assert guarded.stream.previous is not None
    again, _ = guarded.reset(seed=0)
    assert np.array_equal(first["rgb"], again["rgb"])  # nothing carried over from the last episode


def test_bad_wrapping_is_named(restorer):
    with pytest.raises(ValueError, match="attack level must be 0-4"):
        AttackObservation(_Gradients(), level=7)
    with pytest.raises(ValueError, match="no 'camera' entry"):
        AttackObservation(_Gradients(), level=1, key="camera")
    with pytest.raises(ValueError, match="give exactly one of run= and onnx="):
        GuardObservation(_Gradients())


def test_a_guarded_highway3d_passes_the_checker(restorer):
    import simdata.envs  # noqa: F401 - registers the environments

    env = gym.make("simdata/Highway3D-v0", config={"lanes_count": 3, "vehicles_count": 5}, size="96x48")
    try:
        guarded = GuardObservation(AttackObservation(env, level=2), run=restorer)
        check_env(guarded, skip_render_check=True)
        obs, _ = guarded.reset(seed=0)
        assert obs["rgb"].shape == (48, 96, 3) and guarded.observation_space.contains(obs)
    finally:
        env.close()


def test_the_env_bench_times_plain_attacked_and_guarded_steps(restorer, capsys):
    from driveguard.cli import main

    args = ["bench", "--env", "highway3d", "--run", str(restorer), "--size", "64x32", "--steps", "3"]
    assert main([*args, "--repeats", "1", "--level", "4"]) == 0
    result = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert set(result["steps_per_s"]) == {"plain", "attacked", "guarded"}
    assert all(v > 0 for v in result["steps_per_s"].values()) and result["level"] == 4
    assert result["psnr_db"]["attacked"] < 30  # a level-4 attack is not the clean frame
    assert main(["bench", "--env", "town"]) == 2
    assert "give the restorer: --run RUN_DIR or --onnx FILE.onnx" in capsys.readouterr().err
