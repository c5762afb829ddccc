"""Town recipes: typed, validated descriptions of how a town style is built.

A recipe is a TOML file in the `towns` package (one file per style). It says how the road
network is made, what stands along the roads, and how much traffic uses it. Town ids map
to styles: town01..town05 are the five styles in registry order, and townNN for NN > 5
reuses them (style (NN - 1) mod 5) with a new seed.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

TOWN_ID = re.compile(r"^town(\d{2,})$")

# The order of the registry fixes which style town01..town05 get.
STYLE_ORDER = ("downtown", "radial", "suburb", "boulevard", "oldtown")


def _range(name: str, value: tuple[float, float], low: float = 0.0) -> None:
    if len(value) != 2 or value[0] > value[1] or value[0] < low:
        raise ValueError(f"{name} must be [min, max] with {low} <= min <= max, got {list(value)}")


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value}")


def _non_negative(name: str, value: float) -> None:
    if not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value}")


def _fraction(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a fraction in [0, 1], got {value}")


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    """Build dataclass `cls` from `data`, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        default = fields[name].default
        if isinstance(default, tuple):
            if not isinstance(value, list | tuple):
                raise ValueError(f"{where}.{name} must be a list, got {value!r}")
            value = tuple(value)
        elif isinstance(default, bool) and not isinstance(value, bool):
            raise ValueError(f"{where}.{name} must be true or false, got {value!r}")
        elif isinstance(default, int | float) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{where}.{name} must be a number, got {value!r}")
            if isinstance(default, int) and not isinstance(value, int):
                raise ValueError(f"{where}.{name} must be an integer, got {value!r}")
            value = type(default)(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ValueError as err:  # a value out of range: say in which file and table
        raise ValueError(f"{where}: {err}") from None


@dataclass(frozen=True)
class GridLayout:
    """A regular grid (netgenerate --grid)."""

    # junctions along x and y
    x_number: int = 5
    y_number: int = 5
    # block edge lengths [m]
    x_length_m: float = 120.0
    y_length_m: float = 120.0
    # length of the dead-end roads leaving the grid at its fringe [m]; 0 = none
    attach_length_m: float = 0.0

    def __post_init__(self) -> None:
        if self.x_number < 2 or self.y_number < 2:
            raise ValueError(f"grid needs at least 2x2 junctions, got {self.x_number}x{self.y_number}")
        _positive("x_length_m", self.x_length_m)
        _positive("y_length_m", self.y_length_m)
        _non_negative("attach_length_m", self.attach_length_m)


@dataclass(frozen=True)
class SpiderLayout:
    """Radial arms crossed by rings (netgenerate --spider)."""

    arms: int = 8
    circles: int = 4
    # distance between rings [m]
    ring_spacing_m: float = 100.0
    # leave out the central node, so the arms meet a central ring instead
    omit_center: bool = True

    def __post_init__(self) -> None:
        if self.arms < 3:
            raise ValueError(f"spider needs at least 3 arms, got {self.arms}")
        if self.circles < 1:
            raise ValueError(f"spider needs at least 1 circle, got {self.circles}")
        _positive("ring_spacing_m", self.ring_spacing_m)


@dataclass(frozen=True)
class RandomLayout:
    """An organic random network (netgenerate --rand)."""

    # how many times an edge is added
    iterations: int = 150
    # edge length bounds [m]
    min_distance_m: float = 80.0
    max_distance_m: float = 200.0
    # probability that a road continues at a node
    connectivity: float = 0.9
    # smallest angle between two roads at a node [deg]
    min_angle_deg: float = 45.0

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        _range("min/max_distance_m", (self.min_distance_m, self.max_distance_m), low=1.0)
        _fraction("connectivity", self.connectivity)
        if not 0 < self.min_angle_deg < 90:
            raise ValueError(f"min_angle_deg must be in (0, 90), got {self.min_angle_deg}")


@dataclass(frozen=True)
class PlainLayout:
    """A street grid we generate ourselves as plain nodes and edges (then netconvert).

    It covers what netgenerate cannot: arterial boulevards with more lanes than the side
    streets, irregular old-town blocks (jittered junctions, missing streets, one-ways).
    """

    x_number: int = 6
    y_number: int = 6
    # block edge lengths [m]
    x_length_m: float = 100.0
    y_length_m: float = 100.0
    # every k-th row and column is an arterial; 0 = no arterials
    arterial_every: int = 0
    arterial_lanes: int = 3
    arterial_speed_kmh: float = 60.0
    # junction positions are shifted by up to this much in x and y [m]
    jitter_m: float = 0.0
    # fraction of streets removed (the network stays connected)
    drop_fraction: float = 0.0
    # fraction of the remaining side streets that are one-way
    oneway_fraction: float = 0.0

    def __post_init__(self) -> None:
        if self.x_number < 2 or self.y_number < 2:
            raise ValueError(f"plain grid needs at least 2x2 junctions, got {self.x_number}x{self.y_number}")
        _positive("x_length_m", self.x_length_m)
        _positive("y_length_m", self.y_length_m)
        if self.arterial_every < 0:
            raise ValueError(f"arterial_every must be >= 0, got {self.arterial_every}")
        if self.arterial_lanes < 1:
            raise ValueError(f"arterial_lanes must be >= 1, got {self.arterial_lanes}")
        _positive("arterial_speed_kmh", self.arterial_speed_kmh)
        _non_negative("jitter_m", self.jitter_m)
        if self.jitter_m >= 0.3 * min(self.x_length_m, self.y_length_m):
            raise ValueError(
                f"jitter_m={self.jitter_m} is too large for blocks of "
                f"{self.x_length_m}x{self.y_length_m} m; keep it under 30% of a block"
            )
        _fraction("drop_fraction", self.drop_fraction)
        if self.drop_fraction > 0.4:
            raise ValueError(f"drop_fraction must be <= 0.4 to keep blocks, got {self.drop_fraction}")
        _fraction("oneway_fraction", self.oneway_fraction)


# highway-env's scenarios by simdata's names, and their current environment ids
HIGHWAY_SCENARIOS = {
    "highway": "highway-v0",
    "highway-fast": "highway-fast-v0",  # highway-env's cheaper variant for RL training
    "merge": "merge-v1",
    "roundabout": "roundabout-v1",
    "intersection": "intersection-v2",
    "racetrack": "racetrack-v1",
}


@dataclass(frozen=True)
class HighwayLayout:
    """A highway-env scenario: its road network and its traffic come from highway-env, not SUMO.

    The network recipe's other numbers (lanes, speeds, widths) are SUMO's and unused here.
    """

    # one of HIGHWAY_SCENARIOS
    scenario: str = "highway"
    # overrides of the scenario's own config; 0 keeps the scenario's value (highway and merge
    # know lanes_count and vehicles_count, highway vehicles_density)
    lanes_count: int = 0
    vehicles_count: int = 0
    vehicles_density: float = 0.0
    # long roads (highway-v0's is 10 km) are built this far [m]
    max_length_m: float = 3000.0

    def __post_init__(self) -> None:
        if self.scenario not in HIGHWAY_SCENARIOS:
            raise ValueError(
                f"unknown highway-env scenario {self.scenario!r}; valid: {', '.join(HIGHWAY_SCENARIOS)}"
            )
        for name in ("lanes_count", "vehicles_count"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (0 keeps the scenario's), got {getattr(self, name)}")
        _non_negative("vehicles_density", self.vehicles_density)
        if not 100.0 <= self.max_length_m <= 10000.0:
            raise ValueError(f"max_length_m must be in [100, 10000], got {self.max_length_m}")

    def config(self) -> dict[str, Any]:
        """The highway-env config keys this layout overrides."""
        keys = ("lanes_count", "vehicles_count", "vehicles_density")
        return {k: getattr(self, k) for k in keys if getattr(self, k)}


LAYOUTS: dict[str, type] = {
    "grid": GridLayout,
    "spider": SpiderLayout,
    "random": RandomLayout,
    "plain": PlainLayout,
    "highway": HighwayLayout,
}


@dataclass(frozen=True)
class NetworkRecipe:
    """How the road network is made."""

    # one of LAYOUTS: grid | spider | random | plain (SUMO), or highway (a highway-env scene)
    generator: str = "grid"
    # driving lanes per direction, and their speed limit
    lanes: int = 1
    speed_kmh: float = 50.0
    lane_width_m: float = 3.2
    sidewalk_width_m: float = 2.0
    crossing_width_m: float = 4.0
    # inner radius of junction corners [m]
    junction_radius_m: float = 6.0
    # a junction of 3+ roads gets traffic lights when the speed limits of its incoming
    # lanes add up to at least this [km/h] (SUMO's tls.guess); 0 = every such junction
    tls_threshold_kmh: float = 250.0
    # share of street sides with a parking lane at the kerb (between the sidewalk and the
    # driving lanes; only the plain generator draws them), and its width [m]
    parking_fraction: float = 0.0
    parking_width_m: float = 2.2
    layout: Any = field(default_factory=GridLayout)

    def __post_init__(self) -> None:
        if self.generator not in LAYOUTS:
            raise ValueError(f"unknown network generator {self.generator!r}; valid: {sorted(LAYOUTS)}")
        if not isinstance(self.layout, LAYOUTS[self.generator]):
            raise ValueError(
                f"layout of a {self.generator!r} network must be "
                f"{LAYOUTS[self.generator].__name__}, got {type(self.layout).__name__}"
            )
        if self.lanes < 1 or self.lanes > 5:
            raise ValueError(f"lanes must be between 1 and 5, got {self.lanes}")
        _positive("speed_kmh", self.speed_kmh)
        for name in ("lane_width_m", "sidewalk_width_m", "crossing_width_m"):
            _positive(name, getattr(self, name))
        _non_negative("junction_radius_m", self.junction_radius_m)
        _non_negative("tls_threshold_kmh", self.tls_threshold_kmh)
        _fraction("parking_fraction", self.parking_fraction)
        _positive("parking_width_m", self.parking_width_m)
        if self.parking_fraction > 0 and self.generator != "plain":
            raise ValueError(
                f"parking_fraction {self.parking_fraction} needs the plain generator (its streets "
                f"are ours to draw), not {self.generator!r}; set parking_fraction = 0"
            )

    @property
    def is_highway(self) -> bool:
        """Road and traffic come from highway-env."""
        return self.generator == "highway"

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "network") -> NetworkRecipe:
        data = dict(data)
        generator = data.get("generator", "grid")
        if generator not in LAYOUTS:
            raise ValueError(f"unknown network generator {generator!r} in {where}; valid: {sorted(LAYOUTS)}")
        data["layout"] = _from_dict(LAYOUTS[generator], data.get("layout", {}), f"{where}.layout")
        return _from_dict(cls, data, where)


@dataclass(frozen=True)
class RoadsideRecipe:
    """What stands along the roads. The 3D world reads these numbers."""

    # building footprint along the street and away from it, and height [m]
    building_width_m: tuple[float, float] = (10.0, 20.0)
    building_depth_m: tuple[float, float] = (10.0, 20.0)
    building_height_m: tuple[float, float] = (6.0, 15.0)
    # gap between the sidewalk and the building front [m]
    setback_m: float = 2.0
    # gap between neighbouring buildings [m]
    building_gap_m: tuple[float, float] = (0.0, 4.0)
    # fraction of lots that are left open (gardens, yards, parking)
    open_lot_fraction: float = 0.1
    # street trees along sidewalks: one every this many metres; 0 = none
    tree_spacing_m: float = 0.0
    # trees in the parking lanes, in pits between the parked cars: one every this many
    # metres; 0 = none
    parking_tree_spacing_m: float = 0.0
    # trees per 1000 m2 of open ground behind the street front
    garden_tree_density: float = 0.0
    # fraction of lot fronts with a hedge, a fence or a wall
    hedge_fraction: float = 0.0
    fence_fraction: float = 0.0
    wall_fraction: float = 0.0
    # street lamps: one every this many metres along each road side
    lamp_spacing_m: float = 35.0
    # signs (stop, yield, speed limit) per km of road, besides those at junctions
    signs_per_km: float = 4.0
    # facade looks the buildings are drawn with: tower | apartment | house | shop | old
    facade_kinds: tuple[str, ...] = ("apartment",)

    def __post_init__(self) -> None:
        _range("building_width_m", self.building_width_m, low=1.0)
        _range("building_depth_m", self.building_depth_m, low=1.0)
        _range("building_height_m", self.building_height_m, low=2.0)
        _range("building_gap_m", self.building_gap_m)
        for name in (
            "setback_m",
            "tree_spacing_m",
            "parking_tree_spacing_m",
            "garden_tree_density",
            "signs_per_km",
        ):
            _non_negative(name, getattr(self, name))
        _positive("lamp_spacing_m", self.lamp_spacing_m)
        for name in ("open_lot_fraction", "hedge_fraction", "fence_fraction", "wall_fraction"):
            _fraction(name, getattr(self, name))
        bad = sorted(set(self.facade_kinds) - set(FACADE_KINDS))
        if bad or not self.facade_kinds:
            raise ValueError(
                f"facade_kinds must be a non-empty list of {list(FACADE_KINDS)}, "
                f"got {list(self.facade_kinds)}"
            )
        if self.hedge_fraction + self.fence_fraction + self.wall_fraction > 1.0:
            raise ValueError(
                "hedge_fraction + fence_fraction + wall_fraction must be <= 1, got "
                f"{self.hedge_fraction + self.fence_fraction + self.wall_fraction}"
            )


FACADE_KINDS = ("tower", "apartment", "house", "shop", "old")

# Vehicle kinds and the SUMO vehicle class each uses.
VEHICLE_CLASSES = {
    "passenger": "passenger",
    "van": "delivery",
    "bus": "bus",
    "truck": "truck",
    "motorcycle": "motorcycle",
    "bicycle": "bicycle",
}


@dataclass(frozen=True)
class DemandRecipe:
    """Traffic demand: how many of each road user enter the town per hour."""

    passenger_per_hour: float = 600.0
    van_per_hour: float = 60.0
    bus_per_hour: float = 12.0
    truck_per_hour: float = 30.0
    motorcycle_per_hour: float = 30.0
    bicycle_per_hour: float = 30.0
    pedestrians_per_hour: float = 900.0
    # vehicles placed along the car lanes before the warm-up, per km of lane, in the mix of
    # the rates above, so the streets are busy from the first step
    vehicles_per_lane_km: float = 0.0
    # share of the parking lanes' spaces taken by a parked car (or van)
    parked_share: float = 0.7
    # how long departures go on [s]; routes are computed for this whole span
    duration_s: float = 1800.0
    # shortest trip, straight-line between start and end edge [m]
    min_trip_m: float = 250.0

    def __post_init__(self) -> None:
        for kind in (*VEHICLE_CLASSES, "pedestrians"):
            _non_negative(f"{kind}_per_hour", getattr(self, f"{kind}_per_hour"))
        if self.passenger_per_hour <= 0:
            raise ValueError(f"passenger_per_hour must be positive, got {self.passenger_per_hour}")
        if self.pedestrians_per_hour <= 0:
            raise ValueError(f"pedestrians_per_hour must be positive, got {self.pedestrians_per_hour}")
        if self.duration_s < 60:
            raise ValueError(f"duration_s must be at least 60, got {self.duration_s}")
        _non_negative("min_trip_m", self.min_trip_m)
        _non_negative("vehicles_per_lane_km", self.vehicles_per_lane_km)
        _fraction("parked_share", self.parked_share)


@dataclass(frozen=True)
class Recipe:
    """A town style: network, roadside and demand."""

    name: str
    description: str = ""
    network: NetworkRecipe = field(default_factory=NetworkRecipe)
    roadside: RoadsideRecipe = field(default_factory=RoadsideRecipe)
    demand: DemandRecipe = field(default_factory=DemandRecipe)

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[a-z][a-z0-9_]*", self.name):
            raise ValueError(f"style name must be lower-case letters, digits and _, got {self.name!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "recipe") -> Recipe:
        data = dict(data)
        known = {"name", "description", "network", "roadside", "demand"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(known)}")
        if "name" not in data:
            raise ValueError(f"{where} has no 'name'")
        return cls(
            name=data["name"],
            description=data.get("description", ""),
            network=NetworkRecipe.from_dict(data.get("network", {}), f"{where}.network"),
            roadside=_from_dict(RoadsideRecipe, data.get("roadside", {}), f"{where}.roadside"),
            demand=_from_dict(DemandRecipe, data.get("demand", {}), f"{where}.demand"),
        )

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["network"]["layout"] = dataclasses.asdict(self.network.layout)
        return _lists(out)


def _lists(value: Any) -> Any:
    """Tuples to lists, so a dict compares equal to its own JSON round trip."""
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_lists(v) for v in value]
    return value


def load_recipe(text: str, where: str) -> Recipe:
    """Parse a recipe from TOML text; `where` names the source in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{where} is not valid TOML: {err}") from err
    return Recipe.from_dict(data, where)


def styles() -> dict[str, Recipe]:
    """The registry: every style shipped in the `towns` package, in STYLE_ORDER first."""
    found: dict[str, Recipe] = {}
    for entry in resources.files("towns").iterdir():
        if entry.name.endswith(".toml"):
            recipe = load_recipe(entry.read_text(encoding="utf-8"), f"towns/{entry.name}")
            if f"{recipe.name}.toml" != entry.name:
                raise ValueError(
                    f"towns/{entry.name} names its style {recipe.name!r}; the file must be called <name>.toml"
                )
            found[recipe.name] = recipe
    missing = [name for name in STYLE_ORDER if name not in found]
    if missing:
        raise RuntimeError(f"town styles {missing} are missing from the towns package")
    ordered = {name: found[name] for name in STYLE_ORDER}
    ordered.update({name: found[name] for name in sorted(found) if name not in ordered})
    return ordered


def get_style(name: str) -> Recipe:
    """Look up a style by name; an unknown name lists the valid ones."""
    registry = styles()
    if name not in registry:
        raise ValueError(f"unknown town style {name!r}; valid styles: {', '.join(registry)}")
    return registry[name]


def town_id(number: int) -> str:
    """town01, town02, ...: the id of the `number`-th town (1-based)."""
    if number < 1:
        raise ValueError(f"town numbers start at 1, got {number}")
    return f"town{number:02d}"


def town_number(town: str) -> int:
    """The number in a town id: town07 -> 7."""
    match = TOWN_ID.match(town)
    if not match or int(match.group(1)) < 1:
        raise ValueError(f"town ids look like town01, town02, ...; got {town!r}")
    return int(match.group(1))


def style_for(number: int) -> str:
    """The style of town `number`: the five styles in order, repeating past town05."""
    if number < 1:
        raise ValueError(f"town numbers start at 1, got {number}")
    return STYLE_ORDER[(number - 1) % len(STYLE_ORDER)]


def town_seed(base_seed: int, number: int) -> int:
    """The seed a town is built with: distinct per town, fixed by the base seed."""
    return (base_seed * 1_000_003 + number * 7919) % (2**31 - 1)
