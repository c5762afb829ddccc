"""A typed, pure-data model of a town's road network, read from SUMO's .net.xml with sumolib.

Everything downstream (the 3D world, the map in the viewer) is built from this model and
never touches sumolib itself. Coordinates are SUMO's: x east, y north, metres.
"""

from __future__ import annotations

import math
import xml.sax
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Vehicle classes that make a lane a road for motor traffic.
MOTOR_CLASSES = frozenset({"passenger", "delivery", "bus", "truck", "taxi", "coach"})
# The class of kerbside parking lanes: one that no vehicle type of ours has, so no traffic
# enters them; parked cars stand on them (simdata.parking).
PARKING_CLASS = "custom1"

FUNCTIONS = ("normal", "internal", "crossing", "walkingarea")


def _points(shape: Iterable[tuple[float, ...]]) -> np.ndarray:
    arr = np.array([(p[0], p[1]) for p in shape], dtype=np.float64).reshape(-1, 2)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Lane:
    """One lane: its centre line, width and who may use it."""

    id: str
    edge: str
    # 0 is the rightmost lane
    index: int
    # centre line, (N, 2) float64 [m]
    shape: np.ndarray
    width_m: float
    speed_mps: float
    length_m: float
    allowed: frozenset[str]

    def allows(self, vclass: str) -> bool:
        return vclass in self.allowed

    @property
    def is_driving(self) -> bool:
        """Motor vehicles may use it."""
        return bool(self.allowed & MOTOR_CLASSES)

    @property
    def is_parking(self) -> bool:
        """A kerbside lane for parked cars only (the plain generator's parking lanes)."""
        return self.allowed == {PARKING_CLASS}

    @property
    def is_sidewalk(self) -> bool:
        """Pedestrians may walk on it and cars may not (SUMO's own sidewalk test)."""
        return "pedestrian" in self.allowed and "passenger" not in self.allowed


@dataclass(frozen=True, eq=False)
class Edge:
    """A directed road segment between two junctions, or a junction-internal piece."""

    id: str
    # normal | internal | crossing | walkingarea
    function: str
    from_junction: str
    to_junction: str
    lanes: tuple[str, ...]
    priority: int
    name: str = ""


@dataclass(frozen=True, eq=False)
class Junction:
    """A node of the network with the polygon of its paved area."""

    id: str
    # SUMO junction type: priority, traffic_light, dead_end, right_before_left, ...
    type: str
    # centre (x, y) [m]
    position: tuple[float, float]
    # outline, (N, 2) float64 [m]; may be empty for geometry-only nodes
    polygon: np.ndarray
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Crossing:
    """A pedestrian crossing (zebra) over the roads at a junction."""

    id: str
    junction: str
    # centre line from kerb to kerb, (N, 2) float64 [m]
    shape: np.ndarray
    width_m: float
    # the normal edges it crosses
    crosses: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class WalkingArea:
    """The paved pedestrian area at a junction corner that joins sidewalks and crossings."""

    id: str
    junction: str
    # outline, (N, 2) float64 [m]
    polygon: np.ndarray


@dataclass(frozen=True)
class Link:
    """One connection controlled by a traffic light; `index` indexes SUMO's state string."""

    index: int
    from_lane: str
    to_lane: str
    via_lane: str


@dataclass(frozen=True, eq=False)
class TrafficLight:
    """A traffic-light program and the links it controls."""

    id: str
    junctions: tuple[str, ...]
    links: tuple[Link, ...]

    @property
    def n_signals(self) -> int:
        """Length of the state string: one signal per link index."""
        return 1 + max((link.index for link in self.links), default=-1)


@dataclass(frozen=True, eq=False)
class StopLine:
    """Where a driving lane enters a junction: a segment across the lane at its end."""

    lane: str
    junction: str
    # the traffic light controlling the lane, and the link indices leaving it, if any
    tls: str | None
    link_indices: tuple[int, ...]
    # endpoints on the lane's left and right border, (2,) [m]
    left: np.ndarray
    right: np.ndarray
    # every link leaving the lane is minor (SUMO's "m"): it gives way, so a stop or yield sign fits
    yields: bool = False

    @property
    def centre(self) -> np.ndarray:
        return (self.left + self.right) / 2.0


@dataclass(frozen=True, eq=False)
class Network:
    """A whole town's road network."""

    lanes: dict[str, Lane]
    edges: dict[str, Edge]
    junctions: dict[str, Junction]
    crossings: dict[str, Crossing]
    walking_areas: dict[str, WalkingArea]
    traffic_lights: dict[str, TrafficLight]
    stop_lines: tuple[StopLine, ...]
    # (xmin, ymin, xmax, ymax) [m]
    bounds: tuple[float, float, float, float]
    source: str = field(default="")

    def edges_with(self, function: str) -> list[Edge]:
        if function not in FUNCTIONS:
            raise ValueError(f"unknown edge function {function!r}; valid: {FUNCTIONS}")
        return [e for e in self.edges.values() if e.function == function]

    def _normal_lanes(self, kind: str) -> list[Lane]:
        return [
            self.lanes[lane]
            for e in self.edges_with("normal")
            for lane in e.lanes
            if getattr(self.lanes[lane], f"is_{kind}")
        ]

    def driving_lanes(self) -> list[Lane]:
        """Lanes of normal edges that motor vehicles use."""
        return self._normal_lanes("driving")

    def parking_lanes(self) -> list[Lane]:
        """Parking lanes of normal edges."""
        return self._normal_lanes("parking")

    def sidewalk_lanes(self) -> list[Lane]:
        """Sidewalk lanes of normal edges."""
        return self._normal_lanes("sidewalk")

    def road_edges(self) -> list[Edge]:
        """Normal edges with at least one driving lane."""
        return [e for e in self.edges_with("normal") if any(self.lanes[lane].is_driving for lane in e.lanes)]

    def stats(self) -> dict[str, float | int]:
        """Size of the town in numbers: km of road, junctions, lights, crossings, area."""
        streets: dict[frozenset[str], float] = {}
        for edge in self.road_edges():
            length = max(self.lanes[lane].length_m for lane in edge.lanes)
            key = frozenset((edge.from_junction, edge.to_junction))
            streets[key] = max(streets.get(key, 0.0), length)
        neighbours: dict[str, set[str]] = {}
        for edge in self.road_edges():
            neighbours.setdefault(edge.from_junction, set()).add(edge.to_junction)
            neighbours.setdefault(edge.to_junction, set()).add(edge.from_junction)
        xmin, ymin, xmax, ymax = self.bounds
        return {
            "road_km": round(sum(streets.values()) / 1000.0, 3),
            "lane_km": round(sum(lane.length_m for lane in self.driving_lanes()) / 1000.0, 3),
            "sidewalk_km": round(sum(lane.length_m for lane in self.sidewalk_lanes()) / 1000.0, 3),
            "junctions": sum(1 for n in neighbours.values() if len(n) >= 3),
            "signalised_junctions": sum(
                1 for j in self.junctions.values() if j.type.startswith("traffic_light")
            ),
            "traffic_lights": len(self.traffic_lights),
            "crossings": len(self.crossings),
            "max_lanes": max(
                (sum(self.lanes[lane].is_driving for lane in e.lanes) for e in self.road_edges()), default=0
            ),
            "area_km2": round((xmax - xmin) * (ymax - ymin) / 1e6, 3),
        }


def read_network(path: str | Path) -> Network:
    """Read a SUMO network file (.net.xml or .net.xml.gz) into a Network."""
    import sumolib  # noqa: PLC0415 - keep the import cost out of modules that only use the types

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"network file {path} does not exist")
    try:
        net = sumolib.net.readNet(str(path), withInternal=True, withPedestrianConnections=True)
    except (xml.sax.SAXException, OSError, KeyError, ValueError, TypeError) as err:
        raise ValueError(f"{path} is not a readable SUMO network: {err}") from err
    if not net.getEdges():
        raise ValueError(f"{path} holds no road edges; is it a SUMO .net.xml?")

    lanes: dict[str, Lane] = {}
    edges: dict[str, Edge] = {}
    crossings: dict[str, Crossing] = {}
    walking_areas: dict[str, WalkingArea] = {}
    for e in net.getEdges(withInternal=True):
        function = e.getFunction() or "normal"
        lane_ids = []
        for ln in e.getLanes():
            lanes[ln.getID()] = Lane(
                id=ln.getID(),
                edge=e.getID(),
                index=ln.getIndex(),
                shape=_points(ln.getShape()),
                width_m=float(ln.getWidth()),
                speed_mps=float(ln.getSpeed()),
                length_m=float(ln.getLength()),
                allowed=frozenset(ln.getPermissions()),
            )
            lane_ids.append(ln.getID())
        edges[e.getID()] = Edge(
            id=e.getID(),
            function=function,
            from_junction=e.getFromNode().getID(),
            to_junction=e.getToNode().getID(),
            lanes=tuple(lane_ids),
            priority=int(e.getPriority() or 0),
            name=e.getName() or "",
        )
        if function == "crossing":
            lane = e.getLanes()[0]
            crossings[e.getID()] = Crossing(
                id=e.getID(),
                junction=e.getFromNode().getID(),
                shape=_points(lane.getShape()),
                width_m=float(lane.getWidth()),
                crosses=tuple(c.getID() for c in e.getCrossingEdges()),
            )
        elif function == "walkingarea":
            walking_areas[e.getID()] = WalkingArea(
                id=e.getID(), junction=e.getFromNode().getID(), polygon=_points(e.getLanes()[0].getShape())
            )

    junctions = {}
    for n in net.getNodes():
        if n.getType() == "internal":
            continue
        junctions[n.getID()] = Junction(
            id=n.getID(),
            type=n.getType(),
            position=tuple(float(c) for c in n.getCoord()[:2]),
            polygon=_points(n.getShape() or []),
            incoming=tuple(e.getID() for e in n.getIncoming()),
            outgoing=tuple(e.getID() for e in n.getOutgoing()),
        )

    traffic_lights = {}
    for tl in net.getTrafficLights():
        links, tl_junctions = [], set()
        for in_lane, out_lane, index in tl.getConnections():
            via = ""
            for conn in in_lane.getOutgoing():
                if conn.getToLane() is out_lane and conn.getTLLinkIndex() == index:
                    via = conn.getViaLaneID() or ""
            links.append(
                Link(index=int(index), from_lane=in_lane.getID(), to_lane=out_lane.getID(), via_lane=via)
            )
            tl_junctions.add(in_lane.getEdge().getToNode().getID())
        traffic_lights[tl.getID()] = TrafficLight(
            id=tl.getID(),
            junctions=tuple(sorted(tl_junctions)),
            links=tuple(sorted(links, key=lambda link: (link.index, link.from_lane))),
        )

    states: dict[str, set[str]] = {}
    for e in net.getEdges():
        for ln in e.getLanes():
            for conn in ln.getOutgoing():
                states.setdefault(ln.getID(), set()).add(conn.getState())
    minor = {lane for lane, seen in states.items() if seen == {"m"}}
    stop_lines = _stop_lines(lanes, edges, junctions, traffic_lights, minor)
    xmin, ymin, xmax, ymax = (float(v) for v in net.getBoundary())
    return Network(
        lanes=lanes,
        edges=edges,
        junctions=junctions,
        crossings=crossings,
        walking_areas=walking_areas,
        traffic_lights=traffic_lights,
        stop_lines=stop_lines,
        bounds=(xmin, ymin, xmax, ymax),
        source=str(path),
    )


def _stop_lines(
    lanes: dict[str, Lane],
    edges: dict[str, Edge],
    junctions: dict[str, Junction],
    traffic_lights: dict[str, TrafficLight],
    minor: set[str] = frozenset(),
) -> tuple[StopLine, ...]:
    """A stop line at the end of every driving lane that enters a real junction."""
    control: dict[str, tuple[str, list[int]]] = {}
    for tl in traffic_lights.values():
        for link in tl.links:
            entry = control.setdefault(link.from_lane, (tl.id, []))
            entry[1].append(link.index)
    out = []
    for edge in edges.values():
        if edge.function != "normal":
            continue
        junction = junctions.get(edge.to_junction)
        if junction is None or junction.type in ("dead_end", "internal"):
            continue
        for lane_id in edge.lanes:
            lane = lanes[lane_id]
            if not lane.is_driving or len(lane.shape) < 2:
                continue
            end, before = lane.shape[-1], lane.shape[-2]
            direction = end - before
            norm = math.hypot(*direction)
            if norm == 0:
                continue
            left_normal = np.array([-direction[1], direction[0]]) / norm
            tls, indices = control.get(lane_id, (None, []))
            half = lane.width_m / 2.0
            out.append(
                StopLine(
                    lane=lane_id,
                    junction=junction.id,
                    tls=tls,
                    link_indices=tuple(sorted(set(indices))),
                    left=end + half * left_normal,
                    right=end - half * left_normal,
                    yields=lane_id in minor,
                )
            )
    return tuple(out)
