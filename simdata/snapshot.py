"""What moves, at one simulation time: the snapshot types every layer shares, and the
`Traffic` protocol that SUMO's and highway-env's traffic both follow.

Frames are x east, y north, z up, metres; headings are radians, 0 = east, counter-clockwise.
Pure data: nothing here imports SUMO, highway-env, shapely or OpenGL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol

# SUMO's signal bits (TraCI VEH_SIGNAL_*).
SIGNAL_BLINKER_RIGHT = 1 << 0
SIGNAL_BLINKER_LEFT = 1 << 1
SIGNAL_BRAKELIGHT = 1 << 3


def yaw_from_sumo_angle(angle_deg: float) -> float:
    """SUMO's compass angle (0 = north, clockwise) to a yaw in radians (0 = east, CCW)."""
    return math.radians(90.0 - angle_deg)


@dataclass(frozen=True)
class VehicleState:
    """A vehicle as a 3D box standing on the road (z = 0 is the road surface)."""

    id: str
    # the vType id: passenger | van | bus | truck (or an imported type)
    type: str
    vclass: str
    # box centre (x, y, z) [m]
    center: tuple[float, float, float]
    # heading [rad], 0 = east, counter-clockwise
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    speed_mps: float
    # SUMO's signal bit field
    signals: int
    # standing on a parking lane for the whole run (not in SUMO)
    parked: bool = False

    @property
    def braking(self) -> bool:
        return bool(self.signals & SIGNAL_BRAKELIGHT)

    @property
    def blinker_left(self) -> bool:
        return bool(self.signals & SIGNAL_BLINKER_LEFT)

    @property
    def blinker_right(self) -> bool:
        return bool(self.signals & SIGNAL_BLINKER_RIGHT)


@dataclass(frozen=True)
class PersonState:
    """A pedestrian standing or walking."""

    id: str
    # position on the ground (x, y) [m]
    position: tuple[float, float]
    # heading [rad], 0 = east, counter-clockwise
    yaw_rad: float
    speed_mps: float


@dataclass(frozen=True)
class Snapshot:
    """Everything that moves, at one simulation time."""

    time_s: float
    vehicles: tuple[VehicleState, ...]
    persons: tuple[PersonState, ...]
    # traffic-light id -> state string; character i is link i (r, y, g, G, ...)
    lights: dict[str, str]
    ego: VehicleState | None


class Traffic(Protocol):
    """A town's moving traffic, stepped at a fixed step length: SUMO's
    `simdata.town.traffic.Simulation` or highway-env's `simdata.town.highway.HighwayTraffic`.
    The recorder and the renderer need no more than this."""

    step_length_s: float

    @property
    def ego_id(self) -> str | None: ...

    def add_ego(self) -> str: ...

    def time_s(self) -> float: ...

    def step(self) -> Snapshot: ...

    def snapshot(self) -> Snapshot: ...

    def close(self) -> None: ...

    def __enter__(self) -> Traffic: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
