"""Procedural shapes of moving actors: cars, vans, buses, trucks and pedestrians.

Each shape is a few MeshData parts keyed by what the renderer colours separately (body
paint, glass, rubber: the tyres and a truck's bumper, grille and chassis, head and tail
lights; shirt, trousers, skin). Vehicles are built around their box centre with x forward,
y left, z up, so they are posed straight from a traffic snapshot; pedestrians stand on their
origin.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from shapely.geometry import Polygon

from simdata.world.geometry import (
    MeshData,
    add_box,
    add_cylinder,
    add_prism,
    add_sphere,
    orient_each,
    transform,
)

VEHICLE_PARTS = ("body", "glass", "rubber", "headlight", "taillight", "shadow", "rider", "skin")
TWO_WHEELERS = ("bicycle", "motorcycle")
VEHICLE_KINDS = ("passenger", "van", "bus", "truck", *TWO_WHEELERS)
PERSON_PARTS = ("shirt", "trousers", "skin")
# Lamps glow in the colour pass only, chosen per vehicle by bits of its pose (see
# simdata.render.renderer): the same geometry is drawn lit or unlit, so weather and braking never
# change labels or depth.
HEADLIGHTS_ON, TAILLIGHTS_ON = 1, 2
# the body stops this far inside each end of the vehicle's 3D box, and the lamps stand
# 5 mm proud of it, so nothing sticks out of the box
BODY_INSET_M = 0.02
LAMP_DEPTH_M = 0.05

# Car paints, sRGB 0..1: mostly greys, whites and blacks, as on real streets.
PAINTS = np.array(
    [
        [0.92, 0.92, 0.92],
        [0.75, 0.76, 0.78],
        [0.45, 0.46, 0.48],
        [0.08, 0.08, 0.09],
        [0.12, 0.16, 0.35],
        [0.55, 0.06, 0.06],
        [0.20, 0.35, 0.55],
        [0.85, 0.80, 0.70],
        [0.10, 0.30, 0.18],
        [0.90, 0.55, 0.10],
        [0.30, 0.30, 0.32],
        [0.65, 0.10, 0.25],
    ]
)
CLOTHES = np.array(
    [
        [0.15, 0.20, 0.45],
        [0.70, 0.10, 0.10],
        [0.85, 0.85, 0.80],
        [0.10, 0.10, 0.10],
        [0.30, 0.50, 0.25],
        [0.90, 0.70, 0.20],
        [0.45, 0.30, 0.20],
        [0.50, 0.50, 0.55],
    ]
)


def stable_hash(text: str) -> int:
    """A hash that is the same in every process (Python's hash() is salted)."""
    h = 2166136261
    for ch in text.encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h


def paint_index(vehicle_id: str) -> int:
    """Which of PAINTS a vehicle wears: fixed by its id, so it is kept across frames."""
    return stable_hash(vehicle_id) % len(PAINTS)


def clothes_index(person_id: str) -> int:
    """Which of CLOTHES a person wears, fixed by its id."""
    return stable_hash(person_id) % len(CLOTHES)


def _wheel(mesh: MeshData, x: float, y: float, z: float, radius: float, width: float) -> None:
    """A tyre closed at both ends (faces are culled from behind, so an open end shows the
    road through the wheel, in colour and in the labels)."""
    half = MeshData()
    add_cylinder(half, (0.0, 0.0, 0.0), radius, width / 2.0, sections=10)  # capped at +width/2
    wheel = MeshData()
    wheel.extend(half)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # half a turn about x: the cap goes to -width/2
    wheel.extend(transform(half, flip))
    # stand the cylinder on its side: its axis (z) becomes the car's y axis
    rot = np.eye(4)
    rot[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    rot[:3, 3] = [x, y, z]
    mesh.extend(transform(wheel, rot))


def _ring(mesh: MeshData, x: float, z: float, radius: float, thickness: float, width: float) -> None:
    """A bicycle tyre: a closed ring about an axis along y, open in the middle (spokes are
    too thin to draw), so the road shows through it from either side, as it does."""
    angles = np.linspace(0.0, 2.0 * np.pi, 14, endpoint=False)
    radial = np.column_stack([np.cos(angles), np.zeros_like(angles), np.sin(angles)])
    centre = np.array([x, 0.0, z])
    inner = radius - thickness

    def loop(r: float, y: float) -> np.ndarray:
        return centre + r * radial + np.array([0.0, y, 0.0])

    half = width / 2.0
    strips = [  # (loop a, loop b, normal): the outer and inner walls, then the two side faces
        (loop(radius, -half), loop(radius, half), radial),
        (loop(inner, -half), loop(inner, half), -radial),
        (loop(inner, half), loop(radius, half), np.tile([0.0, 1.0, 0.0], (len(angles), 1))),
        (loop(inner, -half), loop(radius, -half), np.tile([0.0, -1.0, 0.0], (len(angles), 1))),
    ]
    n = len(angles)
    k = np.arange(n)
    faces = np.vstack(
        [np.column_stack([k, (k + 1) % n, n + (k + 1) % n]), np.column_stack([k, n + (k + 1) % n, n + k])]
    )
    for a, b, normal in strips:
        pos = np.vstack([a, b])
        normals = np.vstack([normal, normal])
        mesh.add(pos, orient_each(pos, faces, normals), normals, np.zeros((2 * n, 2)))


def _lamps(
    parts: dict[str, MeshData], length: float, head: tuple[float, ...], tail: tuple[float, ...]
) -> None:
    """A pair of head lamps and of tail lamps, each given as (y of the right one from the
    centre line, z, width, height); their faces stand 5 mm proud of the body's ends (`length`
    is the body's), so nothing sticks out of the vehicle's box."""
    for side in (-1, 1):
        y, z, w, h = head
        add_box(parts["headlight"], (length / 2.0 - 0.02, side * y, z), (LAMP_DEPTH_M, w, h))
        y, z, w, h = tail
        add_box(
            parts["taillight"],
            (-length / 2.0 - 0.005 + LAMP_DEPTH_M / 2.0, side * y, z),
            (LAMP_DEPTH_M, w, h),
        )


def _wheels_and_shadow(
    parts: dict[str, MeshData],
    L: float,
    W: float,
    H: float,
    axles: tuple[float, float],
    track: float,
    radius: float,
    width: float,
) -> None:
    """Four wheels standing on the box's floor (`track`: each wheel's y from the centre
    line), and a dark contact shadow under the body, inside the vehicle's own box (so its
    label is right)."""
    bottom = -H / 2.0
    for side in (-1, 1):
        for x in axles:
            _wheel(parts["rubber"], x, side * track, bottom + radius, radius, width)
    add_box(parts["shadow"], (0.0, 0.0, bottom + 0.02), (L * 0.96, W * 0.96, 0.02))


def _extrude_side(mesh: MeshData, outline: list[tuple[float, float]], width: float) -> None:
    """A part drawn as its side outline (x forward, z up), extruded across `width`, centred."""
    piece = MeshData()
    add_prism(
        piece,
        Polygon(outline),
        -width / 2.0,
        width / 2.0,
        side_u_m=1.0,
        side_v_m=1.0,
        top_uv_m=1.0,
        bottom=True,
    )
    # the prism's z becomes the vehicle's y (a rotation, so the faces keep facing out)
    rot = np.eye(4)
    rot[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    mesh.extend(transform(piece, rot))


def _arch(
    x: float, z_centre: float, radius: float, z_sill: float, steps: int = 7
) -> list[tuple[float, float]]:
    """The bottom edge of a body, going forward, over a wheel centred at (x, z_centre)."""
    points = [(x - radius, z_sill)]
    for t in np.linspace(math.pi, 0.0, steps):
        points.append((x + radius * math.cos(t), z_centre + radius * math.sin(t)))
    points.append((x + radius, z_sill))
    return points


def _car_body(parts: dict[str, MeshData], kind: str, L: float, W: float, H: float) -> None:
    """A car or van as CARLA-like low-poly side profiles: body with a bonnet, wheel arches and
    a boot (car) or a cargo box (van), a glasshouse with a windscreen and rear window, pillars,
    a roof, mirrors, wheels under the arches and lamps; all inside the L x W x H box."""
    van = kind == "van"
    bottom, top = -H / 2.0, H / 2.0
    wheel_r = 0.34 if van else 0.32
    axle = 0.35 * L
    sill = bottom + (0.26 if van else 0.2)
    centre_z = bottom + wheel_r
    arch_r = wheel_r + 0.05
    nose = bottom + (0.85 if van else 0.62)  # top of the front face
    belt = bottom + (1.15 if van else 0.86)  # where the windows begin
    bonnet = 0.75 if van else 1.15  # nose to windscreen base
    x_screen = L / 2.0 - bonnet
    x_roof_front = x_screen - (0.55 if van else 0.75)
    body_w = W - 0.1  # mirrors reach the box's sides
    bottom_edge = [(-L / 2.0 + 0.06, sill)]
    bottom_edge += _arch(-axle, centre_z, arch_r, sill) + _arch(axle, centre_z, arch_r, sill)
    front = [(L / 2.0 - 0.06, sill), (L / 2.0, sill + 0.1), (L / 2.0, nose - 0.05), (L / 2.0 - 0.15, nose)]
    if van:
        # cargo box to the roof: bonnet, windscreen line, flat roof, upright back
        upper = [
            (x_screen, belt),
            (x_roof_front, top - 0.02),
            (-L / 2.0 + 0.03, top - 0.02),
            (-L / 2.0, top - 0.1),
        ]
        rear = [(-L / 2.0, sill + 0.1)]
    else:
        x_rear = -L / 2.0 + 0.55  # base of the rear window; the boot lies behind it
        upper = [(x_screen, belt), (x_rear, belt), (-L / 2.0 + 0.05, belt - 0.04), (-L / 2.0, belt - 0.12)]
        rear = [(-L / 2.0, sill + 0.12)]
    _extrude_side(parts["body"], bottom_edge + front + upper + rear, body_w)
    if van:
        # windscreen and cab side windows, standing 1 cm proud of the body
        glass = [
            (x_screen + 0.02, belt),
            (x_roof_front + 0.02, top - 0.1),
            (x_roof_front - 0.9, top - 0.1),
            (x_roof_front - 0.9, belt),
        ]
        _extrude_side(parts["glass"], glass, body_w + 0.02)
        pillar_x, pillar_w = x_roof_front - 0.95, body_w + 0.04
    else:
        x_roof_back = -L / 2.0 + 1.2
        roof = top - 0.05
        glass = [(x_screen, belt), (x_roof_front, roof), (x_roof_back, roof), (x_rear, belt)]
        _extrude_side(parts["glass"], glass, body_w - 0.12)
        # the roof panel and the pillars between the windows, in paint
        add_box(
            parts["body"],
            ((x_roof_front + x_roof_back) / 2.0, 0.0, top - 0.03),
            (x_roof_front - x_roof_back + 0.08, body_w - 0.1, 0.06),
        )
        pillar_x, pillar_w = (x_roof_front + x_roof_back) / 2.0 - 0.1, body_w - 0.08
    add_box(parts["body"], (pillar_x, 0.0, (belt + top) / 2.0 - 0.03), (0.1, pillar_w, top - belt - 0.06))
    for side in (-1, 1):  # wing mirrors at the windscreen's foot
        add_box(parts["body"], (x_screen - 0.15, side * (W / 2.0 - 0.06), belt + 0.08), (0.12, 0.12, 0.1))
    _wheels_and_shadow(parts, L, W, H, (axle, -axle), body_w / 2.0 - 0.13, wheel_r, 0.22)
    lamp_y = body_w / 2.0 - 0.25
    _lamps(parts, L, (lamp_y, nose - 0.14, 0.32, 0.14), (lamp_y, belt - (0.3 if van else 0.25), 0.26, 0.16))


@lru_cache(maxsize=64)
def vehicle_shape(kind: str, length_m: float, width_m: float, height_m: float) -> dict[str, MeshData]:
    """The parts of a vehicle of `kind` (one of VEHICLE_KINDS; any other SUMO type is drawn
    as a passenger car)."""
    if kind in TWO_WHEELERS:
        return _two_wheeler(kind, length_m, width_m, height_m)
    parts = {name: MeshData() for name in VEHICLE_PARTS}
    if kind not in ("bus", "truck"):
        _car_body(
            parts, "van" if kind == "van" else "passenger", length_m - 2.0 * BODY_INSET_M, width_m, height_m
        )
        return parts
    L = length_m - 2.0 * BODY_INSET_M  # the body's length, inside the box
    (_bus_body if kind == "bus" else _truck_body)(parts, L, width_m, height_m)
    return parts


def _bus_body(parts: dict[str, MeshData], L: float, W: float, H: float) -> None:
    """A city bus: a low-floor side profile with two wheel arches and a rounded roof edge, a
    windscreen down to the bumper, a band of side windows split by pillars, glazed doors on
    the kerb side (y < 0), a rear window, mirrors reaching forward and lamps."""
    bottom, top = -H / 2.0, H / 2.0
    wheel_r = 0.5
    centre_z = bottom + wheel_r
    sill = bottom + 0.32
    x_front, x_rear = L / 2.0 - 2.6, -L / 2.0 + 3.3  # axles: the front overhang is the shorter
    body_w = W - 0.1  # mirrors reach the box's sides
    bottom_edge = [(-L / 2.0 + 0.05, sill)]
    bottom_edge += _arch(x_rear, centre_z, wheel_r + 0.06, sill) + _arch(
        x_front, centre_z, wheel_r + 0.06, sill
    )
    outline = bottom_edge + [
        (L / 2.0 - 0.05, sill),
        (L / 2.0, sill + 0.1),
        (L / 2.0, top - 0.3),
        (L / 2.0 - 0.25, top),
        (-L / 2.0 + 0.25, top),
        (-L / 2.0, top - 0.3),
        (-L / 2.0, sill + 0.1),
    ]
    _extrude_side(parts["body"], outline, body_w)
    belt, window_top = bottom + 1.3, top - 0.3
    # the side windows, 1 cm proud of the body, and the pillars between them in paint
    x0, x1 = -L / 2.0 + 0.35, L / 2.0 - 0.3
    add_box(
        parts["glass"],
        ((x0 + x1) / 2.0, 0.0, (belt + window_top) / 2.0),
        (x1 - x0, body_w + 0.02, window_top - belt),
    )
    for x in np.linspace(x0 + 1.3, x1 - 1.3, 7):
        add_box(
            parts["body"],
            (float(x), 0.0, (belt + window_top) / 2.0),
            (0.14, body_w + 0.04, window_top - belt),
        )
    # windscreen (from the bumper to under the destination sign) and rear window
    add_box(
        parts["glass"],
        (L / 2.0 - 0.005, 0.0, (bottom + 0.75 + top - 0.45) / 2.0),
        (0.03, body_w - 0.12, top - 0.45 - bottom - 0.75),
    )
    add_box(
        parts["glass"],
        (-L / 2.0 + 0.005, 0.0, (belt + 0.2 + window_top) / 2.0),
        (0.03, body_w - 0.4, window_top - belt - 0.2),
    )
    add_box(parts["headlight"], (L / 2.0 - 0.005, 0.0, top - 0.3), (0.03, 1.2, 0.22))  # destination sign
    # doors on the kerb side: glass from the step to the window tops
    for x in (L / 2.0 - 0.95, 0.2):
        add_box(
            parts["glass"],
            (x, -(body_w / 2.0 + 0.015), (sill + 0.1 + window_top) / 2.0),
            (1.2, 0.03, window_top - sill - 0.1),
        )
    for side in (-1, 1):
        # mirrors on arms, forward of the front corners at the windscreen's height
        add_box(parts["body"], (L / 2.0 - 0.05, side * (W / 2.0 - 0.08), top - 0.55), (0.1, 0.16, 0.05))
        add_box(parts["body"], (L / 2.0 - 0.05, side * (W / 2.0 - 0.06), top - 0.85), (0.08, 0.12, 0.4))
    _wheels_and_shadow(parts, L, W, H, (x_front, x_rear), body_w / 2.0 - 0.16, wheel_r, 0.3)
    _lamps(
        parts,
        L,
        (body_w / 2.0 - 0.3, bottom + 0.55, 0.4, 0.16),
        (body_w / 2.0 - 0.12, bottom + 0.95, 0.16, 0.5),
    )


def _truck_body(parts: dict[str, MeshData], L: float, W: float, H: float) -> None:
    """A box truck: a cab over the front axle with a steep windscreen, door windows, a
    bumper and mirrors; behind it, on a dark chassis, a cargo box to the full height."""
    bottom, top = -H / 2.0, H / 2.0
    wheel_r = 0.5
    centre_z = bottom + wheel_r
    cab_len, cab_top = 2.1, bottom + 2.85
    x_back = L / 2.0 - cab_len  # the back of the cab
    x_front, x_rear = L / 2.0 - 1.15, -L / 2.0 + 1.7
    sill = bottom + 0.5
    body_w = W - 0.1
    screen_foot = bottom + 1.6
    outline = [(x_back, sill)] + _arch(x_front, centre_z, wheel_r + 0.06, sill)
    outline += [
        (L / 2.0 - 0.04, sill),
        (L / 2.0, sill + 0.1),
        (L / 2.0, screen_foot),
        (L / 2.0 - 0.15, cab_top - 0.08),
        (L / 2.0 - 0.3, cab_top),
        (x_back, cab_top),
    ]
    _extrude_side(parts["body"], outline, body_w)
    # windscreen and door windows in one piece, 1 cm proud of the cab
    glass = [
        (L / 2.0 + 0.01, screen_foot + 0.05),
        (L / 2.0 - 0.13, cab_top - 0.15),
        (L / 2.0 - 1.15, cab_top - 0.15),
        (L / 2.0 - 1.15, screen_foot + 0.05),
    ]
    _extrude_side(parts["glass"], glass, body_w + 0.02)
    add_box(parts["rubber"], (L / 2.0 - 0.01, 0.0, bottom + 0.62), (0.03, body_w - 0.1, 0.3))  # bumper
    add_box(parts["rubber"], (L / 2.0 - 0.01, 0.0, bottom + 1.2), (0.03, body_w - 0.6, 0.45))  # grille
    # the chassis under the cargo box, and the box itself (a gap behind the cab)
    box_front = x_back - 0.15
    add_box(
        parts["rubber"],
        ((box_front - L / 2.0) / 2.0 + 0.2, 0.0, bottom + 0.85),
        (box_front + L / 2.0 - 0.4, 1.0, 0.3),
    )
    box_floor = bottom + 1.1
    add_box(
        parts["body"],
        ((box_front - L / 2.0) / 2.0, 0.0, (box_floor + top) / 2.0),
        (box_front + L / 2.0, W - 0.04, top - box_floor),
    )
    for side in (-1, 1):  # mirrors at the cab's front corners
        add_box(parts["body"], (L / 2.0 - 0.25, side * (W / 2.0 - 0.05), bottom + 2.15), (0.08, 0.1, 0.45))
    _wheels_and_shadow(parts, L, W, H, (x_front, x_rear), body_w / 2.0 - 0.15, wheel_r, 0.3)
    lamp_y = body_w / 2.0 - 0.3
    _lamps(parts, L, (lamp_y, bottom + 0.95, 0.35, 0.18), (lamp_y, box_floor + 0.1, 0.3, 0.18))


def _two_wheeler(kind: str, length_m: float, width_m: float, height_m: float) -> dict[str, MeshData]:
    """A bicycle or motorcycle with its rider, inside the vehicle's box (as CARLA labels them,
    the rider belongs to the vehicle)."""
    parts = {name: MeshData() for name in VEHICLE_PARTS}
    L, H = length_m - 2.0 * BODY_INSET_M, height_m
    bottom = -H / 2.0
    motor = kind == "motorcycle"
    r = 0.3 if motor else 0.34
    for x in (L / 2.0 - r, -(L / 2.0 - r)):
        if motor:
            _wheel(parts["rubber"], x, 0.0, bottom + r, r, 0.12)
        else:
            _ring(parts["rubber"], x, bottom + r, r, 0.05, 0.05)
    seat_z = bottom + (0.8 if motor else 0.95)
    if motor:
        add_box(parts["body"], (0.05, 0.0, bottom + 0.55), (L * 0.5, 0.32, 0.4))  # engine and tank
        add_box(parts["body"], (-0.35, 0.0, seat_z - 0.05), (0.6, 0.3, 0.1))  # seat
        add_box(parts["body"], (L / 2.0 - r - 0.05, 0.0, bottom + 0.8), (0.1, 0.1, 0.55))  # fork
        add_box(parts["body"], (L / 2.0 - r - 0.12, 0.0, bottom + 1.05), (0.06, 0.7, 0.05))  # handlebar
        add_box(parts["headlight"], (L / 2.0 - r + 0.05, 0.0, bottom + 0.95), (LAMP_DEPTH_M, 0.16, 0.14))
        add_box(parts["taillight"], (-L / 2.0 + 0.2, 0.0, seat_z), (LAMP_DEPTH_M, 0.12, 0.06))
    else:
        add_box(parts["body"], (0.0, 0.0, bottom + 0.75), (L - 2.0 * r, 0.05, 0.05))  # top tube
        add_box(parts["body"], (-0.25, 0.0, bottom + 0.62), (0.05, 0.05, 0.62))  # seat tube
        add_box(parts["body"], (L / 2.0 - r - 0.05, 0.0, bottom + 0.72), (0.05, 0.05, 0.75))  # fork
        add_box(parts["body"], (L / 2.0 - r - 0.1, 0.0, bottom + 1.08), (0.05, 0.55, 0.04))  # handlebar
        add_box(parts["body"], (-0.25, 0.0, seat_z), (0.24, 0.14, 0.05))  # saddle
    # the rider: legs down to the pedals or pegs, torso leaning to the bars, arms, head
    hip_x = -0.25 if not motor else -0.3
    for side in (-1, 1):
        add_box(parts["rider"], (hip_x + 0.15, side * 0.11, seat_z - 0.3), (0.14, 0.12, 0.55))
    add_box(parts["rider"], (hip_x + 0.1, 0.0, seat_z + 0.3), (0.3, 0.36, 0.55))
    for side in (-1, 1):
        add_box(parts["rider"], (hip_x + 0.35, side * 0.2, seat_z + 0.38), (0.45, 0.08, 0.08))
    add_sphere(parts["skin"], (hip_x + 0.18, 0.0, min(seat_z + 0.7, H / 2.0 - 0.12)), 0.11, subdivisions=1)
    return parts


def bounds(parts: dict[str, MeshData]) -> np.ndarray:
    """(2, 3) lower and upper corners of all of a shape's parts."""
    points = np.concatenate([np.concatenate(p.positions) for p in parts.values() if not p.empty])
    return np.stack([points.min(axis=0), points.max(axis=0)])


@lru_cache(maxsize=16)
def person_shape(height_m: float = 1.75, stride: int = 0) -> dict[str, MeshData]:
    """A person facing +x, feet at the origin: standing (stride 0), or mid-stride with the
    left leg forward (1) or back (-1), the arms swinging against the legs."""
    parts = {name: MeshData() for name in PERSON_PARTS}
    s = height_m / 1.75
    hip, shoulder = 0.92 * s, 1.43 * s
    for side in (-1, 1):
        # the legs touch at the middle, so a person has no see-through gap at hip height
        leg, arm = MeshData(), MeshData()
        add_box(leg, (0.0, side * 0.085 * s, hip / 2.0), (0.17 * s, 0.18 * s, hip))
        add_box(arm, (0.0, side * 0.25 * s, 1.15 * s), (0.12 * s, 0.1 * s, 0.6 * s))
        swing = stride * side * STRIDE_SWING_RAD
        parts["trousers"].extend(transform(leg, _pitch_about(swing, hip)))
        parts["shirt"].extend(transform(arm, _pitch_about(-0.6 * swing, shoulder)))
    add_box(parts["shirt"], (0.0, 0.0, 1.15 * s), (0.24 * s, 0.4 * s, 0.62 * s))
    add_sphere(parts["skin"], (0.0, 0.0, 1.6 * s), 0.12 * s, subdivisions=1, squash=1.15)
    if stride:  # mid-stride the hips are lower: the feet stay on the ground
        lift = float(bounds(parts)[0, 2])
        down = np.eye(4)
        down[2, 3] = -lift
        parts = {name: transform(mesh, down) for name, mesh in parts.items()}
    return parts


STRIDE_SWING_RAD = math.radians(22.0)  # how far a leg swings from upright mid-stride
STRIDE_M = 1.4  # a walker's gait cycle (two steps) covers this far


def _pitch_about(angle_rad: float, z: float) -> np.ndarray:
    """Rotation by `angle_rad` about the y axis through height z (positive: the lower end forward)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    m = np.eye(4)
    m[:3, :3] = [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]]
    m[:3, 3] = m[:3, :3] @ np.array([0.0, 0.0, -z]) + np.array([0.0, 0.0, z])
    return m


def stride_of(person_id: str, speed_mps: float, time_s: float) -> int:
    """Which of person_shape's strides a walker shows at `time_s`: 0 standing, else the
    sign of its gait phase (set by how far it walked, offset by its id)."""
    if speed_mps < 0.2:
        return 0
    phase = (time_s * speed_mps / STRIDE_M + (stable_hash(person_id) % 1000) / 1000.0) % 1.0
    return int(round(math.sin(2.0 * math.pi * phase)))


def pose_matrix(x: float, y: float, z: float, yaw_rad: float) -> np.ndarray:
    """4x4 world-from-actor transform: translate to (x, y, z), turn by yaw about z."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = [x, y, z]
    return m
