"""The compiled closest-point search (sdf.eval.triangle_kernels) against its numpy reference, to the
last bit (squared distances, faces, closest points), on grid runs and scattered points, degenerate
faces included; both against brute force and libigl; and the compiled pseudonormal sign against
``_Accel.inside``'s numpy test."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from jitkit import both_paths
from test_triangles import MESHES, brute_distance

from sdf.eval import triangle_kernels as tk
from sdf.eval import triangles
from sdf.jit import ENABLED
from sdf.nodes import TriangleMesh

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")


def _tree(vertices, faces):
    corners = vertices[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return tk.Tree(vertices, faces, ~(np.linalg.norm(cross, axis=1) > 0))


def _with_degenerate_faces():
    """A sphere plus a sliver (three collinear corners), a face with two equal corners and a point."""
    vertices, faces = MESHES["closed"]
    extra = np.array([[1.5, 0, 0], [1.7, 0.1, 0], [1.9, 0.2, 0],
                      [0, 1.5, 0.2], [0.3, 1.6, 0.1], [0, -1.5, 0]])
    n = len(vertices)
    more = np.array([[n, n + 1, n + 2], [n + 3, n + 3, n + 4], [n + 5, n + 5, n + 5]])
    return np.concatenate([vertices, extra]), np.concatenate([faces, more])


SETS = dict(MESHES, degenerate=_with_degenerate_faces())


def _grid_runs(vertices, count_runs, rng):
    """Runs of 4³ neighbouring grid points (the sparse mesher's leaves) around the mesh."""
    step = 0.02
    lo, hi = vertices.min(0) - 0.3, vertices.max(0) + 0.3
    offsets = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3) * step
    corners = rng.uniform(lo, hi, (count_runs, 3))
    return (corners[:, None, :] + offsets[None]).reshape(-1, 3)


def _scattered(vertices, count, rng):
    lo, hi = vertices.min(0) - 1.0, vertices.max(0) + 1.0
    return np.concatenate([rng.uniform(lo, hi, (count, 3)), rng.uniform(-6, 6, (count // 10, 3))])


@pytest.mark.parametrize("name", sorted(SETS))
@pytest.mark.parametrize("most", [tk.MOST, 4])  # lists, and the walk per point
def test_the_search_equals_the_numpy_reference(name, most, monkeypatch):
    vertices, faces = SETS[name]
    tree = _tree(vertices, faces)
    rng = np.random.default_rng(len(name))
    monkeypatch.setattr(tk, "MOST", most)
    for p in (_grid_runs(vertices, 60, rng), _scattered(vertices, 2000, rng), vertices[faces].mean(axis=1)):
        got, want = tk.closest(tree, p, True), tk.closest(tree, p, False)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        assert (got[1] >= 0).all()


@pytest.mark.parametrize("name", sorted(SETS))
def test_distances_match_brute_force_and_the_numpy_bound_changes_nothing(name):
    vertices, faces = SETS[name]
    tree = _tree(vertices, faces)
    rng = np.random.default_rng(7)
    p = np.concatenate([_grid_runs(vertices, 20, rng), _scattered(vertices, 500, rng)])
    squared, face, closest = tk.closest(tree, p, True)
    reference = brute_distance(p, vertices, faces[~tree.degenerate.astype(bool)])
    assert np.all(np.sqrt(squared) <= reference + 1e-12)  # the degenerate faces only add points
    if not tree.degenerate.any():
        np.testing.assert_allclose(np.sqrt(squared), reference, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sqrt(((p - closest) ** 2).sum(1)), np.sqrt(squared), rtol=0, atol=1e-15)
    tight = tk.closest(tree, p, False, upper=lambda q: tk.closest(tree, q, True)[0])  # the answer itself
    loose = tk.closest(tree, p, False, upper=lambda q: ((q - vertices[0]) ** 2).sum(1))  # a vertex's
    for bounded in (tight, loose):
        for a, b in zip(bounded, (squared, face, closest)):
            np.testing.assert_array_equal(a, b)


def test_a_degenerate_face_is_measured_by_its_edges():
    vertices, faces = _with_degenerate_faces()
    tree = _tree(vertices, faces)
    sliver = len(faces) - 3
    p = np.array([[1.7, 0.1, 0.3], [2.5, 0.5, 0.0], [0.1, 1.55, 0.6], [0.0, -1.9, 0.0]])
    squared, face, _ = tk.closest(tree, p, True)
    assert list(face[:2]) == [sliver, sliver] and face[2] == sliver + 1 and face[3] == sliver + 2
    np.testing.assert_allclose(squared[[0, 1, 3]], [0.09, 0.45, 0.16], rtol=1e-12)


def test_the_same_point_gets_the_same_bits_in_any_batch_and_order():
    source = trimesh.creation.icosphere(subdivisions=3)
    vertices, faces = np.asarray(source.vertices), np.asarray(source.faces, dtype=np.int64)
    tree = _tree(vertices, faces)
    rng = np.random.default_rng(5)
    p = np.concatenate([_grid_runs(vertices, 40, rng), _scattered(vertices, 1000, rng)])
    whole = tk.closest(tree, p, True)
    order = rng.permutation(len(p))
    for a, b in zip(tk.closest(tree, p[order], True), whole):
        np.testing.assert_array_equal(a, b[order])
    pieces = [tk.closest(tree, p[i:i + 37], True) for i in range(0, 740, 37)]
    for k in range(3):
        np.testing.assert_array_equal(np.concatenate([piece[k] for piece in pieces]), whole[k][:740])


def test_the_search_agrees_with_libigl():
    import igl

    vertices, faces = MESHES["overlapping"]
    tree = _tree(vertices, faces)
    aabb = igl.AABB()
    aabb.init(vertices, faces)
    p = _scattered(vertices, 3000, np.random.default_rng(9))
    squared, _, _ = tk.closest(tree, p, True)
    theirs, _, _ = aabb.squared_distance(vertices, faces, p)
    np.testing.assert_allclose(np.sqrt(squared), np.sqrt(theirs), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["closed", "overlapping", "nested"])
def test_the_compiled_sign_equals_the_numpy_test(name, monkeypatch):
    """Points near faces, edges and vertices (and on them), where every branch of the test runs."""
    node = TriangleMesh.of(*MESHES[name])
    acc = triangles.accel(node)
    rng = np.random.default_rng(3)
    corners = node.vertices[node.faces]
    on = [corners.mean(axis=1), corners[:, 0], (corners[:, 0] + corners[:, 1]) / 2]  # face, vertex, edge
    p = np.concatenate(on + [q + rng.normal(scale=s, size=q.shape) for q in on for s in (1e-3, 0.05)]
                       + [rng.uniform(-1.5, 1.5, (3000, 3))])
    d, face, closest = acc.query(p)
    run = lambda: sides(acc, p, d, face, closest)  # noqa: E731
    (got, got_ok), (want, want_ok) = both_paths(monkeypatch, triangles, run)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_ok, want_ok)
    assert want_ok.mean() > 0.5 and 0 < want.mean() < 1
    compiled, reference = both_paths(monkeypatch, triangles, lambda: acc.inside(p, d, face, closest))
    np.testing.assert_array_equal(compiled, reference)


def sides(acc, p, d, face, closest):
    """The pseudonormal test's answer and trust, by the path ``triangles.JIT`` picks."""
    if not triangles.JIT:
        return acc._sides(p, d, face, closest)
    result, ok = np.empty(len(p), dtype=bool), np.empty(len(p), dtype=bool)
    tk.pseudonormal_sides(p, d, face, closest, acc.rows, acc.normals, acc.edge_normals, acc.edge_ok,
                          acc.vertex_normals, acc.vertex_ok, acc.f, acc.on_surface, triangles.BARY_TOL,
                          result, ok)
    return result, ok
