"""What stands along a town's roads: buildings, walls, fences, hedges, trees, lamps, lights and signs.

Pure geometry, sized by the town recipe's roadside numbers and placed with a seeded
generator, so the same town and seed give the same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient
from shapely.prepared import prep
from shapely.strtree import STRtree

from simdata import seeds
from simdata.town.network import Network
from simdata.town.recipe import Recipe
from simdata.town.traffic import parking_tree_spots
from simdata.world.geometry import add_box, add_cylinder, add_prism, add_sphere, rect
from simdata.world.ground import KERB_M, Ground, Parts, SignalHead

FACADE_CELLS = 12  # building cells 0..11 are facades, 12..13 roofs
ROOF_CELLS = (12, 13)
FACADE_REPEAT_M = 12.8  # one facade cell spans 4 bays x 4 floors of 3.2 m
VEG_LEAVES, VEG_BARK, VEG_HEDGE = (0, 1, 2), 3, 4
WALL_CELLS = (0, 1, 2)  # brick, concrete, plaster
SIGN_STOP, SIGN_YIELD, SIGN_BACK = 0, 1, 2
SIGN_SPEEDS_KMH = (20, 30, 40, 50, 60, 70, 80)  # cells 3..9
SIGNAL_POLE_HEIGHT_M = 5.6


@dataclass
class Furniture:
    lamps: np.ndarray
    signals: list[SignalHead] = field(default_factory=list)
    buildings: list[Polygon] = field(default_factory=list)


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1])) if bounds[1] > bounds[0] else float(bounds[0])


def _yaw(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


# -- buildings and lot fronts -------------------------------------------------------------
def _place_lots(
    parts: Parts,
    block: Polygon,
    recipe: Recipe,
    rng: np.random.Generator,
    buildings: list[Polygon],
    open_lots: list[Polygon],
) -> None:
    """Walk the block's street front and fill it with buildings and open lots."""
    rs = recipe.roadside
    inner = block.buffer(-rs.setback_m, join_style="mitre")
    if inner.is_empty or inner.area < 30.0:
        return
    inner_parts = [inner] if isinstance(inner, Polygon) else list(getattr(inner, "geoms", []))
    inside = prep(block.buffer(0.05))
    for part in inner_parts:
        if not isinstance(part, Polygon) or part.area < 30.0:
            continue
        ring = np.asarray(orient(part.simplify(0.8), 1.0).exterior.coords)
        occupied: list[Polygon] = []
        for a, b in zip(ring[:-1], ring[1:]):
            length = float(np.hypot(*(b - a)))
            if length < rs.building_width_m[0]:
                continue
            yaw = _yaw(a, b)
            along = np.array([math.cos(yaw), math.sin(yaw)])
            inward = np.array([-along[1], along[0]])  # left of a counter-clockwise ring
            s = _uniform(rng, rs.building_gap_m) / 2.0
            while True:
                width = _uniform(rng, rs.building_width_m)
                if s + width > length:
                    break
                depth = _uniform(rng, rs.building_depth_m)
                s0 = s
                centre = a + along * (s0 + width / 2.0) + inward * (depth / 2.0)
                lot = rect(tuple(centre), width, depth, yaw)
                s += width + _uniform(rng, rs.building_gap_m)
                if not inside.contains(lot) or any(lot.intersects(o) for o in occupied):
                    continue
                occupied.append(lot)
                front = (a + along * s0, along, yaw, width)
                if rng.random() < rs.open_lot_fraction:
                    open_lots.append(lot)
                    _lot_front(parts, front, lot, recipe, rng, is_open=True)
                    continue
                _building(parts, lot, yaw, recipe, rng)
                buildings.append(lot)
                _lot_front(parts, front, lot, recipe, rng, is_open=False)


def _building(parts: Parts, lot: Polygon, yaw: float, recipe: Recipe, rng: np.random.Generator) -> None:
    height = _uniform(rng, recipe.roadside.building_height_m)
    # taller buildings are rarer: square the uniform draw towards the low end
    low, high = recipe.roadside.building_height_m
    height = low + (high - low) * ((height - low) / max(high - low, 1e-6)) ** 1.6
    c = lot.centroid
    mesh = parts.at("building", c.x, c.y)
    facade = int(rng.integers(FACADE_CELLS))
    roof = ROOF_CELLS[int(rng.integers(len(ROOF_CELLS)))]
    add_prism(
        mesh,
        lot,
        0.0,
        height,
        side_u_m=FACADE_REPEAT_M,
        side_v_m=FACADE_REPEAT_M,
        top_uv_m=8.0,
        side_cell=facade,
        top_cell=roof,
    )
    if height > 9.0 and rng.random() < 0.5:
        # a rooftop structure (stair house, machinery) breaks the flat skyline
        inset = lot.buffer(-min(3.0, 0.3 * math.sqrt(lot.area)))
        if isinstance(inset, Polygon) and inset.area > 4.0:
            add_prism(
                mesh,
                inset,
                height,
                height + float(rng.uniform(1.5, 3.5)),
                side_u_m=6.0,
                side_v_m=6.0,
                top_uv_m=8.0,
                side_cell=roof,
                top_cell=roof,
            )


def _lot_front(
    parts: Parts, front, lot: Polygon, recipe: Recipe, rng: np.random.Generator, is_open: bool
) -> None:
    """A hedge, fence or wall along the front of a lot, between it and the sidewalk."""
    rs = recipe.roadside
    start, along, yaw, width = front
    roll = rng.random()
    if roll < rs.hedge_fraction:
        kind = "hedge"
    elif roll < rs.hedge_fraction + rs.fence_fraction:
        kind = "fence"
    elif roll < rs.hedge_fraction + rs.fence_fraction + rs.wall_fraction:
        kind = "wall"
    else:
        return
    if rs.setback_m < 1.0 and not is_open:
        return  # no room in front of a building that stands at the sidewalk
    back = min(rs.setback_m * 0.5, 1.5) if rs.setback_m >= 1.0 else -0.2
    inward = np.array([-along[1], along[0]])
    centre = start + along * (width / 2.0) - inward * back
    c = (float(centre[0]), float(centre[1]))
    if kind == "hedge":
        add_box(parts.at("vegetation", *c), (*c, 0.6), (width, 0.8, 1.2), yaw, uv_m=2.0, cell=VEG_HEDGE)
    elif kind == "fence":
        add_box(parts.at("fence", *c), (*c, 0.6), (width, 0.06, 1.2), yaw, uv_m=2.4)
        for t in np.arange(0.0, width + 0.01, 2.4):
            p = start + along * t - inward * back
            add_box(parts.at("fence", *c), (float(p[0]), float(p[1]), 0.65), (0.1, 0.1, 1.3), yaw, uv_m=2.4)
    else:
        height = float(rng.uniform(1.4, 2.2))
        add_box(
            parts.at("wall", *c),
            (*c, height / 2.0),
            (width, 0.3, height),
            yaw,
            uv_m=3.0,
            cell=WALL_CELLS[int(rng.integers(len(WALL_CELLS)))],
        )


# -- vegetation ---------------------------------------------------------------------------
def add_tree(parts: Parts, x: float, y: float, rng: np.random.Generator, scale: float = 1.0) -> None:
    mesh = parts.at("vegetation", x, y)
    trunk_h = float(rng.uniform(2.2, 3.5)) * scale
    add_cylinder(
        mesh,
        (x, y, 0.0),
        float(rng.uniform(0.14, 0.22)) * scale,
        trunk_h + 0.8,
        sections=6,
        uv_m=1.5,
        cell=VEG_BARK,
        top=False,
    )
    leaves = VEG_LEAVES[int(rng.integers(len(VEG_LEAVES)))]
    radius = float(rng.uniform(1.8, 3.0)) * scale
    # a 20-face canopy: trees are the most numerous objects, and triangles cost on a CPU rasteriser
    add_sphere(
        mesh, (x, y, trunk_h + radius * 0.8), radius, subdivisions=0, squash=0.85, uv_m=2.0, cell=leaves
    )
    if rng.random() < 0.5:
        off = rng.uniform(-0.6, 0.6, size=2) * radius
        add_sphere(
            mesh,
            (x + off[0], y + off[1], trunk_h + radius * 1.3),
            radius * 0.7,
            subdivisions=0,
            squash=0.9,
            uv_m=2.0,
            cell=leaves,
        )


def _points_along(line: LineString, spacing_m: float, offset_m: float) -> list[tuple[float, float, float]]:
    """(x, y, yaw) every `spacing_m` along a line, starting `offset_m` in."""
    out = []
    for s in np.arange(offset_m, line.length - 1.0, spacing_m):
        p, q = line.interpolate(s), line.interpolate(min(s + 0.5, line.length))
        out.append((p.x, p.y, math.atan2(q.y - p.y, q.x - p.x)))
    return out


# -- poles --------------------------------------------------------------------------------
def add_street_lamp(parts: Parts, x: float, y: float, arm_yaw: float) -> tuple[float, float, float]:
    """A 7 m lamp post with an arm over the road; returns the lamp head position."""
    pole = parts.at("pole", x, y)
    add_cylinder(pole, (x, y, 0.0), 0.09, 7.0, sections=6)
    d = np.array([math.cos(arm_yaw), math.sin(arm_yaw)])
    mid = np.array([x, y]) + d * 0.8
    add_box(pole, (float(mid[0]), float(mid[1]), 6.95), (1.6, 0.08, 0.08), arm_yaw)
    head = np.array([x, y]) + d * 1.6
    add_box(parts.at("lamp", x, y), (float(head[0]), float(head[1]), 6.85), (0.7, 0.3, 0.14), arm_yaw)
    return (float(head[0]), float(head[1]), 6.75)


def add_sign(parts: Parts, x: float, y: float, facing_yaw: float, cell: int) -> None:
    """A sign post with its plate facing `facing_yaw` (towards the traffic it is for)."""
    add_cylinder(parts.at("pole", x, y), (x, y, 0.0), 0.045, 2.6, sections=6)
    sign = parts.at("sign", x, y)
    f = np.array([math.cos(facing_yaw), math.sin(facing_yaw)])
    side = np.array([-f[1], f[0]])
    centre = np.array([x, y]) + f * 0.06
    half = 0.4
    z0, z1 = 2.0, 2.8
    # front plate (sign face) and back plate, as two quads
    for normal, cell_id, shift in ((f, cell, 0.012), (-f, SIGN_BACK, -0.012)):
        c = centre + normal * abs(shift)
        a, b = c - side * half, c + side * half
        if normal is not f:
            a, b = b, a
        pos = np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]])
        uv = np.array([[0, 0], [0.999, 0], [0.999, 0.999], [0, 0.999]])
        nrm = np.tile([normal[0], normal[1], 0.0], (4, 1))
        sign.add(pos, np.array([[0, 1, 2], [0, 2, 3]]), nrm, uv, cell_id)


def _parking_m(network: Network, edge_id: str) -> float:
    """Width of the parking lane between an edge's driving lanes and its kerb (0: none)."""
    return sum(
        network.lanes[lane].width_m for lane in network.edges[edge_id].lanes if network.lanes[lane].is_parking
    )


def _signals(parts: Parts, network: Network, rng: np.random.Generator) -> list[SignalHead]:
    """A pole on the right of each signalised approach, an arm over its lanes, a head per lane."""
    heads: list[SignalHead] = []
    by_edge: dict[str, list] = {}
    for stop in network.stop_lines:
        if stop.tls is not None and stop.link_indices:
            by_edge.setdefault(network.lanes[stop.lane].edge, []).append(stop)
    for stops in by_edge.values():
        stops.sort(key=lambda s: network.lanes[s.lane].index)
        first = network.lanes[stops[0].lane]
        yaw = _yaw(first.shape[-2], first.shape[-1])
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([fwd[1], -fwd[0]])
        base = stops[0].right + right * (1.0 + _parking_m(network, first.edge)) - fwd * 1.0
        x, y = float(base[0]), float(base[1])
        add_cylinder(parts.at("pole", x, y), (x, y, KERB_M), 0.12, SIGNAL_POLE_HEIGHT_M, sections=8)
        far = stops[-1].centre - fwd * 1.0
        span = float(np.dot(far - base, -right)) + 0.5
        mid = base - right * (span / 2.0)
        add_box(
            parts.at("pole", x, y),
            (float(mid[0]), float(mid[1]), SIGNAL_POLE_HEIGHT_M - 0.2),
            (span, 0.1, 0.1),
            yaw + math.pi / 2,
        )
        for stop in stops:
            at = base - right * float(np.dot(stop.centre - base, -right))
            centre = (float(at[0]), float(at[1]), SIGNAL_POLE_HEIGHT_M - 0.85)
            add_box(parts.at("signal", x, y), centre, (0.3, 0.36, 1.0), yaw)
            heads.append(
                SignalHead(
                    position=centre, yaw_rad=yaw + math.pi, tls=stop.tls, link_index=min(stop.link_indices)
                )
            )
        # a second, low head on the pole for the first lane, as most towns have
        low = (x, y, 2.6)
        add_box(
            parts.at("signal", x, y), (x - fwd[0] * 0.25, y - fwd[1] * 0.25, low[2]), (0.3, 0.36, 1.0), yaw
        )
        heads.append(
            SignalHead(
                position=(x - fwd[0] * 0.25, y - fwd[1] * 0.25, low[2]),
                yaw_rad=yaw + math.pi,
                tls=stops[0].tls,
                link_index=min(stops[0].link_indices),
            )
        )
    return heads


def _junction_signs(parts: Parts, network: Network, rng: np.random.Generator) -> None:
    """Stop or yield signs on the minor approaches (every link giving way) of unsignalised junctions."""
    rightmost: dict[str, int] = {}
    for stop in network.stop_lines:
        lane = network.lanes[stop.lane]
        rightmost[lane.edge] = min(rightmost.get(lane.edge, lane.index), lane.index)
    for stop in network.stop_lines:
        lane = network.lanes[stop.lane]
        if stop.tls is not None or lane.index != rightmost[lane.edge]:
            continue
        junction = network.junctions[stop.junction]
        if not (junction.type == "allway_stop" or (junction.type.startswith("priority") and stop.yields)):
            continue
        edge = network.edges[lane.edge]
        yaw = _yaw(lane.shape[-2], lane.shape[-1])
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([fwd[1], -fwd[0]])
        p = stop.right + right * (1.2 + _parking_m(network, edge.id)) - fwd * 1.5
        cell = SIGN_STOP if junction.type == "allway_stop" or rng.random() < 0.6 else SIGN_YIELD
        add_sign(parts, float(p[0]), float(p[1]), yaw + math.pi, cell)


def _speed_signs(parts: Parts, network: Network, recipe: Recipe, rng: np.random.Generator) -> None:
    for edge in network.road_edges():
        lanes = [network.lanes[lane] for lane in edge.lanes]
        driving = [lane for lane in lanes if lane.is_driving]
        length = max(lane.length_m for lane in driving)
        if length < 40.0 or rng.random() > recipe.roadside.signs_per_km * length / 1000.0:
            continue
        lane = min(driving, key=lambda ln: ln.index)
        line = LineString(lane.shape)
        p, q = line.interpolate(12.0), line.interpolate(12.5)
        yaw = math.atan2(q.y - p.y, q.x - p.x)
        right = np.array([math.sin(yaw), -math.cos(yaw)])
        sidewalk = [ln for ln in lanes if ln.is_sidewalk]
        offset = (
            lane.width_m / 2.0
            + _parking_m(network, edge.id)
            + (sidewalk[0].width_m - 0.4 if sidewalk else 0.6)
        )
        at = np.array([p.x, p.y]) + right * offset
        kmh = min(SIGN_SPEEDS_KMH, key=lambda v: abs(v - lane.speed_mps * 3.6))
        add_sign(parts, float(at[0]), float(at[1]), yaw + math.pi, 3 + SIGN_SPEEDS_KMH.index(kmh))


def build_roadside(parts: Parts, network: Network, ground: Ground, recipe: Recipe, seed: int) -> Furniture:
    """Everything along the roads; geometry goes into `parts`, light sources are returned."""
    rng = np.random.default_rng(seeds.town_stream(seed, seeds.ROADSIDE))
    rs = recipe.roadside
    buildings: list[Polygon] = []
    open_lots: list[Polygon] = []
    for block in sorted(ground.blocks, key=lambda b: (round(b.centroid.x), round(b.centroid.y))):
        if block.area >= 150.0:
            _place_lots(parts, block, recipe, rng, buildings, open_lots)
    tree = STRtree(buildings) if buildings else None

    def free(x: float, y: float, clearance: float) -> bool:
        if tree is None:
            return True
        hits = tree.query(Point(x, y).buffer(clearance))
        return len(hits) == 0

    lamps = []
    for lane in network.sidewalk_lanes():
        if len(lane.shape) < 2:
            continue
        kerb = LineString(lane.shape).offset_curve(lane.width_m / 2.0 - 0.35)
        if isinstance(kerb, LineString) and kerb.length > 8.0:
            for x, y, yaw in _points_along(kerb, rs.lamp_spacing_m, rs.lamp_spacing_m / 2.0):
                lamps.append(add_street_lamp(parts, x, y, yaw + math.pi / 2))
        if rs.tree_spacing_m > 0:
            # wide sidewalks get trees near the kerb; narrow ones behind, in the setback
            offset = lane.width_m / 2.0 - 0.9 if lane.width_m >= 3.0 else -(lane.width_m / 2.0 + 1.3)
            line = LineString(lane.shape).offset_curve(offset)
            if isinstance(line, LineString) and line.length > 8.0:
                for x, y, _ in _points_along(line, rs.tree_spacing_m, rs.tree_spacing_m * 0.25):
                    if free(x, y, 1.5):
                        add_tree(parts, x, y, rng, scale=0.9)
    for lane_id, spots in sorted(parking_tree_spots(network, rs.parking_tree_spacing_m).items()):
        line = LineString(network.lanes[lane_id].shape)
        for at in spots:
            p = line.interpolate(at)
            q = line.interpolate(at + 0.5)
            # a kerbed pit of paving, and the tree in it
            add_box(
                parts.at("sidewalk", p.x, p.y),
                (p.x, p.y, KERB_M / 2.0),
                (1.4, 1.4, KERB_M),
                math.atan2(q.y - p.y, q.x - p.x),
            )
            add_tree(parts, p.x, p.y, rng, scale=0.8)
    for lot in open_lots:
        n = rng.poisson(rs.garden_tree_density * lot.area / 1000.0 + 0.3)
        minx, miny, maxx, maxy = lot.bounds
        inside = prep(lot.buffer(-1.0))
        for _ in range(int(n)):
            x, y = rng.uniform(minx, maxx), rng.uniform(miny, maxy)
            if inside.contains(Point(x, y)):
                add_tree(parts, float(x), float(y), rng)
    signals = _signals(parts, network, rng)
    _junction_signs(parts, network, rng)
    _speed_signs(parts, network, recipe, rng)
    return Furniture(
        lamps=np.array(lamps, dtype=np.float64).reshape(-1, 3), signals=signals, buildings=buildings
    )
