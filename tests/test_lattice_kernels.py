"""Lattices on a mesher's grid (sdf.eval.sampling, sdf.eval.lattice_kernels) against numpy's
direct evaluation, to the last bit: every lattice type, sheets and networks, both dtypes, signed
zeros, points off the grid mixed in; their values and gradients at vertices on grid edges; and
whole meshes with and without the kernels."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from jitkit import both_paths

import sdf
from sdf import nodes as n
from sdf.eval import point
from sdf.eval.sampling import grid_axes, sampling
from sdf.jit import ENABLED
from sdf.mesh import mesh
from sdf.nodes.lattices import LATTICE_GRADIENT

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")
LATTICES = [n.Gyroid(period=0.73, thickness=0.07), n.SchwarzP(period=0.5, thickness=0.0, offset=0.2),
            n.Diamond(period=1.1, thickness=0.1, offset=-0.1)]
AXES = [np.linspace(-1.1, 1.1, 97) + 0.013 * k for k in range(3)]
AXES[0][48] = -0.0  # an axis through the origin: −0.0 and 0.0 are different angles' signs


def _grid_points(rng, dtype) -> np.ndarray:
    index = rng.integers(0, 97, (40000, 3))
    p = np.stack([AXES[a][index[:, a]] for a in range(3)], axis=1)
    p[:7, 0] = 0.0  # +0.0, where the axis has −0.0: off the grid, bit for bit
    p[7:300] += rng.normal(0, 1e-3, (293, 3))  # a normal's probes, say
    return p.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("lattice", LATTICES, ids=lambda node: type(node).__name__)
def test_lattice_on_the_axes_equals_numpy(lattice, dtype):
    p = _grid_points(np.random.default_rng(4), dtype)
    want = sdf.evaluate(lattice, p, dtype=dtype)
    with sampling(AXES):
        got = sdf.evaluate(lattice, p, dtype=dtype)
    assert got.dtype == want.dtype == dtype
    np.testing.assert_array_equal(got, want)


def test_the_hint_is_per_thread_and_scoped():
    assert grid_axes() is None
    with sampling(AXES):
        assert grid_axes() is not None
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(1) as pool:
            assert pool.submit(grid_axes).result() is None
    assert grid_axes() is None


def _edge_points(rng) -> np.ndarray:
    """Marching cubes' vertices: two coordinates on their axes, one between two axis values
    (and some points with none, one or three on the axes)."""
    p = _grid_points(rng, np.float64)
    axis = rng.integers(0, 3, len(p))
    rows = np.arange(len(p))
    p[rows, axis] += rng.uniform(0.0, 2.2 / 96, len(p)) * (rng.random(len(p)) < 0.9)
    p[-50:] = rng.uniform(-1.1, 1.1, (50, 3))
    return p


GRADED_THICKNESS = [sdf.load({"type": kind, "period": 0.7, "offset": 0.1, "thickness": {  # 0 outside: networks
    "field": {"type": "sphere", "radius": 1}, "from": [-1, 1], "to": [0.3, 0.0]}}) for kind in ("gyroid", "diamond")]


@pytest.mark.parametrize("lattice", LATTICES + [n.Diamond(period=0.7), n.Gyroid(period=0.6, offset=0.3)]
                         + GRADED_THICKNESS, ids=lambda node: type(node).__name__)
def test_lattice_gradients_on_the_axes_equal_numpy(lattice):
    gradient_module = importlib.import_module("sdf.eval.gradient")
    p = _edge_points(np.random.default_rng(8))
    want = gradient_module.value_gradient(lattice, p)
    with sampling(AXES):
        got = gradient_module.value_gradient(lattice, p)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))
    np.testing.assert_array_equal(got[0], sdf.evaluate(lattice, p))  # the same values as the field's
    if not lattice.graded:
        assert np.all(np.linalg.norm(got[1], axis=1) <= np.sqrt(3) / LATTICE_GRADIENT[type(lattice)] + 1e-9)
    else:
        assert 0.1 < (np.asarray(got[0]) < 0).mean() < 0.9


@pytest.mark.parametrize("method", ["sparse", "dense"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_lattice_meshes_equal_the_numpy_path(method, dtype, monkeypatch):
    scene = sdf.load({"type": "intersection", "children": [
        {"type": "diamond", "period": 0.6, "thickness": 0.08}, {"type": "sphere", "radius": 1.0}]})
    gradient_module = importlib.import_module("sdf.eval.gradient")

    def both():  # the values' kernels and the normals' together
        monkeypatch.setattr(gradient_module, "JIT", point.JIT)
        return mesh(scene, 48, method=method, dtype=dtype)

    results = both_paths(monkeypatch, point, both)
    for name in ("vertices", "faces", "normals"):
        np.testing.assert_array_equal(getattr(results[0], name), getattr(results[1], name))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_graded_thickness_on_the_axes_equals_numpy(dtype):
    graded = sdf.load({"type": "gyroid", "period": 0.8, "thickness": {
        "field": {"type": "sphere", "radius": 1}, "from": [0, -1], "to": [0.1, 0.4]}})
    graded_period = sdf.load({"type": "gyroid", "thickness": 0.05, "period": {
        "field": {"type": "sphere", "radius": 1}, "from": [0, -1], "to": [0.5, 1.0]}})
    p = _grid_points(np.random.default_rng(6), dtype)
    for node in (graded, graded_period):  # the second stays on numpy: its angles vary per point
        want = sdf.evaluate(node, p, dtype=dtype)
        with sampling(AXES):
            got = sdf.evaluate(node, p, dtype=dtype)
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("lattice", [LATTICES[0], n.SchwarzP(period=0.5, thickness=0.06), LATTICES[2],
                                     n.Gyroid(period=0.4, offset=0.1)], ids=lambda node: type(node).__name__)
def test_lattice_groups_sampled_from_their_indices_equal_the_points_path(lattice, monkeypatch):
    """The sparse mesher samples a group whose tree is a lattice straight from its leaves' axis
    indices (leaves._lattice_group): the same mesh, to the last bit, as making its points and
    evaluating them; the lattice's interior leaves, pruned of the sphere, are such a group."""
    leaves = importlib.import_module("sdf.mesh.leaves")
    scene = n.Intersection(children=(lattice, n.Sphere(radius=1.0)))
    calls = []
    group = leaves._lattice_group
    monkeypatch.setattr(leaves, "_lattice_group", lambda *a: calls.append(1) or group(*a))
    direct = mesh(scene, 48, method="sparse")
    assert calls  # the path ran
    monkeypatch.setattr(leaves, "_lattice_alone", lambda tree, dtype: False)
    points = mesh(scene, 48, method="sparse")
    for name in ("vertices", "faces", "normals"):
        np.testing.assert_array_equal(getattr(direct, name), getattr(points, name))
