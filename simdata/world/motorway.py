"""The static 3D world of a highway-env scene: carriageway, paint, guard rails, verges, trees, lamps, signs.

Pure geometry over simdata.town.highway's lanes (no OpenGL, no highway_env), built into the same
World of merged per-tile meshes as a SUMO town, so simdata.render.renderer draws it with no special
case. Lane borders are painted as highway-env declares them (striped or continuous).
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.polygon import orient
from shapely.ops import substring, unary_union
from shapely.prepared import prep

from simdata import seeds
from simdata.town.highway import SCENE_MARGIN_M, RoadLane
from simdata.town.recipe import Recipe
from simdata.world.geometry import add_box, polygons
from simdata.world.ground import ROAD_CELLS, TERRAIN_GRASS, Parts, World, add_flat_skirted, add_paint, dashes
from simdata.world.roadside import SIGN_SPEEDS_KMH, add_sign, add_street_lamp, add_tree

SHOULDER_M = 1.5  # paved beyond the outermost lane line
RAIL_OFFSET_M = 0.7  # guard rail this far outside the paved edge
RAIL_HEIGHT_M = (0.55, 0.9)  # bottom and top of the beam
POST_SPACING_M = 4.0
PIECE_M = 16.0  # long beams are cut into pieces so each lands in its own tile
VERGE_M = 8.0  # no trees closer to the paved edge than this


def _line(points: np.ndarray) -> LineString | None:
    line = LineString(points)
    return line if line.length > 0.5 else None


def build_markings(parts: Parts, lanes: list[RoadLane]) -> None:
    """Each lane border as highway-env declares it: dashed (long dashes at motorway speed) or solid."""
    for lane in lanes:
        fast = lane.speed_mps >= 25.0
        for border, kind in ((lane.left, lane.left_line), (lane.right, lane.right_line)):
            line = _line(border) if kind != "none" else None
            if line is None:
                continue
            if kind == "striped":
                for dash in dashes(line, 6.0 if fast else 3.0, 12.0 if fast else 6.0, 0.15):
                    add_paint(parts, dash)
            else:
                # split long lines so each piece is drawn with the tile it lies in
                n = max(1, int(math.ceil(line.length / PIECE_M)))
                for k in range(n):
                    piece = substring(line, k * line.length / n, (k + 1) * line.length / n)
                    add_paint(parts, piece.buffer(0.1, cap_style="flat"))


def _rings(area) -> list[LineString]:
    """The outer rings of `area`, counter-clockwise: walking along one, the area is on the left."""
    return [LineString(orient(p, 1.0).exterior.coords) for p in polygons(area)]


def build_guard_rails(parts: Parts, paved) -> None:
    """A steel beam on posts all round the paved area, broken only where nothing needs it."""
    for ring in _rings(paved.buffer(RAIL_OFFSET_M, join_style="round", quad_segs=4)):
        ring = ring.simplify(0.05)
        length = ring.length
        z0, z1 = RAIL_HEIGHT_M
        n = max(1, int(math.ceil(length / 2.0)))
        stations = np.linspace(0.0, length, n + 1)
        for a, b in zip(stations[:-1], stations[1:]):
            p, q = ring.interpolate(a), ring.interpolate(b)
            yaw = math.atan2(q.y - p.y, q.x - p.x)
            mid = ((p.x + q.x) / 2.0, (p.y + q.y) / 2.0)
            span = math.hypot(q.x - p.x, q.y - p.y) + 0.05
            add_box(
                parts.at("guardrail", *mid), (*mid, (z0 + z1) / 2.0), (span, 0.06, z1 - z0), yaw, uv_m=2.0
            )
        for s in np.arange(0.0, length, POST_SPACING_M):
            p = ring.interpolate(s)
            add_box(parts.at("guardrail", p.x, p.y), (p.x, p.y, z1 / 2.0), (0.12, 0.12, z1), 0.0, uv_m=1.0)


def _outer_points(lane: RoadLane, offset_m: float, spacing_m: float, start_m: float, paved_near):
    """(x, y, yaw) along the lane's right border pushed `offset_m` outwards, where that is off the road."""
    line = _line(lane.right)
    if line is None:
        return []
    out = []
    for s in np.arange(start_m, line.length - 1.0, spacing_m):
        p, q = line.interpolate(s), line.interpolate(min(s + 0.5, line.length))
        yaw = math.atan2(q.y - p.y, q.x - p.x)
        x, y = p.x + math.sin(yaw) * offset_m, p.y - math.cos(yaw) * offset_m
        if not paved_near.contains(Point(x, y)):
            out.append((x, y, yaw))
    return out


def build_highway_world(lanes: list[RoadLane], recipe: Recipe, seed: int = 0) -> World:
    """The whole static world of a highway-env scene."""
    rng = np.random.default_rng(seeds.town_stream(seed, seeds.MOTORWAY))
    rs = recipe.roadside
    parts = Parts()
    lanes_area = unary_union([Polygon(np.vstack([lane.left, lane.right[::-1]])).buffer(0) for lane in lanes])
    paved = lanes_area.buffer(SHOULDER_M, join_style="round", quad_segs=4)
    xmin, ymin, xmax, ymax = paved.bounds
    area = box(xmin - SCENE_MARGIN_M, ymin - SCENE_MARGIN_M, xmax + SCENE_MARGIN_M, ymax + SCENE_MARGIN_M)
    road_cell = int(rng.integers(ROAD_CELLS))  # one asphalt for the whole road: no patches at tile borders
    for tile, piece in parts.split(paved):
        add_flat_skirted(parts.meshes[("road", tile)], piece, 0.0, uv_m=8.0, cell=road_cell)
    terrain = area.difference(paved)
    for tile, piece in parts.split(terrain):
        add_flat_skirted(parts.meshes[("terrain", tile)], piece, 0.0, uv_m=6.0, cell=TERRAIN_GRASS)
    build_markings(parts, lanes)
    build_guard_rails(parts, paved)
    # lamps and speed signs stand beyond the rail on the right of the outermost lanes
    near = prep(paved.buffer(RAIL_OFFSET_M + 0.3))
    lamps = []
    outer = [lane for lane in lanes if lane.right_line == "continuous"]
    for lane in outer:
        for x, y, yaw in _outer_points(lane, SHOULDER_M + RAIL_OFFSET_M + 1.2, rs.lamp_spacing_m, 10.0, near):
            lamps.append(add_street_lamp(parts, x, y, yaw + math.pi / 2))
        if rs.signs_per_km > 0:
            kmh = min(SIGN_SPEEDS_KMH, key=lambda v: abs(v - lane.speed_mps * 3.6))
            spacing = 1000.0 / rs.signs_per_km
            for x, y, yaw in _outer_points(
                lane, SHOULDER_M + RAIL_OFFSET_M + 2.0, spacing, spacing / 3, near
            ):
                add_sign(parts, x, y, yaw + math.pi, 3 + SIGN_SPEEDS_KMH.index(kmh))
    # woods and single trees on the verges: denser away from the road
    keep_off = prep(paved.buffer(VERGE_M))
    n_trees = int(rng.poisson(max(rs.garden_tree_density, 0.0) * terrain.area / 1000.0))
    for _ in range(n_trees):
        x, y = (
            float(rng.uniform(area.bounds[0], area.bounds[2])),
            float(rng.uniform(area.bounds[1], area.bounds[3])),
        )
        if not keep_off.contains(Point(x, y)):
            add_tree(parts, x, y, rng, scale=float(rng.uniform(0.9, 1.4)))
    meshes = {key: mesh for key, mesh in parts.meshes.items() if not mesh.empty}
    return World(
        parts=meshes,
        bounds=area.bounds,
        lamps=np.array(lamps, dtype=np.float64).reshape(-1, 3),
        signals=[],
        buildings=[],
        seed=seed,
    )
