"""Runs a town's traffic in SUMO (through libsumo) and gives per-step snapshots.

This is the only module that imports libsumo. A snapshot holds every vehicle as a 3D box
(centre, not SUMO's front bumper), every person, and the state of every traffic-light link.
An ego vehicle can be inserted or chosen; it is kept driving for as long as the simulation
runs: given a new destination before its route ends, and re-routed when stuck.

A town is populated before its warm-up: vehicles are placed along its car lanes (the
style's `vehicles_per_lane_km`, in the mix of its demand) with far destinations, so the
streets are busy from the first step, not only once the fringe's demand has driven in.
Cars and vans stand on the kerbside parking lanes (the style's `parked_share` of their
spaces, drawn by the seed); SUMO never sees them, as no traffic may enter those lanes, and
every snapshot lists them after the moving vehicles, with `parked` set.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType

import numpy as np
from shapely.geometry import LineString

from simdata import seeds
from simdata.snapshot import PersonState, Snapshot, VehicleState, yaw_from_sumo_angle
from simdata.town.build import NET_FILE, SUMOCFG_FILE, VTYPES
from simdata.town.info import read_town
from simdata.town.network import Network, read_network
from simdata.town.recipe import VEHICLE_CLASSES

EGO_ID = "ego"
_STUCK_AFTER_S = 20.0
_ROUTE_LOOKAHEAD = 3  # give a new destination when this few edges remain
_TOWN_PREFIX = "town."  # the vehicles placed along the lanes at the start
_TOWN_REROUTE_S = 5.0  # how often they are checked for a new destination
PARKED_PREFIX = "parked."
_PARK_CLEAR_M = 6.0  # no car parks this close to either end of a parking lane (junctions, crossings)
_PARK_GAP_M = (0.6, 2.5)  # bumper to bumper
_PARKED_VAN_SHARE = 0.15
_TREE_PIT_M = 1.6  # the length of parking lane a tree pit takes


def _import_libsumo():
    try:
        import libsumo  # noqa: PLC0415 - the one place that loads it
    except ImportError as err:
        raise ImportError(
            "libsumo is not installed; run `make setup`, or "
            "`pip install libsumo==1.28.0` in the active environment"
        ) from err
    return libsumo


def parking_tree_spots(network: Network, spacing_m: float) -> dict[str, list[float]]:
    """Where trees stand in pits in the parking lanes (the roadside plants them, parked cars
    leave them room): lane id -> distances along the lane [m]. None when spacing_m is 0."""
    if spacing_m <= 0:
        return {}
    spots = {}
    for lane in network.parking_lanes():
        length = LineString(lane.shape).length
        at = np.arange(_PARK_CLEAR_M + spacing_m / 2.0, length - _PARK_CLEAR_M, spacing_m)
        if len(at):
            spots[lane.id] = [float(s) for s in at]
    return spots


def parked_vehicles(
    network: Network, share: float, seed: int, trees: dict[str, list[float]] | None = None
) -> tuple[VehicleState, ...]:
    """Cars and vans along the network's parking lanes, bumper to bumper with seeded gaps, in
    `share` of the spaces and clear of the tree pits `trees` (parking_tree_spots); each faces
    its lane's direction of travel, as the law asks."""
    rng = seeds.stream(seed, seeds.PARKED_CARS)
    trees = trees or {}
    out = []
    for lane in sorted(network.parking_lanes(), key=lambda ln: ln.id):
        line = LineString(lane.shape)
        pits = trees.get(lane.id, [])
        at, k = _PARK_CLEAR_M + float(rng.uniform(0.0, _PARK_GAP_M[1])), 0
        while True:
            kind = "van" if rng.random() < _PARKED_VAN_SHARE else "passenger"
            vtype = VTYPES[kind]
            length, width, height = (float(vtype[key]) for key in ("length", "width", "height"))
            if at + length > line.length - _PARK_CLEAR_M:
                break
            pit = next(
                (t for t in pits if t - _TREE_PIT_M / 2.0 < at + length and t + _TREE_PIT_M / 2.0 > at), None
            )
            if pit is not None:
                at = pit + _TREE_PIT_M / 2.0 + float(rng.uniform(*_PARK_GAP_M))
                continue
            if rng.random() < share:
                a, b = line.interpolate(at), line.interpolate(at + length)
                out.append(
                    VehicleState(
                        id=f"{PARKED_PREFIX}{lane.id}.{k}",
                        type=kind,
                        vclass=vtype["vClass"],
                        center=((a.x + b.x) / 2.0, (a.y + b.y) / 2.0, height / 2.0),
                        yaw_rad=math.atan2(b.y - a.y, b.x - a.x),
                        length_m=length,
                        width_m=width,
                        height_m=height,
                        speed_mps=0.0,
                        signals=0,
                        parked=True,
                    )
                )
            at += length + float(rng.uniform(*_PARK_GAP_M))
            k += 1
    return tuple(out)


class Simulation:
    """One town's traffic. Only one can run per process (libsumo is a singleton).

    Use as a context manager, or call close():

        with Simulation(town_dir, seed=1, warmup_s=60) as sim:
            sim.add_ego()
            for _ in range(100):
                snap = sim.step()
    """

    _active: Simulation | None = None

    def __init__(
        self,
        town_dir: str | Path,
        *,
        seed: int = 0,
        step_length_s: float = 0.1,
        warmup_s: float = 0.0,
        vehicles_per_lane_km: float | None = None,
    ) -> None:
        if not step_length_s > 0:
            raise ValueError(f"step_length_s must be positive, got {step_length_s}")
        if warmup_s < 0:
            raise ValueError(f"warmup_s must be >= 0, got {warmup_s}")
        town_dir = Path(town_dir)
        info = read_town(town_dir)  # raises with a hint if this is not a built town
        for name in (SUMOCFG_FILE, NET_FILE):
            if not (town_dir / name).is_file():
                raise FileNotFoundError(
                    f"town folder {town_dir} lacks {name}; rebuild it with `simdata towns`"
                )
        if Simulation._active is not None:
            raise RuntimeError(
                "a Simulation is already running in this process (libsumo allows one); close it first"
            )
        recipe = info.recipe
        if vehicles_per_lane_km is None:
            vehicles_per_lane_km = recipe.demand.vehicles_per_lane_km
        if vehicles_per_lane_km < 0:
            raise ValueError(f"vehicles_per_lane_km must be >= 0, got {vehicles_per_lane_km}")
        self.town_dir = town_dir
        self.step_length_s = step_length_s
        self.network = read_network(town_dir / NET_FILE)
        self.parked = parked_vehicles(
            self.network,
            recipe.demand.parked_share,
            seed,
            parking_tree_spots(self.network, recipe.roadside.parking_tree_spacing_m),
        )
        self._rng = np.random.default_rng(seed)
        self._sumo = _import_libsumo()
        self._static: dict[str, tuple[str, str, float, float, float]] = {}
        self._ego: str | None = None
        self._ego_still_s = 0.0
        self._steps = 0
        self._drivable: list[str] | None = None
        self._sumo.start(
            [
                "sumo",
                "-c",
                str(town_dir / SUMOCFG_FILE),
                "--seed",
                str(seed),
                "--step-length",
                f"{step_length_s}",
                "--no-step-log",
                "true",
                "--no-warnings",
                "true",
                "--collision.action",
                "warn",
                # dense towns gridlock: clear a blocked junction and move on a stuck vehicle
                # well before SUMO's 300 s default
                "--ignore-junction-blocker",
                "15",
                "--time-to-teleport",
                "60",
            ]
        )
        Simulation._active = self
        self._lights = tuple(self._sumo.trafficlight.getIDList())
        if vehicles_per_lane_km > 0:
            self._populate(vehicles_per_lane_km, recipe.demand)
        self.drive(warmup_s)

    def _populate(self, per_lane_km: float, demand) -> None:
        """Place vehicles along the car lanes, each with a far destination, in the demand's mix."""
        types = set(self._sumo.vehicletype.getIDList())
        kinds = [k for k in VEHICLE_CLASSES if k in types and getattr(demand, f"{k}_per_hour") > 0]
        if not kinds:
            return
        mix = np.array([getattr(demand, f"{k}_per_hour") for k in kinds], dtype=np.float64)
        edges = self._ego_edges()
        lane_km = (
            np.array(
                [
                    sum(
                        lane.length_m
                        for lane in map(self.network.lanes.get, self.network.edges[e].lanes)
                        if lane.is_driving
                    )
                    for e in edges
                ]
            )
            / 1000.0
        )
        if not len(edges) or lane_km.sum() <= 0:
            return
        n = int(round(per_lane_km * lane_km.sum()))
        starts = self._rng.choice(len(edges), size=n, p=lane_km / lane_km.sum())
        chosen = self._rng.choice(len(kinds), size=n, p=mix / mix.sum())
        targets = self._rng.integers(len(edges), size=(n, 4))
        vehicle = self._sumo.vehicle
        for i in range(n):
            vid, route = f"{_TOWN_PREFIX}{kinds[chosen[i]]}.{i}", f"{_TOWN_PREFIX}route.{i}"
            self._sumo.route.add(route, [edges[starts[i]]])
            vehicle.add(
                vid,
                route,
                typeID=kinds[chosen[i]],
                depart="now",
                departLane="random",
                departPos="random_free",
                departSpeed="random",
            )
            if not self._head_far(vid, [edges[int(t)] for t in targets[i]]):
                vehicle.remove(vid)

    def _head_far(self, vid: str, targets: list[str]) -> bool:
        """Send `vid` to the first of `targets` that leaves it more than _ROUTE_LOOKAHEAD edges
        to drive; False when none does."""
        vehicle = self._sumo.vehicle
        for target in targets:
            try:
                vehicle.changeTarget(vid, target)
            except self._sumo.TraCIException:
                continue
            # before it departs, SUMO reports no route index: all of the route lies ahead
            if len(vehicle.getRoute(vid)) - max(vehicle.getRouteIndex(vid), 0) > _ROUTE_LOOKAHEAD:
                return True
        return False

    def drive(self, seconds: float) -> None:
        """Run the traffic (and the ego, if there is one) for `seconds` without snapshots."""
        self._require_open()
        for _ in range(int(round(seconds / self.step_length_s))):
            self._advance()

    def _advance(self) -> None:
        self._sumo.simulationStep()
        self._keep_ego_driving()
        self._steps += 1
        if self._steps % max(1, int(round(_TOWN_REROUTE_S / self.step_length_s))) == 0:
            self._keep_town_driving()

    def _keep_town_driving(self) -> None:
        """Give the vehicles placed at the start a new far destination before they arrive, so
        the town keeps its population (the demand's own vehicles come and go)."""
        vehicle = self._sumo.vehicle
        edges = self._ego_edges()
        for vid in vehicle.getIDList():
            if not vid.startswith(_TOWN_PREFIX) or vehicle.getRoadID(vid).startswith(":"):
                continue
            if len(vehicle.getRoute(vid)) - vehicle.getRouteIndex(vid) > _ROUTE_LOOKAHEAD:
                continue
            self._head_far(vid, [edges[int(t)] for t in self._rng.integers(len(edges), size=3)])

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop SUMO. Safe to call twice."""
        if Simulation._active is self:
            self._sumo.close()
            Simulation._active = None

    def __enter__(self) -> Simulation:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _require_open(self) -> None:
        if Simulation._active is not self:
            raise RuntimeError("this Simulation is closed")

    # -- ego -------------------------------------------------------------------------------
    @property
    def ego_id(self) -> str | None:
        return self._ego

    def _ego_edges(self) -> list[str]:
        """Normal edges long enough to start on, with a lane that passenger cars may use, not
        leading to or from a dead end (a fringe road looks out of town). The ego's starts and
        destinations, and those of the vehicles placed at the start; worked out once."""
        if self._drivable is not None:
            return self._drivable
        edges = []
        neighbours: dict[str, set[str]] = {}
        for edge in self.network.road_edges():
            neighbours.setdefault(edge.from_junction, set()).add(edge.to_junction)
            neighbours.setdefault(edge.to_junction, set()).add(edge.from_junction)
        for edge in self.network.road_edges():
            if min(len(neighbours[edge.from_junction]), len(neighbours[edge.to_junction])) < 2:
                continue
            lanes = [self.network.lanes[lane] for lane in edge.lanes]
            if (
                any(lane.allows("passenger") for lane in lanes)
                and max(lane.length_m for lane in lanes) > 30.0
            ):
                edges.append(edge.id)
        self._drivable = sorted(edges)
        return self._drivable

    def add_ego(
        self,
        vehicle_id: str = EGO_ID,
        *,
        edge: str | None = None,
        type_id: str = "passenger",
        max_wait_s: float = 30.0,
    ) -> str:
        """Insert an ego car (on `edge`, or a random one) and step until it is on the road."""
        self._require_open()
        candidates = self._ego_edges()
        if not candidates:
            raise RuntimeError(f"town {self.town_dir} has no road where an ego car can start")
        if edge is not None and edge not in candidates:
            raise ValueError(
                f"edge {edge!r} cannot take an ego car; pick one of the town's road edges longer than 30 m"
            )
        order = [edge] if edge else [candidates[i] for i in self._rng.permutation(len(candidates))]
        for start in order[:10]:
            route_id = f"{vehicle_id}.route.{start}"
            self._sumo.route.add(route_id, [start])
            self._sumo.vehicle.add(
                vehicle_id,
                route_id,
                typeID=type_id,
                depart="now",
                departLane="best",
                departPos="base",
                departSpeed="0",
            )
            self._ego = vehicle_id
            if not self._new_destination():
                self._sumo.vehicle.remove(vehicle_id)
                self._ego = None
                continue
            for _ in range(int(max_wait_s / self.step_length_s)):
                self._sumo.simulationStep()
                if vehicle_id in self._sumo.vehicle.getIDList():
                    self._ego_still_s = 0.0
                    return vehicle_id
            self._sumo.vehicle.remove(vehicle_id)
            self._ego = None
        raise RuntimeError(f"could not insert the ego car in {self.town_dir} within {max_wait_s} s")

    def choose_ego(self, vehicle_id: str) -> str:
        """Make a vehicle already driving in the simulation the ego."""
        self._require_open()
        if vehicle_id not in self._sumo.vehicle.getIDList():
            raise ValueError(
                f"vehicle {vehicle_id!r} is not in the simulation at "
                f"t={self._sumo.simulation.getTime():.1f} s"
            )
        self._ego = vehicle_id
        self._ego_still_s = 0.0
        return vehicle_id

    def _new_destination(self) -> bool:
        """Send the ego to a random reachable edge; False if none could be routed."""
        vehicle = self._sumo.vehicle
        candidates = self._ego_edges()
        for index in self._rng.permutation(len(candidates))[:20]:
            target = candidates[int(index)]
            try:
                vehicle.changeTarget(self._ego, target)
            except self._sumo.TraCIException:
                continue
            if len(vehicle.getRoute(self._ego)) > _ROUTE_LOOKAHEAD:
                return True
        return False

    def _keep_ego_driving(self) -> None:
        vehicle = self._sumo.vehicle
        ego = self._ego
        if ego is None or ego not in vehicle.getIDList():
            return
        if vehicle.getRoadID(ego).startswith(":"):
            return  # inside a junction; routes can change once it is on an edge again
        remaining = len(vehicle.getRoute(ego)) - vehicle.getRouteIndex(ego)
        if remaining <= _ROUTE_LOOKAHEAD:
            self._new_destination()
        if vehicle.getSpeed(ego) < 0.1:
            self._ego_still_s += self.step_length_s
            if self._ego_still_s >= _STUCK_AFTER_S:
                self._new_destination()
                self._ego_still_s = 0.0
        else:
            self._ego_still_s = 0.0

    # -- driving the ego (what an agent's meta-actions do) ---------------------------------
    def _require_ego(self) -> str:
        self._require_open()
        if self._ego is None or self._ego not in self._sumo.vehicle.getIDList():
            raise RuntimeError("there is no ego vehicle in the simulation; call add_ego() first")
        return self._ego

    def ego_lane(self) -> tuple[int, int]:
        """(the ego's lane counted from the right among the lanes cars may use, how many there are).

        Inside a junction there is one lane."""
        ego = self._require_ego()
        road = self._sumo.vehicle.getRoadID(ego)
        index = int(self._sumo.vehicle.getLaneIndex(ego))
        lanes = self._car_lanes(road)
        if index not in lanes:
            return 0, 1
        return lanes.index(index), len(lanes)

    def _car_lanes(self, edge_id: str) -> list[int]:
        edge = self.network.edges.get(edge_id)
        if edge is None:
            return []
        return sorted(
            self.network.lanes[lane].index
            for lane in edge.lanes
            if self.network.lanes[lane].allows("passenger")
        )

    def change_ego_lane(self, delta: int, duration_s: float = 2.0) -> bool:
        """Ask the ego to move `delta` lanes to the left (+) or right (-); False if there is no such lane."""
        ego = self._require_ego()
        road = self._sumo.vehicle.getRoadID(ego)
        lanes = self._car_lanes(road)  # none inside a junction: no lane changes there
        index = int(self._sumo.vehicle.getLaneIndex(ego))
        if index not in lanes:
            return False
        target = lanes.index(index) + delta
        if not 0 <= target < len(lanes):
            return False
        self._sumo.vehicle.changeLane(ego, lanes[target], duration_s)
        return True

    def set_ego_speed(self, speed_mps: float) -> None:
        """The speed the ego drives at from now on (SUMO still keeps it safe: it brakes for others)."""
        ego = self._require_ego()
        self._sumo.vehicle.setSpeed(ego, max(0.0, float(speed_mps)))

    def ego_speed_mps(self) -> float:
        """The ego's speed, read without taking a whole snapshot."""
        return float(self._sumo.vehicle.getSpeed(self._require_ego()))

    def ego_leader_m(self, within_m: float = 50.0) -> float | None:
        """The gap [m] to the vehicle the ego follows, if one drives ahead within `within_m`."""
        leader = self._sumo.vehicle.getLeader(self._require_ego(), within_m)
        return float(leader[1]) if leader and leader[0] else None

    def ego_to_junction_m(self) -> float:
        """How far the ego is from the end of the edge it drives on (0 inside a junction)."""
        ego = self._require_ego()
        lane = self._sumo.vehicle.getLaneID(ego)
        if lane.startswith(":"):
            return 0.0
        return float(self._sumo.lane.getLength(lane) - self._sumo.vehicle.getLanePosition(ego))

    def route_ego_through_turn(self) -> bool:
        """Route the ego to turn left or right at the next junction (one of the turns drawn
        from the seed), then on to a far destination. False when no turn is possible there."""
        ego = self._require_ego()
        vehicle, sim = self._sumo.vehicle, self._sumo.simulation
        edge_id = vehicle.getRoadID(ego)
        edge = self.network.edges.get(edge_id)
        if edge is None:
            return False

        def heading(shape, at_end):
            a, b = (shape[-2], shape[-1]) if at_end else (shape[0], shape[1])
            return math.atan2(b[1] - a[1], b[0] - a[0])

        here = next(
            (self.network.lanes[lane] for lane in edge.lanes if self.network.lanes[lane].is_driving), None
        )
        if here is None or len(here.shape) < 2:
            return False
        arrive = heading(here.shape, True)
        turns = []
        for other in self.network.road_edges():
            if other.from_junction != edge.to_junction or other.to_junction == edge.from_junction:
                continue
            lane = next(
                (self.network.lanes[x] for x in other.lanes if self.network.lanes[x].allows("passenger")),
                None,
            )
            if lane is None or len(lane.shape) < 2:
                continue
            change = (heading(lane.shape, False) - arrive + math.pi) % (2 * math.pi) - math.pi
            if math.radians(45) < abs(change) < math.radians(135):
                turns.append(other.id)
        candidates = self._ego_edges()
        for index in self._rng.permutation(len(turns)):
            turn = turns[int(index)]
            if list(sim.findRoute(edge_id, turn).edges) != [edge_id, turn]:
                continue  # no lane of this edge leads into that turn
            for target in self._rng.permutation(len(candidates))[:10]:
                onward = list(sim.findRoute(turn, candidates[int(target)]).edges)
                if len(onward) > _ROUTE_LOOKAHEAD:
                    vehicle.setRoute(ego, [edge_id, *onward])
                    return True
        return False

    def ego_next_light(self) -> dict[str, float | str] | None:
        """The next traffic light on the ego's route: its distance [m] and the state it shows
        the ego (r, y, g, ...), or None when none lies ahead."""
        ego = self._require_ego()
        ahead = self._sumo.vehicle.getNextTLS(ego)
        if not ahead:
            return None
        _, _, distance, state = ahead[0]
        return {"distance_m": round(float(distance), 2), "state": str(state)}

    def ego_collided(self) -> bool:
        """Whether the ego was in a collision in the last step."""
        self._require_open()
        return self._ego is not None and self._ego in self._sumo.simulation.getCollidingVehiclesIDList()

    # -- stepping --------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        self._require_open()
        return float(self._sumo.simulation.getTime())

    def step(self) -> Snapshot:
        """Advance one step and return the new state."""
        self._require_open()
        self._advance()
        return self.snapshot()

    def _vehicle(self, vid: str) -> VehicleState:
        vehicle = self._sumo.vehicle
        static = self._static.get(vid)
        if static is None:
            static = (
                vehicle.getTypeID(vid),
                vehicle.getVehicleClass(vid),
                vehicle.getLength(vid),
                vehicle.getWidth(vid),
                vehicle.getHeight(vid),
            )
            self._static[vid] = static
        type_id, vclass, length, width, height = static
        x, y = vehicle.getPosition(vid)
        yaw = yaw_from_sumo_angle(vehicle.getAngle(vid))
        # SUMO reports the front bumper; the box centre is half a length behind it
        cx, cy = x - 0.5 * length * math.cos(yaw), y - 0.5 * length * math.sin(yaw)
        return VehicleState(
            id=vid,
            type=type_id,
            vclass=vclass,
            center=(cx, cy, 0.5 * height),
            yaw_rad=yaw,
            length_m=length,
            width_m=width,
            height_m=height,
            speed_mps=vehicle.getSpeed(vid),
            signals=vehicle.getSignals(vid),
        )

    def snapshot(self) -> Snapshot:
        """The current state, without stepping."""
        self._require_open()
        for vid in self._sumo.simulation.getArrivedIDList():
            self._static.pop(vid, None)
        vehicles = tuple(self._vehicle(vid) for vid in self._sumo.vehicle.getIDList()) + self.parked
        person = self._sumo.person
        persons = tuple(
            PersonState(
                id=pid,
                position=tuple(person.getPosition(pid)),
                yaw_rad=yaw_from_sumo_angle(person.getAngle(pid)),
                speed_mps=person.getSpeed(pid),
            )
            for pid in person.getIDList()
        )
        lights = {tls: self._sumo.trafficlight.getRedYellowGreenState(tls) for tls in self._lights}
        ego = next((v for v in vehicles if v.id == self._ego), None)
        return Snapshot(
            time_s=float(self._sumo.simulation.getTime()),
            vehicles=vehicles,
            persons=persons,
            lights=lights,
            ego=ego,
        )
