"""Caps exactly at the bounds (SPEC 3, issue 14): on the planes, outward, nothing past them."""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest
from test_sparse import assert_same_mesh

import sdf

GYROID = {"type": "gyroid", "period": 1}
LO, HI = np.array([-1.0, -0.7, -0.5]), np.array([1.0, 0.7, 0.5])


def _plane_faces(mesh, axis: int, value: float) -> np.ndarray:
    return np.all(mesh.vertices[mesh.faces][:, :, axis] == value, axis=1)


@pytest.mark.parametrize("method", ["dense", "sparse"])
def test_gyroid_caps_lie_on_the_planes_facing_out(method):
    mesh = sdf.mesh(sdf.load(GYROID), 64, bounds={"min": LO.tolist(), "max": HI.tolist()}, method=method)
    assert mesh.is_closed()
    mesh.check_manifold3d()
    assert np.all(mesh.vertices >= LO) and np.all(mesh.vertices <= HI)
    normals = np.cross(*(mesh.vertices[mesh.faces[:, k]] - mesh.vertices[mesh.faces[:, 0]] for k in (1, 2)))
    for axis in range(3):
        for side, value in ((-1, LO[axis]), (1, HI[axis])):
            flat = _plane_faces(mesh, axis, value)
            assert flat.sum() > 500  # the cut faces are on the plane, every one
            assert np.all(np.sign(normals[flat, axis]) == side)  # and wound outward
            on = mesh.vertices[:, axis] == value
            np.testing.assert_allclose(mesh.normals[on, axis], side, atol=1e-9)  # shaded as flat
    # the slab between the caps: no vertex is within a hair of a plane without being on it
    gap = np.minimum(np.abs(mesh.vertices - LO), np.abs(mesh.vertices - HI))
    assert np.all((gap == 0) | (gap > 1e-3 * 2 / 64))


def test_sparse_caps_equal_dense_caps():
    bounds = {"min": LO.tolist(), "max": HI.tolist()}
    dense, sparse = (sdf.mesh(sdf.load(GYROID), 48, bounds=bounds, method=m) for m in ("dense", "sparse"))
    assert_same_mesh(dense, sparse)


def test_tiles_side_by_side_meet_on_their_plane():
    """Two unit tiles and the 2 × 1 × 1 block they make, on the same samples: the tiles touch at
    x = 1 without overlapping, and their volumes add up to the block's but for the chamfer
    marching cubes cuts along each new cap's rim (under 0.5 %; the dual extractor keeps it)."""
    node = sdf.load({"type": "schwarz_p", "period": 0.7, "offset": 0.3})
    left = sdf.mesh(node, 32, bounds={"min": [0, 0, 0], "max": [1, 1, 1]})
    right = sdf.mesh(node, 32, bounds={"min": [1, 0, 0], "max": [2, 1, 1]})
    block = sdf.mesh(node, 64, bounds={"min": [0, 0, 0], "max": [2, 1, 1]})
    assert left.vertices[:, 0].max() == 1.0 == right.vertices[:, 0].min()
    assert 0 < block.volume - (left.volume + right.volume) < 0.005 * block.volume


def test_a_box_larger_than_the_bounds_is_the_bounds_box():
    """Its faces on the six planes; marching cubes chamfers its 12 edges, by at most half a cell
    squared per unit of length (the edges sum to 14 units)."""
    node = sdf.load({"type": "box", "size": [3, 3, 3]})
    mesh = sdf.mesh(node, 16, bounds={"min": [-1, -0.5, -0.25], "max": [1, 0.5, 0.25]})
    assert 1.0 - 0.5 * (2 / 16) ** 2 * 14 <= mesh.volume < 1.0
    np.testing.assert_array_equal(mesh.vertices.min(axis=0), [-1, -0.5, -0.25])
    np.testing.assert_array_equal(mesh.vertices.max(axis=0), [1, 0.5, 0.25])


def test_default_bounds_leave_the_scene_as_it_was():
    """A bounded scene without explicit bounds is not capped (its margin keeps the planes away)."""
    from sdf.mesh.caps import capped
    from sdf.mesh.grid import mesh_bounds

    node = sdf.load({"type": "sphere", "radius": 1})
    assert capped(node, *mesh_bounds(node, 64)) is node


@pytest.mark.parametrize("compiled", [True, False])
def test_on_bounds_leaves_a_mesh_well_inside_alone_and_snaps_any_other(compiled, monkeypatch):
    """A mesh with every vertex beyond the snap's reach is returned as it is (no copy); one
    vertex within reach of a plane, beyond one, or NaN, and every vertex is snapped as before."""
    caps = importlib.import_module("sdf.mesh.caps")
    monkeypatch.setattr(caps, "JIT", compiled and caps.JIT)
    lo, hi, step = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]), 0.1
    tol = caps.SNAP_CELLS * step
    inside = sdf.mesh(sdf.load({"type": "sphere", "radius": 0.5}), 16)
    assert caps.on_bounds(inside, lo, hi, step) is inside
    for bad in (hi[0] - tol / 2, lo[1] + tol / 4, 1.5, np.nan):
        vertices = inside.vertices.copy()
        vertices[3, 1] = bad
        mesh = dataclasses.replace(inside, vertices=vertices)
        snapped = caps.on_bounds(mesh, lo, hi, step)
        assert snapped is not mesh
        np.testing.assert_array_equal(snapped.vertices, caps.snap_to_bounds(vertices.copy(), lo, hi, step))
