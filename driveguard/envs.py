"""Gymnasium wrappers that put DriveGuard between a camera and an agent.

- `AttackObservation(env, level)` attacks the RGB observation at `level` (0-4): one attack is
  drawn per episode at reset (as a tampered camera would keep it), with fresh noise every
  step, all seeded by the reset seed.
- `GuardObservation(env, run=... | onnx=...)` restores the RGB observation with a trained
  restorer, carrying the previous (seen) frame across steps for STAE; reset clears it. With
  `detector=` (a train-detect run or its ONNX export) it restores only the observations the
  detector flags as attacked, and passes the others through.

Both work on `simdata/Town-v0`, `simdata/Highway3D-v0` or any environment whose observation
is an (H, W, 3) uint8 Box, or a Dict with such a Box under `key`:

    env = GuardObservation(AttackObservation(gym.make("simdata/Town-v0"), level=3), run="runs/stae")
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from driveguard import seeds
from driveguard.degrade import DEFAULT_PROFILE, sample_attack, to_float, to_uint8


def _rgb_space(env: gym.Env, key: str | None) -> spaces.Box:
    space = env.observation_space
    if key is not None:
        if not isinstance(space, spaces.Dict) or key not in space.spaces:
            raise ValueError(f"the observation has no {key!r} entry (its space: {space}); pass key=...")
        space = space[key]
    elif isinstance(space, spaces.Dict):
        raise ValueError(f"the observation is a Dict ({list(space.spaces)}); pass key= for the RGB entry")
    if not (isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3
            and space.shape[2] == 3):  # fmt: skip
        raise ValueError(f"the observation to guard must be an (H, W, 3) uint8 image, got {space}")
    return space


class _RGBWrapper(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, key: str | None) -> None:
        super().__init__(env)
        self.key = "rgb" if key is None and isinstance(env.observation_space, spaces.Dict) else key
        _rgb_space(env, self.key)

    def _get(self, obs) -> np.ndarray:
        return obs[self.key] if self.key is not None else obs

    def _put(self, obs, rgb: np.ndarray):
        if self.key is None:
            return rgb
        return {**obs, self.key: rgb}

    def observation(self, obs):
        return self._put(obs, self.transform(self._get(obs)))

    def transform(self, rgb: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class AttackObservation(_RGBWrapper, gym.utils.RecordConstructorArgs):
    """Attack the RGB observation at `level` under the attack `profile`, seeded by reset's seed."""

    def __init__(
        self, env: gym.Env, level: int, *, attacks: str = DEFAULT_PROFILE, key: str | None = None
    ) -> None:
        if level not in range(5):
            raise ValueError(f"attack level must be 0-4, got {level!r}")
        gym.utils.RecordConstructorArgs.__init__(self, level=level, attacks=attacks, key=key)
        super().__init__(env, key)
        self.level, self.attacks = level, attacks
        self._rng = np.random.default_rng(0)
        self._attack = None
        self.clean: np.ndarray | None = None  # the last observation before the attack

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = seeds.stream(seed, seeds.GUARD_ATTACKS)
        self._attack = sample_attack(self.level, self._rng, self.attacks)
        return super().reset(seed=seed, options=options)

    def transform(self, rgb: np.ndarray) -> np.ndarray:
        self.clean = rgb
        return to_uint8(self._attack.apply(to_float(rgb), self._rng))


class GuardObservation(_RGBWrapper, gym.utils.RecordConstructorArgs):
    """Restore the RGB observation with a restorer run (torch) or an exported ONNX file; with
    `detector` (a train-detect run or its export) only observations it flags are restored."""

    def __init__(
        self,
        env: gym.Env,
        *,
        run=None,
        onnx=None,
        detector=None,
        key: str | None = None,
        device: str = "cpu",
    ) -> None:
        from driveguard.restore import OnnxRestorer, Stream, TorchRestorer, load_gate  # noqa: PLC0415 - torch or ONNX Runtime, on use

        if (run is None) == (onnx is None):
            raise ValueError("give exactly one of run= and onnx=")
        gym.utils.RecordConstructorArgs.__init__(
            self, run=run, onnx=onnx, detector=detector, key=key, device=device
        )
        super().__init__(env, key)
        restorer = OnnxRestorer(onnx) if onnx is not None else TorchRestorer(run, device)
        self.stream = Stream(restorer, load_gate(detector, device))
        self.seen: np.ndarray | None = None  # the last observation it was given, before restoring

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self.stream.reset()  # a new episode has no previous frame
        return super().reset(seed=seed, options=options)

    def transform(self, rgb: np.ndarray) -> np.ndarray:
        self.seen = rgb
        return to_uint8(self.stream(to_float(rgb)))
