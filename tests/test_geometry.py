"""The world's mesh primitives: faces wound the way their normals point, boxes as prisms."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from simdata.world.geometry import MeshData, add_box, add_cylinder, add_flat, add_prism, rect


def _winding_agrees(mesh: MeshData) -> np.ndarray:
    """Per face: does (b - a) x (c - a) point along the normal of its first vertex?"""
    a = mesh.arrays()
    pos, faces = a["positions"].astype(np.float64), a["faces"]
    p0, p1, p2 = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    return np.einsum("ij,ij->i", np.cross(p1 - p0, p2 - p0), a["normals"][faces[:, 0]]) > 0


@pytest.mark.parametrize("clockwise", [False, True])
def test_every_face_of_a_prism_with_a_hole_faces_out(clockwise):
    outer = [(0, 0), (10, 0), (10, 6), (0, 6)]
    hole = [(3, 2), (3, 4), (6, 4), (6, 2)]
    if clockwise:
        outer, hole = outer[::-1], hole[::-1]
    mesh = MeshData()
    add_prism(mesh, Polygon(outer, [hole]), 0.0, 2.5, side_u_m=1, side_v_m=1, top_uv_m=1, bottom=True)
    assert _winding_agrees(mesh).all()
    normals = mesh.arrays()["normals"]
    assert (normals[:, 2] == 1).any() and (normals[:, 2] == -1).any()  # a top and a bottom
    # the hole's walls face into the hole: the normal of a wall at x = 3 points to +x
    pos = mesh.arrays()["positions"]
    wall_x3 = (np.abs(pos[:, 0] - 3) < 1e-6) & (np.abs(normals[:, 0]) > 0.5)
    assert wall_x3.any() and (normals[wall_x3, 0] > 0.99).all()


def test_a_flat_faces_down_when_asked_and_a_cylinder_faces_out():
    mesh = MeshData()
    add_flat(mesh, Polygon([(0, 0), (0, 4), (5, 4)]), 1.0, uv_m=1.0, up=False)  # given clockwise
    add_cylinder(mesh, (2.0, 2.0, 0.0), 0.5, 3.0)
    assert _winding_agrees(mesh).all()


def test_a_box_is_the_prism_of_its_footprint():
    # add_box skips shapely and earcut for all but the thinnest boxes: the same meshes
    rng = np.random.default_rng(0)
    for _ in range(300):
        center = (*rng.uniform(-3000, 3000, 2), rng.uniform(-2, 30))
        size = (*rng.choice([rng.uniform(0.001, 0.06), rng.uniform(0.05, 40)], 2), rng.uniform(0.01, 30))
        yaw = rng.choice([0.0, np.pi / 2, -np.pi, rng.uniform(-7, 7)])
        uv, cell = rng.uniform(0.2, 3), int(rng.integers(64))
        box, prism = MeshData(), MeshData()
        add_box(box, center, size, yaw, uv_m=uv, cell=cell)
        z0 = center[2] - size[2] / 2
        add_prism(
            prism,
            rect(center[:2], size[0], size[1], yaw),
            z0,
            z0 + size[2],
            side_u_m=uv,
            side_v_m=uv,
            top_uv_m=uv,
            side_cell=cell,
            top_cell=cell,
            bottom=True,
        )
        assert box.empty == prism.empty
        if prism.empty:  # too thin to keep an outline
            continue
        got, want = box.arrays(), prism.arrays()
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"{name} of {size} at {yaw}")
        if min(size[:2]) >= 0.05:
            assert _winding_agrees(box).all()
