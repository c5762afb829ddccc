"""Gymnasium environments with simdata's 3D ego camera. Importing this module registers them.

- ``simdata/Town-v0``: a SUMO town; the agent drives the ego with highway-env's
  meta-actions and sees RGB, exact labels and depth.
- ``simdata/Highway3D-v0``: any highway-env scenario (highway-v0 by default) with the same
  camera observation in place of highway-env's own; its reward and termination are kept.
  ``Camera3D`` is the wrapper that does it, for a highway-env environment you made yourself.

    import gymnasium as gym
    import simdata.envs  # noqa: F401 - registers the environments

    env = gym.make("simdata/Town-v0", style="downtown", size="256x128")
    obs, info = env.reset(seed=0)          # obs["rgb"] (128, 256, 3) uint8, ...
    obs, reward, terminated, truncated, info = env.step(3)   # FASTER
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from simdata import classes, seeds
from simdata.camera import Camera, parse_size
from simdata.render.weather import PRESETS, lighting, preset
from simdata.town import highway

# highway-env's DiscreteMetaAction, in its order
ACTIONS = {0: "LANE_LEFT", 1: "IDLE", 2: "LANE_RIGHT", 3: "FASTER", 4: "SLOWER"}
ACTIONS_BY_NAME = {name: index for index, name in ACTIONS.items()}
COLLISION_REWARD = -1.0


def _size(size) -> tuple[int, int]:
    if isinstance(size, str):
        return parse_size(size)
    if (
        isinstance(size, tuple | list)
        and len(size) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in size)
    ):
        return parse_size(f"{size[0]}x{size[1]}")
    raise ValueError(f"size must be 'WxH' (like '256x128') or a (width, height) pair; got {size!r}")


def _weather(name: str):
    if name not in PRESETS:
        raise ValueError(f"unknown weather {name!r}; use a preset: {', '.join(PRESETS)}")
    return lighting(preset(name))


def observation_space(camera: Camera) -> spaces.Dict:
    """rgb (H, W, 3) uint8, labels (H, W) uint8 class ids, depth (H, W) float32 metres (0 = sky)."""
    h, w = camera.height, camera.width
    return spaces.Dict(
        {
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "labels": spaces.Box(0, classes.N_CLASSES - 1, (h, w), np.uint8),
            "depth": spaces.Box(0.0, camera.far_m, (h, w), np.float32),
        }
    )


def _observation(frame, camera: Camera) -> dict[str, np.ndarray]:
    depth = np.clip(frame.depth.astype(np.float32, copy=False), 0.0, camera.far_m)
    return {"rgb": frame.rgb, "labels": frame.labels, "depth": depth}


def _check_action(space: spaces.Space, action) -> None:
    if not space.contains(action):
        raise ValueError(
            f"action {action!r} is outside the action space {space}; "
            f"the meta-actions are {', '.join(f'{k}={v}' for k, v in ACTIONS.items())}"
        )


def _ego_view(renderer, camera: Camera, snap, light, seed: int, last):
    """The frame from the ego's camera; `last` again when the ego has gone (collision, road end)."""
    e = snap.ego
    if e is None:
        return last
    return renderer.render(snap, camera.pose(e.center[0], e.center[1], e.yaw_rad), light, seed=seed)


def cache_dir() -> Path:
    """Where environments keep the towns they build: $SIMDATA_CACHE, or ~/.cache/simdata."""
    return Path(os.environ.get("SIMDATA_CACHE") or Path.home() / ".cache" / "simdata")


def town_for(style: str, seed: int) -> Path:
    """A built town of `style` (built once into the cache, then reused)."""
    from simdata.town.build import TownSpec, build_town  # noqa: PLC0415 - loaded when an environment is made, not when registered
    from simdata.town.recipe import get_style  # noqa: PLC0415 - loaded when an environment is made, not when registered

    recipe = get_style(style)
    if recipe.network.generator == "highway":
        raise ValueError(f"style {style!r} is a highway-env scene; use simdata/Highway3D-v0 for it")
    out = cache_dir() / "towns" / f"{style}-{seed}"
    info, _ = build_town(TownSpec("town01", recipe, seed), out, overwrite=True)
    return out / info.id


class TownEnv(gym.Env):
    """Drive the ego of a SUMO town by meta-actions, seeing through the 3D camera.

    Reward per step: the distance driven over the distance at the top target speed, in
    [0, 1]; a collision gives COLLISION_REWARD and ends the episode. An episode is
    truncated after `duration_s`. reset(seed=s) restarts SUMO with seed s, so the same
    seed gives the same first observation.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        town: str | os.PathLike | None = None,
        *,
        style: str = "downtown",
        town_seed: int = 0,
        size: str | tuple[int, int] = "256x128",
        fps: float = 10.0,
        weather: str = "ClearNoon",
        duration_s: float = 40.0,
        warmup_s: float = 30.0,
        target_speeds_mps: tuple[float, ...] = (0.0, 4.0, 8.0, 12.0, 16.0),
        render_mode: str | None = None,
    ) -> None:
        width, height = _size(size)
        if not 0 < fps <= 100:
            raise ValueError(f"fps must be in (0, 100], got {fps}")
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        if warmup_s < 0:
            raise ValueError(f"warmup_s must be >= 0, got {warmup_s}")
        if len(target_speeds_mps) < 2 or list(target_speeds_mps) != sorted(target_speeds_mps):
            raise ValueError(
                f"target_speeds_mps must be 2 or more increasing speeds, got {target_speeds_mps}"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        from simdata.world.kinds import load_world  # noqa: PLC0415 - loaded when an environment is made, not when registered

        self.town_dir = Path(town) if town is not None else town_for(style, town_seed)
        self.camera = Camera(width, height)
        self.light = _weather(weather)
        self.fps, self.duration_s, self.warmup_s = fps, duration_s, warmup_s
        self.target_speeds = tuple(float(v) for v in target_speeds_mps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": fps}
        self._world = load_world(self.town_dir)
        self.observation_space = observation_space(self.camera)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self._renderer = None
        self._sim = None
        self._frame = None

    # -- gymnasium -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        from simdata.town.traffic import Simulation  # noqa: PLC0415 - loaded when an environment is made, not when registered

        if self._sim is not None:
            self._sim.close()
            self._sim = None
        self._seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self._sim = Simulation(
            self.town_dir, seed=self._seed, step_length_s=1.0 / self.fps, warmup_s=self.warmup_s
        )
        self._sim.add_ego()
        self._speed_index = len(self.target_speeds) // 2
        self._sim.set_ego_speed(self.target_speeds[self._speed_index])
        self._steps, self._t0 = 0, self._sim.time_s
        snap = self._sim.snapshot()
        return self._observe(snap), self._info(snap, collided=False)

    def step(self, action):
        if self._sim is None:
            raise RuntimeError("call reset() before step()")
        _check_action(self.action_space, action)
        name = ACTIONS[int(action)]
        if name == "LANE_LEFT":
            self._sim.change_ego_lane(+1)
        elif name == "LANE_RIGHT":
            self._sim.change_ego_lane(-1)
        elif name in ("FASTER", "SLOWER"):
            step = 1 if name == "FASTER" else -1
            self._speed_index = min(max(self._speed_index + step, 0), len(self.target_speeds) - 1)
            self._sim.set_ego_speed(self.target_speeds[self._speed_index])
        snap = self._sim.step()
        self._steps += 1
        collided = self._sim.ego_collided()
        terminated = collided or snap.ego is None
        if collided:
            reward = COLLISION_REWARD
        elif snap.ego is None:
            reward = 0.0
        else:
            reward = float(np.clip(snap.ego.speed_mps / self.target_speeds[-1], 0.0, 1.0))
        truncated = (snap.time_s - self._t0) >= self.duration_s - 1e-9
        return self._observe(snap), reward, bool(terminated), bool(truncated), self._info(snap, collided)

    def render(self):
        if self.render_mode == "rgb_array" and self._frame is not None:
            return self._frame.rgb
        return None

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    # -- helpers -------------------------------------------------------------------------
    def _observe(self, snap) -> dict[str, np.ndarray]:
        if self._renderer is None:
            from simdata.render.renderer import Renderer  # noqa: PLC0415 - loaded when an environment is made, not when registered

            world, atlas, _ = self._world
            self._renderer = Renderer(world, atlas, self.camera)
        seed = seeds.frame_seed(self._seed, self._steps)
        self._frame = _ego_view(self._renderer, self.camera, snap, self.light, seed, self._frame)
        return _observation(self._frame, self.camera)

    def _info(self, snap, collided: bool) -> dict[str, Any]:
        info: dict[str, Any] = {"time_s": snap.time_s - self._t0, "collision": collided}
        if snap.ego is not None:
            lane, lanes = self._sim.ego_lane()
            info.update(speed_mps=snap.ego.speed_mps, lane_index=lane, lanes=lanes)
        return info


class Camera3D(gym.Wrapper):
    """Any highway-env environment, observed through simdata's 3D ego camera.

    The observation is the Dict of rgb, labels and depth (as simdata/Town-v0 gives); the
    action space, reward, termination and info are highway-env's own. The 3D world is
    built from the environment's road network on reset and kept while the network stays
    the same. Roadside numbers (trees, lamps, signs) come from the town `style`.
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        size: str | tuple[int, int] = "256x128",
        weather: str = "ClearNoon",
        style: str = "motorway",
        max_length_m: float = 3000.0,
    ) -> None:
        super().__init__(env)
        from simdata.town.recipe import get_style  # noqa: PLC0415 - loaded when an environment is made, not when registered

        if not hasattr(env.unwrapped, "road"):
            raise ValueError(f"{env} is not a highway-env environment (it has no road)")
        width, height = _size(size)
        self.camera = Camera(width, height)
        self.light = _weather(weather)
        self.recipe = get_style(style)
        self.max_length_m = max_length_m
        self.observation_space = observation_space(self.camera)
        self._ids = highway.VehicleIds()
        self._key: str | None = None
        self._renderer = None
        self._frame = None

    def _road_key(self, lanes) -> str:
        digest = hashlib.sha256()
        for lane in lanes:
            digest.update(lane.id.encode())
            digest.update(np.round(lane.centre, 2).tobytes())
        return digest.hexdigest()

    def _ensure_world(self) -> None:
        from simdata.render.renderer import Renderer  # noqa: PLC0415 - loaded when an environment is made, not when registered
        from simdata.world.materials import build_atlas, build_materials  # noqa: PLC0415 - loaded when an environment is made, not when registered
        from simdata.world.motorway import build_highway_world  # noqa: PLC0415 - loaded when an environment is made, not when registered

        lanes = highway.road_lanes(self.env.unwrapped.road, self.max_length_m)
        key = self._road_key(lanes)
        if key == self._key and self._renderer is not None:
            return
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        world = build_highway_world(lanes, self.recipe, seed=0)
        atlas = build_atlas(build_materials(self.recipe, seed=0))
        self._renderer = Renderer(world, atlas, self.camera)
        self._key = key

    def _observe(self) -> dict[str, np.ndarray]:
        u = self.env.unwrapped
        snap = highway.snapshot(self.env, self._ids, float(getattr(u, "time", 0.0)))
        seed = seeds.frame_seed(self._seed, self._steps)
        self._frame = _ego_view(self._renderer, self.camera, snap, self.light, seed, self._frame)
        return _observation(self._frame, self.camera)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        _, info = self.env.reset(seed=seed, options=options)
        self._seed = int(seed) if seed is not None else 0
        self._steps = 0
        self._ids.reset()
        self._ensure_world()
        return self._observe(), info

    def step(self, action):
        space = self.env.action_space
        if isinstance(space, spaces.Discrete):
            _check_action(space, action)
        elif not space.contains(np.asarray(action, dtype=space.dtype)):
            raise ValueError(f"action {action!r} is outside the action space {space}")
        _, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        return self._observe(), reward, terminated, truncated, info

    def render(self):
        return self._frame.rgb if self._frame is not None else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


class Highway3DEnv(gym.Env):
    """A highway-env scenario (highway, merge, roundabout, intersection, racetrack) seen by the 3D camera.

    simdata/Highway3D-v0. Actions, reward, termination and info are the scenario's own;
    `config` updates its highway-env config. The observation is Town-v0's Dict.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        scenario: str = "highway",
        config: dict[str, Any] | None = None,
        *,
        size: str | tuple[int, int] = "256x128",
        weather: str = "ClearNoon",
        style: str = "motorway",
        render_mode: str | None = None,
    ) -> None:
        _size(size)  # fail on a bad size or weather before highway-env is started
        _weather(weather)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._camera = Camera3D(highway.make_env(scenario, config), size=size, weather=weather, style=style)
        inner = self._camera.env.unwrapped
        self.metadata = {**self.metadata, "render_fps": inner.config.get("policy_frequency", 1)}
        self.action_space = self._camera.action_space
        self.observation_space = self._camera.observation_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._camera.reset(seed=seed, options=options)

    def step(self, action):
        return self._camera.step(action)

    def render(self):
        return self._camera.render() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._camera.close()
        super().close()


def register() -> None:
    """Register simdata/Town-v0 and simdata/Highway3D-v0 (done on import)."""
    registered = gym.envs.registry
    if "simdata/Town-v0" not in registered:
        gym.register("simdata/Town-v0", entry_point="simdata.envs:TownEnv")
    if "simdata/Highway3D-v0" not in registered:
        gym.register("simdata/Highway3D-v0", entry_point="simdata.envs:Highway3DEnv")


register()
