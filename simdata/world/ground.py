"""The static 3D world of a town: road surface, markings, kerbed sidewalks and terrain, merged per tile.

Pure geometry over the network model (no OpenGL). Everything is merged into one mesh per
material per spatial tile, because draw calls, not triangles, dominate render time. What
stands along the roads (buildings, vegetation, poles, signs) comes from simdata.world.roadside;
simdata.world.build puts the two together.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box
from shapely.ops import unary_union

from simdata.town.network import Network
from simdata.world.geometry import MeshData, add_flat, add_prism, add_walls, clean, rect, simplified, strip

TILE_M = 128.0
KERB_M = 0.15  # sidewalk height above the road
MARKING_Z_M = 0.02  # paint sits this far above the road so depth never fights
MARGIN_M = 40.0  # terrain and buildings reach this far beyond the network
# every ground piece hangs a skirt this deep along its border: where two pieces meet without
# sharing vertices (road, kerb, terrain, tile borders), a crack shows the neighbour's skirt,
# never the sky
SKIRT_M = 0.3

# material name -> semantic class name
MATERIAL_CLASS = {
    "road": "Road",
    "marking": "RoadLine",
    "sidewalk": "Sidewalk",
    "terrain": "Terrain",
    "building": "Building",
    "wall": "Wall",
    "fence": "Fence",
    "guardrail": "GuardRail",
    "vegetation": "Vegetation",
    "pole": "Pole",
    "lamp": "Pole",
    "sign": "TrafficSign",
    "signal": "TrafficLight",
}

# atlas cells of each material (see simdata.world.materials)
ROAD_CELLS = 4
SIDEWALK_PAVING, SIDEWALK_KERB = 0, 1
TERRAIN_GRASS, TERRAIN_SOIL = 0, 1


@dataclass(frozen=True)
class SignalHead:
    """One traffic-light head over a lane: where it hangs and which link it shows."""

    position: tuple[float, float, float]
    # the direction its lamps face [rad] (towards approaching traffic)
    yaw_rad: float
    tls: str
    link_index: int


@dataclass
class World:
    """Static geometry by (material, tile), plus the light sources the renderer animates."""

    parts: dict[tuple[str, tuple[int, int]], MeshData]
    bounds: tuple[float, float, float, float]
    lamps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    signals: list[SignalHead] = field(default_factory=list)
    buildings: list[Polygon] = field(default_factory=list)
    seed: int = 0
    # the ground raised on a kerb (sidewalks), where people stand KERB_M above the road
    raised: shapely.Geometry | None = None

    def __post_init__(self) -> None:
        if self.raised is not None:
            shapely.prepare(self.raised)  # ground_z asks it every frame

    def ground_z(self, xy: np.ndarray) -> np.ndarray:
        """Height [m] of the walkable ground at points `xy` (N, 2): KERB_M on a sidewalk, else 0."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.raised is None or self.raised.is_empty or not len(xy):
            return np.zeros(len(xy))
        return np.where(shapely.contains_xy(self.raised, xy[:, 0], xy[:, 1]), KERB_M, 0.0)

    def tiles(self) -> set[tuple[int, int]]:
        return {tile for _, tile in self.parts}

    def triangle_count(self) -> int:
        return sum(sum(len(f) for f in m.faces) for m in self.parts.values())


def tile_of(x: float, y: float) -> tuple[int, int]:
    return (math.floor(x / TILE_M), math.floor(y / TILE_M))


class Parts:
    """Collects geometry by (material, tile)."""

    def __init__(self) -> None:
        self.meshes: dict[tuple[str, tuple[int, int]], MeshData] = defaultdict(MeshData)

    def at(self, material: str, x: float, y: float) -> MeshData:
        if material not in MATERIAL_CLASS:
            raise KeyError(f"unknown material {material!r}")
        return self.meshes[(material, tile_of(x, y))]

    def split(self, geom: shapely.Geometry) -> list[tuple[tuple[int, int], Polygon]]:
        """Pieces of `geom` cut along tile borders, each with its tile."""
        xmin, ymin, xmax, ymax = geom.bounds
        out = []
        for i in range(math.floor(xmin / TILE_M), math.floor(xmax / TILE_M) + 1):
            for j in range(math.floor(ymin / TILE_M), math.floor(ymax / TILE_M) + 1):
                cell = box(i * TILE_M, j * TILE_M, (i + 1) * TILE_M, (j + 1) * TILE_M)
                for piece in clean(geom.intersection(cell)):
                    out.append(((i, j), piece))
        return out


@dataclass
class Ground:
    """The 2D plan of the town's ground: road, sidewalk and the blocks between them."""

    road: shapely.Geometry
    sidewalk: shapely.Geometry
    blocks: list[Polygon]
    area: Polygon


CLOSE_M = 0.02  # gaps narrower than twice this between lanes and junctions are closed


def _closed(geom: shapely.Geometry) -> shapely.Geometry:
    """`geom` with its hairline gaps, inlets and pinholes (where lane strips and junction
    polygons almost meet) filled: a morphological closing, exact along straight edges."""
    grown = geom.buffer(CLOSE_M, join_style="mitre", mitre_limit=4.0)
    return grown.buffer(-CLOSE_M, join_style="mitre", mitre_limit=4.0)


def plan_ground(network: Network) -> Ground:
    """Road = driving and parking lanes and junctions; sidewalk = sidewalks and walking areas;
    the rest is blocks."""
    road_parts = [
        strip(lane.shape, lane.width_m)
        for lane in network.driving_lanes() + network.parking_lanes()
        if len(lane.shape) >= 2
    ]
    road_parts += [
        Polygon(j.polygon) for j in network.junctions.values() if len(j.polygon) >= 3 and j.type != "dead_end"
    ]
    road = _closed(unary_union([p.buffer(0) for p in road_parts if not p.is_empty]))
    walk_parts = [
        strip(lane.shape, lane.width_m) for lane in network.sidewalk_lanes() if len(lane.shape) >= 2
    ]
    walk_parts += [
        Polygon(w.polygon).buffer(0) for w in network.walking_areas.values() if len(w.polygon) >= 3
    ]
    sidewalk = _closed(unary_union(walk_parts)).difference(road) if walk_parts else Polygon()
    xmin, ymin, xmax, ymax = network.bounds
    area = box(xmin - MARGIN_M, ymin - MARGIN_M, xmax + MARGIN_M, ymax + MARGIN_M)
    blocks = clean(area.difference(unary_union([road, sidewalk])), min_area_m2=1.0)
    return Ground(road=road, sidewalk=sidewalk, blocks=blocks, area=area)


def add_flat_skirted(
    mesh: MeshData, polygon: Polygon, z: float, *, uv_m: float, cell: int = 0, underlay_m: float = 0.0
) -> None:
    """A flat ground piece at height z and its skirt, on one outline (so they share edges),
    and its underlay: the piece's convex hull `underlay_m` below it, triangulated apart, so
    a pinhole between the piece's own triangles shows the same ground, not the sky."""
    polygon = simplified(polygon)
    add_flat(mesh, polygon, z, uv_m=uv_m, cell=cell, simplify=False)
    add_skirt(mesh, polygon, z, cell=cell)
    hull = polygon.convex_hull
    if underlay_m > 0 and isinstance(hull, Polygon) and hull.area > 0:
        add_flat(mesh, hull, z - underlay_m, uv_m=uv_m, cell=cell, simplify=False)


def add_skirt(mesh: MeshData, polygon: Polygon, z: float, *, cell: int = 0) -> None:
    """Walls facing out of `polygon` from its border at height z down SKIRT_M."""
    for ring, outward in ((polygon.exterior, True), *((hole, False) for hole in polygon.interiors)):
        add_walls(mesh, np.asarray(ring.coords), z - SKIRT_M, z, u_m=4.0, v_m=4.0, cell=cell, outward=outward)


def build_surfaces(parts: Parts, ground: Ground, seed: int) -> None:
    """Road (at z=0), sidewalks raised on a kerb, terrain in the blocks; every piece skirted."""
    rng = np.random.default_rng(seed)
    for tile, piece in parts.split(ground.road):
        # asphalt variants by tile, so neighbouring streets differ
        cell = int(rng.integers(ROAD_CELLS))
        add_flat_skirted(parts.meshes[("road", tile)], piece, 0.0, uv_m=8.0, cell=cell, underlay_m=0.03)
    for tile, piece in parts.split(ground.sidewalk):
        add_prism(
            parts.meshes[("sidewalk", tile)],
            piece,
            -SKIRT_M,
            KERB_M,
            side_u_m=1.0,
            side_v_m=1.0,
            top_uv_m=4.0,
            side_cell=SIDEWALK_KERB,
            top_cell=SIDEWALK_PAVING,
        )
        # a floor inside the kerb at road level, facing up: a pinhole where the paving's
        # triangles meet shows paving, not the sky
        add_flat(parts.meshes[("sidewalk", tile)], piece, 0.0, uv_m=4.0, cell=SIDEWALK_PAVING)
    for tile, piece in parts.split(unary_union(ground.blocks)):
        add_flat_skirted(
            parts.meshes[("terrain", tile)], piece, 0.0, uv_m=6.0, cell=TERRAIN_GRASS, underlay_m=0.04
        )


def _offset(shape: np.ndarray, distance_m: float) -> LineString | None:
    """The line `distance_m` to the left of a lane centre line (negative: right)."""
    line = LineString(shape)
    if line.length < 0.5:
        return None
    out = line.offset_curve(distance_m, join_style="round", quad_segs=2)
    return out if isinstance(out, LineString) and not out.is_empty else None


def add_paint(parts: Parts, polygon: Polygon) -> None:
    if polygon.is_empty or polygon.area < 0.01:
        return
    c = polygon.centroid
    add_flat(parts.at("marking", c.x, c.y), polygon, MARKING_Z_M, uv_m=1.0)


def dashes(line: LineString, dash_m: float, gap_m: float, width_m: float) -> list[Polygon]:
    out, s = [], gap_m / 2.0
    while s + dash_m <= line.length:
        seg = shapely.ops.substring(line, s, s + dash_m)
        if isinstance(seg, LineString) and seg.length > 0.1:
            out.append(seg.buffer(width_m / 2.0, cap_style="flat"))
        s += dash_m + gap_m
    return out


def build_markings(parts: Parts, network: Network, road: shapely.Geometry) -> None:
    """Lane lines, centre lines, stop lines and zebra stripes, all RoadLine paint on the road."""
    pairs = {(e.from_junction, e.to_junction) for e in network.road_edges()}
    for edge in network.road_edges():
        lanes = [network.lanes[lane] for lane in edge.lanes if network.lanes[lane].is_driving]
        lanes.sort(key=lambda lane: lane.index)
        # dashed lines between lanes of one direction: 3 m paint, 6 m gap
        for right in lanes[:-1]:
            line = _offset(right.shape, right.width_m / 2.0)
            if line is not None:
                for dash in dashes(line, 3.0, 6.0, 0.12):
                    add_paint(parts, dash)
        if any(network.lanes[lane].is_parking for lane in edge.lanes):
            # the parking lane's border: a solid line on the right of the driving lanes
            line = _offset(lanes[0].shape, -lanes[0].width_m / 2.0 + 0.1)
            if line is not None:
                add_paint(parts, line.buffer(0.06, cap_style="flat"))
        leftmost = lanes[-1]
        two_way = (edge.to_junction, edge.from_junction) in pairs
        # centre line: each direction paints just inside its own left border, giving a double line
        inset = 0.15 if two_way else 0.3
        line = _offset(leftmost.shape, leftmost.width_m / 2.0 - inset)
        if line is not None:
            add_paint(parts, line.buffer(0.06, cap_style="flat"))
    for stop in network.stop_lines:
        lane = network.lanes[stop.lane]
        direction = lane.shape[-1] - lane.shape[-2]
        yaw = math.atan2(direction[1], direction[0])
        centre = stop.centre - 0.4 * np.array([math.cos(yaw), math.sin(yaw)])
        add_paint(parts, rect(tuple(centre), 0.4, lane.width_m - 0.1, yaw))
    for crossing in network.crossings.values():
        line = LineString(crossing.shape)
        if line.length < 1.0:
            continue
        a, b = np.asarray(line.coords[0]), np.asarray(line.coords[-1])
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        for s in np.arange(0.5, line.length - 0.3, 1.0):
            p = line.interpolate(s)
            stripe = rect((p.x, p.y), 0.5, crossing.width_m * 0.9, yaw).intersection(road)
            for piece in clean(stripe):
                add_paint(parts, piece)
