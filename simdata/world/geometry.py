"""Mesh-building primitives for the 3D world: flat polygons, extrusions, boxes and cylinders.

Pure functions over numpy, shapely and trimesh; no OpenGL. Geometry is accumulated as
`MeshData` (positions, normals, two UV sets, faces) so that a whole class of a whole tile
becomes one draw call. UV set 0 repeats across the surface in metres; UV set 1 is the
origin of the texture-atlas cell the surface samples (see ATLAS_GRID).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
import trimesh
from shapely.geometry import LineString, MultiPolygon, Polygon

# All textures live in one atlas of ATLAS_GRID x ATLAS_GRID cells; the renderer's shader
# samples cell_origin + fract(uv0) / ATLAS_GRID.
ATLAS_GRID = 8


def cell_origins(cells: np.ndarray) -> np.ndarray:
    """UV origins (N, 2) of atlas cells (row-major indices, 0 .. ATLAS_GRID**2 - 1)."""
    cells = np.asarray(cells)
    if cells.size and (cells.min() < 0 or cells.max() >= ATLAS_GRID * ATLAS_GRID):
        raise ValueError(
            f"atlas cells must be in [0, {ATLAS_GRID * ATLAS_GRID}), got "
            f"{int(cells.min())}..{int(cells.max())}"
        )
    return np.column_stack([cells % ATLAS_GRID, cells // ATLAS_GRID]).astype(np.float32) / ATLAS_GRID


@dataclass
class MeshData:
    """Triangles with per-vertex normals and UVs, ready for one draw call."""

    positions: list[np.ndarray] = field(default_factory=list)
    normals: list[np.ndarray] = field(default_factory=list)
    uv0: list[np.ndarray] = field(default_factory=list)
    cells: list[np.ndarray] = field(default_factory=list)
    faces: list[np.ndarray] = field(default_factory=list)
    _count: int = 0

    def add(
        self, positions: np.ndarray, faces: np.ndarray, normals: np.ndarray, uv0: np.ndarray, cell: int = 0
    ) -> None:
        """Append vertices (N, 3), faces (M, 3) indexing them, normals (N, 3), uv0 (N, 2)."""
        n = len(positions)
        if n == 0:
            return
        self.positions.append(np.asarray(positions, np.float32))
        self.normals.append(np.asarray(normals, np.float32))
        self.uv0.append(np.asarray(uv0, np.float32))
        self.cells.append(np.full(n, cell, np.int32))
        self.faces.append(np.asarray(faces, np.uint32) + self._count)
        self._count += n

    def extend(self, other: MeshData) -> None:
        """Append all of `other` (its faces index its own vertices, so shift them as a block)."""
        base = self._count
        self.positions.extend(other.positions)
        self.normals.extend(other.normals)
        self.uv0.extend(other.uv0)
        self.cells.extend(other.cells)
        self.faces.extend(f + base for f in other.faces)
        self._count = base + other._count

    @property
    def empty(self) -> bool:
        return self._count == 0

    def arrays(self) -> dict[str, np.ndarray]:
        """Concatenated arrays: positions, normals, uv0 (float32), cells (int32), faces (uint32)."""
        if self.empty:
            raise ValueError("mesh is empty")
        return {
            "positions": np.concatenate(self.positions),
            "normals": np.concatenate(self.normals),
            "uv0": np.concatenate(self.uv0),
            "cells": np.concatenate(self.cells),
            "faces": np.concatenate(self.faces),
        }

    def to_trimesh(self) -> trimesh.Trimesh:
        a = self.arrays()
        return trimesh.Trimesh(a["positions"], a["faces"], vertex_normals=a["normals"], process=False)

    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner."""
        pts = np.concatenate(self.positions)
        return np.stack([pts.min(axis=0), pts.max(axis=0)])


# -- 2D ------------------------------------------------------------------------------------
def strip(shape: np.ndarray, width_m: float) -> Polygon:
    """The area a lane of `width_m` covers along centre line `shape` (N, 2), flat-ended."""
    if len(shape) < 2:
        raise ValueError(f"a strip needs at least 2 points, got {len(shape)}")
    return LineString(shape).buffer(width_m / 2.0, cap_style="flat", join_style="round", quad_segs=4)


def polygons(geom: shapely.Geometry) -> list[Polygon]:
    """The non-empty polygons inside any shapely geometry."""
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return [g for g in geom.geoms if not g.is_empty]
    return [g for part in getattr(geom, "geoms", []) for g in polygons(part)]


def clean(geom: shapely.Geometry, min_area_m2: float = 0.05) -> list[Polygon]:
    """Valid polygons without slivers: made valid, tiny pieces dropped."""
    geom = shapely.make_valid(geom) if not geom.is_valid else geom
    return [p for p in polygons(geom) if p.area >= min_area_m2]


SIMPLIFY_M = 0.01  # outlines lose the points closer than this to the line through their neighbours


def simplified(polygon: Polygon) -> Polygon:
    """`polygon` with nearly collinear points dropped, as every flat surface is triangulated."""
    return polygon.simplify(SIMPLIFY_M, preserve_topology=True)


def triangulate(polygon: Polygon, *, simplify: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Triangles covering `polygon` (holes respected): vertices (N, 2) and faces (M, 3). Its
    vertices are the outline's own (simplified first unless `simplify` is False), so walls
    built on the same outline share the surface's edges."""
    if simplify:
        polygon = simplified(polygon)
    if polygon.is_empty or polygon.area <= 0:
        return np.zeros((0, 2)), np.zeros((0, 3), np.int64)
    vertices, faces = trimesh.creation.triangulate_polygon(polygon, engine="earcut")
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)


# -- 3D ------------------------------------------------------------------------------------
def add_flat(
    mesh: MeshData,
    polygon: Polygon,
    z: float,
    *,
    uv_m: float,
    cell: int = 0,
    up: bool = True,
    simplify: bool = True,
) -> None:
    """A horizontal polygon at height z, facing up (or down), UVs repeating every uv_m metres
    (its outline simplified first unless `simplify` is False: see triangulate)."""
    v2, f = triangulate(polygon, simplify=simplify)
    _add_triangles(mesh, v2, f, z, uv_m=uv_m, cell=cell, up=up)


def _add_triangles(
    mesh: MeshData, v2: np.ndarray, faces: np.ndarray, z: float, *, uv_m: float, cell: int, up: bool
) -> None:
    """Horizontal triangles (vertices v2 (N, 2) at height z), each wound to face up (or down)."""
    if len(faces) == 0:
        return
    a, b, c = v2[faces[:, 0]], v2[faces[:, 1]], v2[faces[:, 2]]
    # the vertical part of (b - a) x (c - a): its sign is the triangle's winding
    turn = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    wrong = turn < 0 if up else turn > 0
    faces = faces.copy()
    faces[wrong] = faces[wrong][:, ::-1]
    pos = np.empty((len(v2), 3))
    pos[:, :2], pos[:, 2] = v2, z
    normals = np.zeros((len(v2), 3))
    normals[:, 2] = 1.0 if up else -1.0
    mesh.add(pos, faces, normals, v2 / uv_m, cell)


def add_walls(
    mesh: MeshData,
    ring: np.ndarray,
    z0: float,
    z1: float,
    *,
    u_m: float,
    v_m: float,
    cell: int = 0,
    outward: bool = True,
) -> None:
    """Vertical quads along a closed ring (N, 2) from z0 to z1; u runs along the ring."""
    ring = np.asarray(ring, np.float64)
    if _closed(ring):
        ring = ring[:-1]
    if len(ring) < 2:
        return
    a, b = ring, np.concatenate([ring[1:], ring[:1]])
    signed_area = 0.5 * np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
    seg = b - a
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = length > 1e-6
    a, b, seg, length = a[keep], b[keep], seg[keep], length[keep]
    # for a counter-clockwise ring the outward normal of a segment (dx, dy) is (dy, -dx)
    sign = 1.0 if (signed_area > 0) == outward else -1.0
    normal2 = sign * np.column_stack([seg[:, 1], -seg[:, 0]]) / length[:, None]
    u_start = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    n = len(a)
    pos = np.empty((n, 4, 3))
    pos[:, 0, :2], pos[:, 1, :2], pos[:, 2, :2], pos[:, 3, :2] = a, b, b, a
    pos[:, :2, 2], pos[:, 2:, 2] = z0, z1
    uv = np.empty((n, 4, 2))
    uv[:, 0, 0] = uv[:, 3, 0] = u_start / u_m
    uv[:, 1, 0] = uv[:, 2, 0] = (u_start + length) / u_m
    uv[:, :2, 1], uv[:, 2:, 1] = z0 / v_m, z1 / v_m
    normals = np.repeat(np.column_stack([normal2, np.zeros(n)])[:, None, :], 4, axis=1)
    # each quad's two triangles (a, b, b up) and (a, b up, a up) turn one way: (b - a) x (up)
    # is (dy, -dx, 0) times z1 - z0, along the normal when sign * (z1 - z0) > 0
    quad = np.array([[0, 1, 2], [0, 2, 3]] if sign * (z1 - z0) >= 0 else [[2, 1, 0], [3, 2, 0]])
    faces = (quad[None, :, :] + 4 * np.arange(n)[:, None, None]).reshape(-1, 3)
    mesh.add(pos.reshape(-1, 3), faces, normals.reshape(-1, 3), uv.reshape(-1, 2), cell)


def _closed(ring: np.ndarray) -> bool:
    """np.allclose(ring[0], ring[-1]) with its tolerances, written out (allclose is slow)."""
    return all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(ring[0], ring[-1]))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """np.cross of (N, 3) arrays: the same numbers, without its cost per call."""
    return np.stack(
        [
            u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
            u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
            u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0],
        ],
        axis=1,
    )


def orient_each(pos: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Faces with their winding turned where needed to face along the first vertex's normal."""
    a, b, c = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    wrong = np.einsum("ij,ij->i", _cross(b - a, c - a), normals[faces[:, 0]]) < 0
    faces = faces.copy()
    faces[wrong] = faces[wrong][:, ::-1]
    return faces


def add_prism(
    mesh: MeshData,
    polygon: Polygon,
    z0: float,
    z1: float,
    *,
    side_u_m: float,
    side_v_m: float,
    top_uv_m: float,
    side_cell: int = 0,
    top_cell: int = 0,
    bottom: bool = False,
) -> None:
    """An extruded polygon: walls (with holes' walls facing inward) and a top, sharing edges."""
    polygon = simplified(polygon)
    add_walls(mesh, np.asarray(polygon.exterior.coords), z0, z1, u_m=side_u_m, v_m=side_v_m, cell=side_cell)
    for hole in polygon.interiors:
        add_walls(
            mesh, np.asarray(hole.coords), z0, z1, u_m=side_u_m, v_m=side_v_m, cell=side_cell, outward=False
        )
    add_flat(mesh, polygon, z1, uv_m=top_uv_m, cell=top_cell, simplify=False)
    if bottom:
        add_flat(mesh, polygon, z0, uv_m=top_uv_m, cell=top_cell, up=False, simplify=False)


def rect(center: tuple[float, float], length_m: float, width_m: float, yaw_rad: float) -> Polygon:
    """A rectangle centred at `center`, `length_m` along heading `yaw_rad`."""
    return Polygon(_rect_corners(center, length_m, width_m, yaw_rad))


def _rect_corners(center, length_m: float, width_m: float, yaw_rad: float) -> np.ndarray:
    """rect's four corners (4, 2), counter-clockwise for a positive length and width."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    hl, hw = length_m / 2.0, width_m / 2.0
    corners = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    rot = np.array([[c, -s], [s, c]])
    return corners @ rot.T + np.asarray(center)


# What add_prism makes of a box's footprint, without shapely and earcut: the outline is the
# four corners closed by the first (simplification drops none unless a side is narrower than
# _BOX_DIRECT_M), and earcut cuts that ring into these two triangles
_BOX_DIRECT_M = 0.05
_RECT_FACES = np.array([[3, 0, 1], [3, 1, 2]])


def add_box(
    mesh: MeshData,
    center: tuple[float, float, float],
    size: tuple[float, float, float],
    yaw_rad: float = 0.0,
    *,
    uv_m: float = 1.0,
    cell: int = 0,
) -> None:
    """An oriented box: size (length along yaw, width, height), centre at its middle."""
    length, width, height = size
    corners = _rect_corners(center[:2], length, width, yaw_rad)
    z0 = center[2] - height / 2.0
    if min(length, width) >= _BOX_DIRECT_M:  # a world has thousands: the same meshes, faster
        ring = np.concatenate([corners, corners[:1]])
        add_walls(mesh, ring, z0, z0 + height, u_m=uv_m, v_m=uv_m, cell=cell)
        _add_triangles(mesh, ring, _RECT_FACES, z0 + height, uv_m=uv_m, cell=cell, up=True)
        _add_triangles(mesh, ring, _RECT_FACES, z0, uv_m=uv_m, cell=cell, up=False)
        return
    add_prism(
        mesh,
        Polygon(corners),
        z0,
        z0 + height,
        side_u_m=uv_m,
        side_v_m=uv_m,
        top_uv_m=uv_m,
        side_cell=cell,
        top_cell=cell,
        bottom=True,
    )


def add_cylinder(
    mesh: MeshData,
    base: tuple[float, float, float],
    radius_m: float,
    height_m: float,
    *,
    sections: int = 8,
    uv_m: float = 1.0,
    cell: int = 0,
    top: bool = True,
) -> None:
    """A vertical cylinder standing on `base` (x, y, z)."""
    angles = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([base[0] + radius_m * np.cos(angles), base[1] + radius_m * np.sin(angles)])
    _smooth_walls(mesh, ring, base[:2], base[2], base[2] + height_m, uv_m, cell)
    if top:
        add_flat(mesh, Polygon(ring), base[2] + height_m, uv_m=uv_m, cell=cell)


def _smooth_walls(
    mesh: MeshData, ring: np.ndarray, centre, z0: float, z1: float, uv_m: float, cell: int
) -> None:
    """Cylinder sides with radial (smooth) normals."""
    n = len(ring)
    normal2 = ring - np.asarray(centre)
    normal2 /= np.linalg.norm(normal2, axis=1, keepdims=True)
    ring_c = np.vstack([ring, ring[:1]])
    nrm_c = np.vstack([normal2, normal2[:1]])
    u = np.arange(n + 1) / n * (2 * np.pi * np.linalg.norm(ring[0] - np.asarray(centre))) / uv_m
    pos = np.vstack(
        [np.column_stack([ring_c, np.full(n + 1, z0)]), np.column_stack([ring_c, np.full(n + 1, z1)])]
    )
    normals = np.vstack([np.column_stack([nrm_c, np.zeros(n + 1)])] * 2)
    uv = np.vstack(
        [np.column_stack([u, np.full(n + 1, z0 / uv_m)]), np.column_stack([u, np.full(n + 1, z1 / uv_m)])]
    )
    i = np.arange(n)
    faces = np.vstack([np.column_stack([i, i + 1, i + n + 2]), np.column_stack([i, i + n + 2, i + n + 1])])
    mesh.add(pos, orient_each(pos, faces, normals), normals, uv, cell)


def add_sphere(
    mesh: MeshData,
    center: tuple[float, float, float],
    radius_m: float,
    *,
    subdivisions: int = 1,
    squash: float = 1.0,
    uv_m: float = 1.0,
    cell: int = 0,
) -> None:
    """An icosphere (tree canopies, heads), optionally squashed vertically."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_m)
    pos = np.asarray(sphere.vertices) * np.array([1.0, 1.0, squash]) + np.asarray(center)
    normals = np.asarray(sphere.vertex_normals)
    uv = np.column_stack([np.arctan2(normals[:, 1], normals[:, 0]) * radius_m, pos[:, 2]]) / uv_m
    mesh.add(pos, np.asarray(sphere.faces), normals, uv, cell)


def transform(mesh: MeshData, matrix: np.ndarray) -> MeshData:
    """A copy of `mesh` moved by a 4x4 rigid transform."""
    out = MeshData()
    rot = matrix[:3, :3]
    for p, f, nrm, uv, c in zip(mesh.positions, mesh.faces, mesh.normals, mesh.uv0, mesh.cells):
        out.positions.append((p @ rot.T + matrix[:3, 3]).astype(np.float32))
        out.normals.append((nrm @ rot.T).astype(np.float32))
        out.uv0.append(uv)
        out.cells.append(c)
        out.faces.append(f)
    out._count = mesh._count
    return out
