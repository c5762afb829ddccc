"""highway-env as a source of scenes: its road networks as lanes, its vehicles as posed boxes.

This is the only module that imports highway_env. highway-env's y axis points right of its
x axis (screen coordinates), so every position is mirrored (y -> -y) and every heading
negated on the way in; after that, traffic drives on the right in simdata's x-east,
y-north frame, exactly as in the SUMO towns.
"""

from __future__ import annotations

import json
import math
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simdata.snapshot import (
    SIGNAL_BLINKER_LEFT,
    SIGNAL_BLINKER_RIGHT,
    SIGNAL_BRAKELIGHT,
    Snapshot,
    VehicleState,
)
from simdata.town.recipe import HIGHWAY_SCENARIOS

# the terrain around a scene's lanes: its world reaches this far beyond the road
SCENE_MARGIN_M = 160.0
SCENARIOS = HIGHWAY_SCENARIOS  # highway-env's scenarios, by the names simdata uses for them
LINE_TYPES = ("none", "striped", "continuous", "continuous")  # highway-env's LineType 0..3
VEHICLE_HEIGHT_M = 1.5  # highway-env's vehicles are flat boxes: give them a car's height
SAMPLE_M = 2.0  # curved lanes are sampled this often
BRAKING_MPS2 = -0.5  # brake lights show under this acceleration
EGO_ID = "ego"
LANES_FILE = "lanes.json"  # a highway town's road geometry, as net.net.xml is a SUMO town's


def import_highway_env():
    """gymnasium and highway_env, with the fix in the message if either is missing."""
    try:
        import gymnasium  # noqa: PLC0415 - highway-env and gymnasium load on first use
        import highway_env  # noqa: F401, PLC0415 - registers highway-env's environments
    except ImportError as err:
        raise ImportError(
            "highway-env is not installed; run `make setup`, or `pip install highway-env==1.12.1`"
        ) from err
    return gymnasium


def env_id(scenario: str) -> str:
    """highway-env's environment id of a scenario name (highway, merge, roundabout, ...)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown highway-env scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")
    return SCENARIOS[scenario]


def make_env(scenario: str, config: dict[str, Any] | None = None, **kwargs):
    """A highway-env environment for `scenario`, its default config updated with `config`.

    Keys of `config` that the scenario does not have are refused, so a typo is not ignored.
    """
    gym = import_highway_env()
    env = gym.make(env_id(scenario), **kwargs)
    if config:
        known = env.unwrapped.default_config()
        unknown = sorted(set(config) - set(known))
        if unknown:
            env.close()
            raise ValueError(
                f"highway-env scenario {scenario!r} has no config key(s) {unknown}; "
                f"valid keys: {', '.join(sorted(known))}"
            )
        env.unwrapped.configure(config)
    return env


def mirror(xy) -> tuple[float, float]:
    """highway-env (x, y-right) to simdata (x east, y north)."""
    return float(xy[0]), -float(xy[1])


@dataclass(frozen=True, eq=False)
class RoadLane:
    """One highway-env lane in simdata's frame: centre line, borders and how they are painted."""

    id: str
    # (from node, to node, index) in highway-env's road network
    key: tuple[str, str, int]
    # (N, 2) float64 [m]; `left` and `right` as seen by traffic driving along the lane
    centre: np.ndarray
    left: np.ndarray
    right: np.ndarray
    width_m: float
    # "none" | "striped" | "continuous" for the left and the right border
    left_line: str
    right_line: str
    speed_mps: float

    @property
    def length_m(self) -> float:
        return float(np.sum(np.hypot(*np.diff(self.centre, axis=0).T)))


def _stations(lane, max_length_m: float) -> np.ndarray:
    length = min(float(lane.length), max_length_m)
    if type(lane).__name__ == "StraightLane":
        return np.array([0.0, length])
    n = max(2, int(math.ceil(length / SAMPLE_M)) + 1)
    return np.linspace(0.0, length, n)


def road_lanes(road, max_length_m: float = 3000.0) -> list[RoadLane]:
    """Every lane of a highway-env road, sampled and mirrored; long lanes cut at `max_length_m`."""
    if not max_length_m > 0:
        raise ValueError(f"max_length_m must be positive, got {max_length_m}")
    out = []
    for start, ends in road.network.graph.items():
        for end, lanes in ends.items():
            for index, lane in enumerate(lanes):
                s = _stations(lane, max_length_m)
                half = np.array([lane.width_at(v) / 2.0 for v in s])
                # highway-env's lateral axis points to the driver's right
                centre = np.array([mirror(lane.position(v, 0.0)) for v in s])
                left = np.array([mirror(lane.position(v, -h)) for v, h in zip(s, half)])
                right = np.array([mirror(lane.position(v, h)) for v, h in zip(s, half)])
                types = [LINE_TYPES[int(t)] for t in lane.line_types]
                out.append(
                    RoadLane(
                        id=f"{start}>{end}>{index}",
                        key=(str(start), str(end), index),
                        centre=centre,
                        left=left,
                        right=right,
                        width_m=float(np.mean(half) * 2.0),
                        left_line=types[0],
                        right_line=types[1],
                        speed_mps=float(getattr(lane, "speed_limit", None) or 20.0),
                    )
                )
    if not out:
        raise ValueError("the highway-env road has no lanes")
    return out


def write_lanes(path: Path, lanes: list[RoadLane]) -> None:
    """The lanes as JSON (centimetre precision), so a town's world builds without highway-env."""

    def pts(a: np.ndarray) -> list[list[float]]:
        return np.round(a, 2).tolist()

    rows = [
        {
            "id": lane.id,
            "key": list(lane.key),
            "centre": pts(lane.centre),
            "left": pts(lane.left),
            "right": pts(lane.right),
            "width_m": round(lane.width_m, 3),
            "left_line": lane.left_line,
            "right_line": lane.right_line,
            "speed_mps": round(lane.speed_mps, 3),
        }
        for lane in lanes
    ]
    Path(path).write_text(json.dumps({"lanes": rows}, separators=(",", ":")) + "\n", encoding="utf-8")


def read_lanes(path: Path) -> list[RoadLane]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; rebuild the town with `simdata towns --overwrite`")
    rows = json.loads(path.read_text(encoding="utf-8"))["lanes"]
    return [
        RoadLane(
            id=r["id"],
            key=(r["key"][0], r["key"][1], int(r["key"][2])),
            centre=np.array(r["centre"], dtype=np.float64),
            left=np.array(r["left"], dtype=np.float64),
            right=np.array(r["right"], dtype=np.float64),
            width_m=float(r["width_m"]),
            left_line=r["left_line"],
            right_line=r["right_line"],
            speed_mps=float(r["speed_mps"]),
        )
        for r in rows
    ]


def scene_lanes(layout, seed: int = 0) -> list[RoadLane]:
    """The lanes of a recipe's highway layout (simdata.town.recipe.HighwayLayout), from highway-env."""
    env = make_env(layout.scenario, layout.config())
    try:
        env.reset(seed=seed)
        return road_lanes(env.unwrapped.road, layout.max_length_m)
    finally:
        env.close()


def _signals(vehicle) -> int:
    bits = 0
    action = getattr(vehicle, "action", None) or {}
    if float(action.get("acceleration", 0.0)) < BRAKING_MPS2:
        bits |= SIGNAL_BRAKELIGHT
    target = getattr(vehicle, "target_lane_index", None)
    if target is not None and target != vehicle.lane_index and vehicle.road is not None:
        # the vehicle's lateral offset from the lane it is changing to: right of it means going left
        lateral = vehicle.road.network.get_lane(target).local_coordinates(vehicle.position)[1]
        if abs(lateral) > 0.3:
            bits |= SIGNAL_BLINKER_LEFT if lateral > 0 else SIGNAL_BLINKER_RIGHT
    return bits


def vehicle_state(vehicle, vehicle_id: str) -> VehicleState:
    """A highway-env vehicle as simdata's box: centre on the road, heading mirrored."""
    x, y = mirror(vehicle.position)
    return VehicleState(
        id=vehicle_id,
        type="passenger",
        vclass="passenger",
        center=(x, y, VEHICLE_HEIGHT_M / 2.0),
        yaw_rad=-float(vehicle.heading),
        length_m=float(vehicle.LENGTH),
        width_m=float(vehicle.WIDTH),
        height_m=VEHICLE_HEIGHT_M,
        speed_mps=float(vehicle.speed),
        signals=_signals(vehicle),
    )


class VehicleIds:
    """Stable string ids for highway-env's vehicles (it has none): ego, then hw0, hw1, ... by first sight."""

    def __init__(self) -> None:
        self._ids: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._next = 0

    def reset(self) -> None:
        self._ids = weakref.WeakKeyDictionary()
        self._next = 0

    def __call__(self, vehicle, ego) -> str:
        if vehicle is ego:
            return EGO_ID
        vid = self._ids.get(vehicle)
        if vid is None:
            vid = self._ids[vehicle] = f"hw{self._next}"
            self._next += 1
        return vid


def snapshot(env, ids: VehicleIds, time_s: float) -> Snapshot:
    """Every vehicle of a highway-env environment, with its controlled vehicle as the ego."""
    u = env.unwrapped
    ego = u.vehicle
    vehicles = tuple(vehicle_state(v, ids(v, ego)) for v in u.road.vehicles)
    return Snapshot(
        time_s=time_s,
        vehicles=vehicles,
        persons=(),
        lights={},
        ego=next((v for v in vehicles if v.id == EGO_ID), None),
    )


class HighwayTraffic:
    """highway-env traffic stepped on its own, for recording: the ego drives itself (IDM and MOBIL).

    The same interface as simdata.town.traffic.Simulation where recording needs it:

        with HighwayTraffic("roundabout", seed=3, step_length_s=0.1) as sim:
            sim.add_ego()
            snap = sim.step()
    """

    def __init__(
        self,
        scenario: str,
        *,
        config: dict[str, Any] | None = None,
        seed: int = 0,
        step_length_s: float = 0.1,
        warmup_s: float = 0.0,
    ) -> None:
        if not step_length_s > 0:
            raise ValueError(f"step_length_s must be positive, got {step_length_s}")
        if warmup_s < 0:
            raise ValueError(f"warmup_s must be >= 0, got {warmup_s}")
        from highway_env.vehicle.behavior import IDMVehicle  # noqa: PLC0415 - loaded by make_env

        self.scenario = scenario
        self.step_length_s = step_length_s
        self.env = make_env(scenario, config)
        self.env.reset(seed=seed)
        u = self.env.unwrapped
        # the ego is replaced by a self-driving copy: recording needs no agent
        driver = IDMVehicle.create_from(u.vehicle)
        if hasattr(u.vehicle, "route"):
            driver.route = list(u.vehicle.route or [])
        index = u.road.vehicles.index(u.vehicle)
        u.road.vehicles[index] = driver
        u.controlled_vehicles = [driver]
        self._ids = VehicleIds()
        self._time = 0.0
        for _ in range(int(round(warmup_s / step_length_s))):
            self._advance()

    @property
    def ego_id(self) -> str:
        return EGO_ID

    @property
    def time_s(self) -> float:
        return self._time

    def add_ego(self) -> str:
        """The ego exists from the start in highway-env; kept for Simulation's interface."""
        return EGO_ID

    def _advance(self) -> None:
        road = self.env.unwrapped.road
        road.act()
        road.step(self.step_length_s)
        self._time += self.step_length_s

    def step(self) -> Snapshot:
        self._advance()
        return self.snapshot()

    def snapshot(self) -> Snapshot:
        return snapshot(self.env, self._ids, self._time)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None

    def __enter__(self) -> HighwayTraffic:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def lanes_stats(lanes: list[RoadLane]) -> dict[str, float | int]:
    """Size of a highway-env scene in the numbers of simdata.town.network.Network.stats."""
    xs = np.concatenate([lane.centre[:, 0] for lane in lanes])
    ys = np.concatenate([lane.centre[:, 1] for lane in lanes])
    edges: dict[tuple[str, str], list[RoadLane]] = {}
    for lane in lanes:
        edges.setdefault(lane.key[:2], []).append(lane)
    return {
        "road_km": round(sum(max(ln.length_m for ln in e) for e in edges.values()) / 1000.0, 3),
        "lane_km": round(sum(lane.length_m for lane in lanes) / 1000.0, 3),
        "sidewalk_km": 0.0,
        "junctions": 0,
        "signalised_junctions": 0,
        "traffic_lights": 0,
        "crossings": 0,
        "max_lanes": max(len(e) for e in edges.values()),
        "routes": {},
        "area_km2": round(
            float((xs.max() - xs.min() + 2 * SCENE_MARGIN_M) * (ys.max() - ys.min() + 2 * SCENE_MARGIN_M))
            / 1e6,
            3,
        ),
    }
