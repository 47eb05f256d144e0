"""The compiled marching-cubes path (sdf.mesh.*_kernels) against the numpy one, to the last bit:
same vertices, same faces in the same order, same normals, same dtypes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from trees import bounded_trees, property_settings

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.jit import ENABLED
from sdf.mesh import cubes, dense, extract, leaves, sparse
from sdf.mesh.grid import Grid

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba is off (SDF_JIT=0) or not installed")
SCENES = sorted(DEFAULT_SCENES.glob("*.json"))
MODULES = (cubes, dense, extract, leaves, sparse)  # the modules that choose between kernels and numpy


def _numpy(monkeypatch):
    for module in MODULES:
        monkeypatch.setattr(module, "ENABLED", False)


def _compiled(monkeypatch):
    for module in MODULES:
        monkeypatch.setattr(module, "ENABLED", True)


def _both(monkeypatch, make):
    """``make()`` on the numpy path, then on the compiled one."""
    _numpy(monkeypatch)
    reference = make()
    _compiled(monkeypatch)
    return reference, make()


def assert_identical(a, b) -> None:
    """Arrays (or tuples of them, or objects with mesh arrays) equal in shape, dtype and bits."""
    if hasattr(a, "faces"):
        a, b = (a.vertices, a.faces, a.normals), (b.vertices, b.faces, b.normals)
    if isinstance(a, tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_identical(x, y)
        return
    assert a.shape == b.shape and a.dtype == b.dtype, (a.shape, b.shape, a.dtype, b.dtype)
    assert np.array_equal(a.view(np.uint8), b.view(np.uint8)) if a.size else True


def _volume(seed: int, shape, kind: str, dtype) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "signs":  # every case and subcase, values away from zero
        values = rng.choice([-1.0, 1.0], size=shape) * rng.uniform(0.5, 1.5, size=shape)
    elif kind == "ties":  # exact zeros, equal magnitudes: the tests' epsilon branches
        values = rng.choice([-1.0, 0.0, 1.0], size=shape)
    else:
        values = rng.normal(size=shape)
    return values.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("kind", ["signs", "ties", "normal"])
@pytest.mark.parametrize("seed", range(3))
def test_triangulate_kernel_equals_numpy(kind, seed, dtype):
    values = _volume(seed, (21, 19, 17), kind, dtype)
    cells = np.stack(np.meshgrid(*[np.arange(s - 1) for s in values.shape], indexing="ij"), -1).reshape(-1, 3)
    corners = values[tuple((cells[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    index = cubes.cube_index(corners)
    reference = cubes.triangulate_numpy(corners, index)
    compiled = cubes.triangulate(corners, index)
    assert_identical(tuple(np.ascontiguousarray(x) for x in reference), compiled)
    assert len(np.unique(cubes.CASE_OF[index])) == 15 or kind != "signs"


@pytest.mark.parametrize("kind", ["signs", "ties", "normal"])
@pytest.mark.parametrize("shape", [(300, 5, 5, 5), (3, 6, 5, 4), (7, 3, 4, 6), (2, 2, 2, 2), (2, 9, 8, 7),
                                   (1, 4, 3, 66)])
def test_crossing_cells_kernel_equals_each_cells_own_index(shape, kind):
    """Both kernels (row masks for short rows, corner by corner otherwise) against every cell's
    own eight corners, in (block, i, j, k) order."""
    from sdf.mesh import extract_kernels

    values = _volume(sum(shape), shape, kind, np.float64)
    base, index, step = extract_kernels.crossing_cells(values.reshape(-1), *shape)
    ranges = [np.arange(shape[0])] + [np.arange(s - 1) for s in shape[1:]]
    cells = np.stack(np.meshgrid(*ranges, indexing="ij"), -1).reshape(-1, 4)
    corners = values[(cells[:, None, 0],) + tuple((cells[:, None, 1:] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    code = cubes.cube_index(corners)
    crossing = (code != 0) & (code != 255)
    flat_base = np.ravel_multi_index(tuple(cells[crossing].T), shape)
    assert_identical(flat_base.astype(np.int64), base)
    assert_identical(code[crossing].astype(np.uint8), index)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("shape", [(1, 9, 8, 7), (6, 5, 5, 5), (1, 66, 3, 65), (2, 2, 2, 2)])
def test_extract_blocks_kernel_equals_numpy(monkeypatch, shape, dtype):
    values = _volume(sum(shape), shape, "signs", dtype)
    origins = np.random.default_rng(1).integers(0, 9, size=(shape[0], 3))
    grid = Grid(origin=(0.5, -1.0, 2.0), step=0.125, samples=(80, 90, 100))
    reference, compiled = _both(monkeypatch, lambda: extract.extract_blocks(values, origins, grid, grid.axes()))
    for name in ("keys", "positions", "faces", "samples"):
        assert_identical(getattr(reference[0], name), getattr(compiled[0], name))
    assert_identical(reference[1], compiled[1])
    low, high = np.array([0, 7, 3]), np.array([8, 70, 30])
    _numpy(monkeypatch)
    seam = extract.on_faces(reference[0], low, high, grid)
    _compiled(monkeypatch)
    assert_identical(seam, extract.on_faces(compiled[0], low, high, grid))


@pytest.mark.parametrize("leaves_a_side", [2, 4])
def test_shared_masks_kernel_equals_numpy(monkeypatch, leaves_a_side):
    rng = np.random.default_rng(leaves_a_side)
    starts = rng.integers(0, 30, size=(500, 3)) * leaves.LEAF_CELLS
    mask = rng.random((17, 500)) < 0.2
    reference, compiled = _both(monkeypatch, lambda: sparse._shared_masks(mask, starts, leaves_a_side))
    assert_identical(reference, compiled)


@pytest.mark.parametrize("probes", [True, False])
def test_block_bookkeeping_kernels_equal_numpy(monkeypatch, probes):
    rng = np.random.default_rng(int(probes))
    grid = Grid(origin=(-1.1, 0.3, -0.7), step=0.0171, samples=(130, 97, 64))
    starts = rng.integers(0, 33, size=(700, 3)) * leaves.LEAF_CELLS
    limit = np.asarray(grid.padded_shape) - 1
    group = rng.integers(0, 5, size=3000)

    def run():
        order = sparse.kernels.by_group(group, 5) if sparse.ENABLED else None
        return sparse._box_of(starts, 8, grid, probes) + (sparse._children(starts, 4, limit),), order

    (reference, _), (compiled, (order, cut)) = _both(monkeypatch, run)
    assert_identical(reference, compiled)
    stable = np.argsort(group, kind="stable")
    assert_identical(stable, order)
    assert_identical(np.searchsorted(group[stable], np.arange(6)), cut)


def _mesh(node, resolution, bounds=None, method="sparse", dtype=np.float64):
    return lambda: sdf.mesh(node, resolution, bounds, method=method, dtype=dtype)


@pytest.mark.parametrize("method", ["sparse", "dense"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("resolution", [37, 64])
@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_benchmark_meshes_identical(monkeypatch, path, resolution, dtype, method):
    request = json.loads(path.read_text())
    node = sdf.load(request["scene"])
    stats = []

    def make():
        stats.append(sparse.SparseStats())
        return sdf.mesh(node, resolution, request["bounds"], method=method, dtype=dtype, stats=stats[-1])

    assert_identical(*_both(monkeypatch, make))
    assert stats[0] == stats[1]  # the same boxes, leaves and samples


@pytest.mark.parametrize("name, resolution", [("THIN_CHAIN", 64), ("FINE_GYROID", 24), ("FINE_GYROID", 41)])
@pytest.mark.parametrize("method", ["sparse", "dense"])
def test_cell_interior_vertices_identical(monkeypatch, name, resolution, method):
    import test_examples

    node = sdf.load(getattr(test_examples, name))
    assert_identical(*_both(monkeypatch, _mesh(node, resolution, method=method)))


@settings(property_settings(25), derandomize=True)
@given(bounded_trees(max_leaves=5))
def test_random_trees_identical(scene):
    node = sdf.load(scene)
    with pytest.MonkeyPatch.context() as monkeypatch:
        for resolution in (13, 24):
            assert_identical(*_both(monkeypatch, _mesh(node, resolution)))


SCRIPT = """
import json, sys, numpy as np, sdf
request = json.loads(open(sys.argv[1]).read())
mesh = sdf.mesh(sdf.load(request["scene"]), 48, request["bounds"])
np.savez(sys.argv[2], vertices=mesh.vertices, faces=mesh.faces, normals=mesh.normals)
"""


def test_sdf_jit_0_runs_the_numpy_reference(tmp_path):
    """A process started with SDF_JIT=0 (everything in numpy) meshes exactly as this one."""
    path = DEFAULT_SCENES / "S4_gyroid.json"
    out = tmp_path / "mesh.npz"
    code = "from sdf.mesh import extract; assert not extract.ENABLED\n" + SCRIPT
    subprocess.run([sys.executable, "-c", code, str(path), str(out)], check=True, timeout=300,
                   env={**os.environ, "SDF_JIT": "0"})
    request = json.loads(path.read_text())
    mesh = sdf.mesh(sdf.load(request["scene"]), 48, request["bounds"])
    reference = np.load(out)
    assert_identical((reference["vertices"], reference["faces"], reference["normals"]),
                     (mesh.vertices, mesh.faces, mesh.normals))
