"""redistance (SPEC 6.1): the Euclidean distance to a child's surface, from the child's mesh.

Its error bound, stated in sdf/mesh/redistance.py, is the child's mesh's: a fraction of a cell of
the resolution. Checked against the exact distance where the child's surface is known (a blob,
whose potential is not a distance, around one point is a sphere), and as a distance: slope 1,
the child's sign away from the surface, sound intervals and bounds, sparse equal to dense.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_sparse import assert_same_mesh, assert_welded

import sdf
from sdf.eval.interval import interval
from sdf.eval.slope import lipschitz

RADIUS = 0.7
BLOB = {"type": "blend", "children": [
    {"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": RADIUS}]}
TWO_BLOBS = {"type": "blend", "children": [
    {"type": "skeleton", "shape": "point", "points": [[-0.45, 0, 0]], "radius": 0.5},
    {"type": "skeleton", "shape": "point", "points": [[0.45, 0.1, 0]], "radius": 0.55}]}


def _redistance(child: dict, resolution: int = 64) -> sdf.Node:
    return sdf.load({"type": "redistance", "resolution": resolution, "child": child})


def _cell(child: dict, resolution: int) -> float:
    lo, hi = sdf.bounds(sdf.load(child))
    return float(np.max(hi - lo)) / resolution


@pytest.mark.parametrize("resolution", [32, 64])
def test_the_distance_to_a_blob_is_within_a_tenth_of_a_cell_of_the_sphere_s(resolution):
    node = _redistance(BLOB, resolution)
    p = np.random.default_rng(3).uniform(-1.4, 1.4, (20_000, 3))
    error = np.abs(node(p) - (np.linalg.norm(p, axis=1) - RADIUS))
    cell = _cell(BLOB, resolution)
    assert error.max() <= 0.1 * cell, f"max error {error.max() / cell:.3f} cells"
    blob = sdf.load(BLOB)(p)
    assert not np.allclose(blob, np.linalg.norm(p, axis=1) - RADIUS, atol=0.05)  # not a distance itself


def test_it_is_a_distance_with_the_child_s_sign():
    node, child = _redistance(TWO_BLOBS, 48), sdf.load(TWO_BLOBS)
    rng = np.random.default_rng(4)
    p, q = rng.uniform(-1.2, 1.2, (2, 20_000, 3))
    f, g = node(p), node(q)
    assert np.all(np.abs(f - g) <= np.linalg.norm(p - q, axis=1) * (1 + 1e-9) + 1e-12)
    assert lipschitz(node) == 1.0
    cell = _cell(TWO_BLOBS, 48)
    away = np.abs(f) > cell  # the mesh's inside is the child's except within its error of the surface
    assert away.mean() > 0.8
    np.testing.assert_array_equal(np.sign(f[away]), np.sign(child(p)[away]))
    gradient = sdf.gradient(node, p[away])
    np.testing.assert_allclose(np.linalg.norm(gradient, axis=1), 1.0, atol=1e-6)


def test_intervals_and_bounds_hold_the_samples():
    node = sdf.load({"type": "shell", "thickness": 0.1, "child": {
        "type": "redistance", "resolution": 40, "child": TWO_BLOBS}})
    rng = np.random.default_rng(5)
    center = rng.uniform(-1.3, 1.3, (300, 3))
    half = rng.uniform(0.0, 0.3, (300, 3))
    lo, hi = interval(node, center, half)
    for c, h, a, b in zip(center, half, lo, hi):
        samples = node(c + h * rng.uniform(-1, 1, (64, 3)))
        assert a <= samples.min() and samples.max() <= b
    for pad in (0.0, 0.2):
        box_lo, box_hi = sdf.bounds(node.child, pad)
        p = rng.uniform(-2.5, 2.5, (50_000, 3))
        inside = node.child(p) <= pad
        assert np.all((p[inside] >= box_lo) & (p[inside] <= box_hi))


def test_sparse_equals_dense_and_the_mesh_is_closed():
    node = sdf.load({"type": "union", "smooth": 0.05, "children": [
        {"type": "redistance", "resolution": 40, "child": TWO_BLOBS},
        {"type": "box", "size": [0.4, 0.4, 1.6], "center": [0, 0, 0]}]})
    dense, sparse = sdf.mesh(node, 32, method="dense"), sdf.mesh(node, 32, method="sparse")
    assert_same_mesh(dense, sparse)
    assert_welded(sparse)
    assert sparse.genus == 0 and sparse.components == 1


def test_a_graded_wall_from_a_redistanced_blend():
    """The use it is for: a wall whose thickness follows the true depth below a blend's surface."""
    depth = {"type": "redistance", "resolution": 40, "child": TWO_BLOBS}
    node = sdf.load({"type": "intersection", "children": [depth, {
        "type": "gyroid", "period": 0.5,
        "thickness": {"field": depth, "from": [0, -0.4], "to": [0.04, 0.16]}}]})
    mesh = sdf.mesh(node, 48)
    assert mesh.is_closed() and 0 < mesh.volume < sdf.mesh(sdf.load(depth), 48).volume


@pytest.mark.parametrize(("scene", "kind"), [
    ({"type": "redistance", "child": {"type": "plane", "normal": [0, 0, 1]}}, "unbounded"),
])
def test_an_unbounded_child_is_refused(scene, kind):
    with pytest.raises(sdf.SceneError) as caught:
        sdf.load(scene)
    assert caught.value.errors[0]["kind"] == kind


@pytest.mark.parametrize("resolution", [4, 2000, 64.5, "64"])
def test_the_resolution_is_checked(resolution):
    with pytest.raises(sdf.SceneError) as caught:
        sdf.load({"type": "redistance", "resolution": resolution, "child": BLOB})
    assert caught.value.errors[0]["pointer"] == "/resolution"
