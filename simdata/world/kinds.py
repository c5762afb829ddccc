"""The two kinds of town behind one protocol: a SUMO town and a highway-env scene.

Everything that differs between them goes through `TownKind`: how a town of the kind is
built, which files a complete folder holds, how its static world is built, how its traffic
is opened, and its roads for a map. `kind_of(info)` picks the kind from town.json. The
builders themselves are the town layer's (simdata.town.build.BUILDERS, which
`simdata towns` uses below this layer), so both dispatch on the same kind names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from simdata.snapshot import Traffic
from simdata.town.build import BUILDERS, NET_FILE, SUMOCFG_FILE, TownSpec
from simdata.town.highway import LANES_FILE, HighwayTraffic, read_lanes
from simdata.town.info import HIGHWAY_ENV, SUMO, TownInfo, read_town
from simdata.town.network import read_network
from simdata.town.traffic import Simulation
from simdata.world.build import build_world
from simdata.world.ground import World
from simdata.world.materials import build_atlas, build_materials
from simdata.world.motorway import build_highway_world

# (centre line (N, 2+) [m], width [m]) of each driving lane and sidewalk, and junction polygons
Roads = tuple[list[tuple[np.ndarray, float]], list[tuple[np.ndarray, float]], list[np.ndarray]]

HIGHWAY_WARMUP_S = 3.0  # highway-env's traffic starts spread out: a long warm-up only drives away
# the last part of a SUMO town's warm-up that the ego drives in its traffic, so at frame 0 it
# is moving, in traffic, somewhere its route took it
EGO_WARMUP_S = 30.0


class TownKind(Protocol):
    """What differs between kinds of town once one is built."""

    name: str
    # how much of the warm-up the ego drives in the traffic before the first frame [s]
    ego_warmup_s: float

    def build(self, spec: TownSpec, folder: Path) -> TownInfo:
        """Build a town of this kind into `folder` (see simdata.town.build.build_town)."""
        ...

    def files(self, info: TownInfo) -> list[str]:
        """The files a complete town folder of this kind holds."""
        ...

    def load_world(self, folder: Path, info: TownInfo) -> World: ...

    def open_traffic(
        self, folder: Path, info: TownInfo, *, seed: int, step_length_s: float, warmup_s: float
    ) -> Traffic: ...

    def roads(self, folder: Path) -> Roads:
        """Driving lanes, sidewalks and junctions, in the world frame, for a map."""
        ...


class SumoTown:
    """A town SUMO built and runs: net.net.xml, routes, libsumo traffic."""

    name = SUMO
    ego_warmup_s = EGO_WARMUP_S

    def build(self, spec: TownSpec, folder: Path) -> TownInfo:
        return BUILDERS[SUMO](spec, folder)

    def files(self, info: TownInfo) -> list[str]:
        return [NET_FILE, SUMOCFG_FILE, *info.files.get("routes", [])]

    def load_world(self, folder: Path, info: TownInfo) -> World:
        return build_world(read_network(folder / NET_FILE), info.recipe, seed=info.seed)

    def open_traffic(
        self, folder: Path, info: TownInfo, *, seed: int, step_length_s: float, warmup_s: float
    ) -> Simulation:
        return Simulation(folder, seed=seed, step_length_s=step_length_s, warmup_s=warmup_s)

    def roads(self, folder: Path) -> Roads:
        net = read_network(folder / NET_FILE)
        roads = [(lane.shape, lane.width_m) for lane in net.driving_lanes()]
        walks = [(lane.shape, lane.width_m) for lane in net.sidewalk_lanes()]
        junctions = [j.polygon for j in net.junctions.values() if len(j.polygon) >= 3]
        return roads, walks, junctions


class HighwayScene:
    """A highway-env scene: its lanes in lanes.json; highway-env runs the traffic."""

    name = HIGHWAY_ENV
    ego_warmup_s = 0.0

    def build(self, spec: TownSpec, folder: Path) -> TownInfo:
        return BUILDERS[HIGHWAY_ENV](spec, folder)

    def files(self, info: TownInfo) -> list[str]:
        return list(info.files.values())

    def load_world(self, folder: Path, info: TownInfo) -> World:
        return build_highway_world(read_lanes(folder / LANES_FILE), info.recipe, seed=info.seed)

    def open_traffic(
        self, folder: Path, info: TownInfo, *, seed: int, step_length_s: float, warmup_s: float
    ) -> HighwayTraffic:
        layout = info.recipe.network.layout
        return HighwayTraffic(
            layout.scenario,
            config=layout.config(),
            seed=seed,
            step_length_s=step_length_s,
            warmup_s=min(warmup_s, HIGHWAY_WARMUP_S),
        )

    def roads(self, folder: Path) -> Roads:
        return [(lane.centre, lane.width_m) for lane in read_lanes(folder / LANES_FILE)], [], []


KINDS: dict[str, TownKind] = {SUMO: SumoTown(), HIGHWAY_ENV: HighwayScene()}


def kind_of(info: TownInfo) -> TownKind:
    return KINDS[info.kind]


def check_town(town_dir: str | Path) -> TownInfo:
    """town.json of a complete town folder; names what is missing otherwise."""
    town_dir = Path(town_dir)
    if not town_dir.is_dir():
        raise FileNotFoundError(f"town folder {town_dir} does not exist; build towns with `simdata towns`")
    info = read_town(town_dir)
    missing = [name for name in kind_of(info).files(info) if not (town_dir / name).is_file()]
    if missing:
        raise FileNotFoundError(
            f"town folder {town_dir} lacks {', '.join(missing)}; rebuild it with `simdata towns --overwrite`"
        )
    return info


def load_world(town_dir: str | Path) -> tuple[World, Any, TownInfo]:
    """The static world, the texture atlas and town.json of a built town."""
    town_dir = Path(town_dir)
    info = check_town(town_dir)
    world = kind_of(info).load_world(town_dir, info)
    atlas = build_atlas(build_materials(info.recipe, seed=info.seed))
    return world, atlas, info


def open_traffic(
    town_dir: str | Path, info: TownInfo, seed: int, step_length_s: float, warmup_s: float
) -> Traffic:
    """The traffic of a built town: SUMO's Simulation, or highway-env's for a highway scene."""
    return kind_of(info).open_traffic(
        Path(town_dir), info, seed=seed, step_length_s=step_length_s, warmup_s=warmup_s
    )
