"""The sparse mesher against the dense one, and the interval bounds and pruning it relies on."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from trees import bounded_trees, property_settings

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.eval.interval import interval
from sdf.eval.prune import assess, prune
from sdf.mesh.grid import make_grid
from sdf.mesh.sparse import SparseStats

BENCH = DEFAULT_SCENES
SCENES = sorted(BENCH.glob("*.json"))


def canonical(mesh: sdf.Mesh):
    """Vertices sorted, faces renumbered, rotated to start at their smallest index, sorted."""
    order = np.lexsort(mesh.vertices.T[::-1])
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[mesh.faces]
    roll = (np.arange(3)[None, :] + np.argmin(faces, axis=1)[:, None]) % 3
    faces = np.take_along_axis(faces, roll, axis=1)
    return mesh.vertices[order], faces[np.lexsort(faces.T[::-1])], mesh.normals[order]


def assert_same_mesh(dense: sdf.Mesh, sparse: sdf.Mesh) -> None:
    for name, a, b in zip(("vertices", "faces", "normals"), canonical(dense), canonical(sparse)):
        assert a.shape == b.shape, f"{name}: dense {a.shape} vs sparse {b.shape}"
        assert np.array_equal(a, b), f"{name} differ: max |Δ| = {np.abs(a - b).max()}"


def assert_welded(mesh: sdf.Mesh) -> None:
    assert len(np.unique(mesh.vertices, axis=0)) == len(mesh.vertices), "duplicate vertices"
    assert mesh.is_closed(), "an edge is not shared by exactly two faces with opposite winding"
    assert mesh.degenerate_faces() == 0


def assert_sparse_equals_dense(node: sdf.Node, resolution: int) -> None:
    """The sparse mesh is the dense one (canonically ordered), and it is welded."""
    dense = sdf.mesh(node, resolution, method="dense")
    sparse = sdf.mesh(node, resolution, method="sparse")
    assert_same_mesh(dense, sparse)
    if len(sparse.faces):
        assert_welded(sparse)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_sparse_equals_dense_on_benchmark_scenes(path, dtype):
    request = json.loads(path.read_text())
    node = sdf.load(request["scene"])
    dense = sdf.mesh(node, 48, request["bounds"], method="dense", dtype=dtype)
    sparse = sdf.mesh(node, 48, request["bounds"], method="sparse", dtype=dtype)
    assert_same_mesh(dense, sparse)
    assert_welded(sparse)


@settings(property_settings(60), derandomize=True)
@given(bounded_trees(max_leaves=5), st.sampled_from([12, 17, 24]))
def test_sparse_equals_dense_on_random_trees(scene, resolution):
    node = sdf.load(scene)
    assert_sparse_equals_dense(node, resolution)


def _boxes(rng: np.random.Generator, node: sdf.Node, count: int):
    """Random boxes around the scene's bounds (or around the origin, where an offset grew a
    blend's surface to everywhere and the scene has none)."""
    found = sdf.bounds(node)
    lo, hi = found if found is not None else (np.full(3, -1.5), np.full(3, 1.5))
    span = hi - lo
    center = rng.uniform(lo - 0.2 * span, hi + 0.2 * span, (count, 3))
    half = rng.uniform(0, 0.25, (count, 1)) * span * rng.uniform(0.2, 1.0, (count, 3))
    return center, half


def assert_intervals_hold(node: sdf.Node, rng, center: np.ndarray, half: np.ndarray) -> None:
    """Values sampled in each box (centre, half-extent) lie within the node's interval there."""
    lo, hi = interval(node, center, half)
    points = _samples(rng, center, half, 24)
    values = node(points.reshape(-1, 3)).reshape(len(center), -1)
    slack = 1e-9 * (1 + np.abs(values))
    assert np.all(values >= lo[:, None] - slack), "a sampled value lies below its interval"
    assert np.all(values <= hi[:, None] + slack), "a sampled value lies above its interval"


def _samples(rng, center, half, per_box: int) -> np.ndarray:
    u = rng.uniform(-1, 1, (len(center), per_box, 3))
    u[:, 0] = np.sign(u[:, 0])  # a corner of each box, where bounds are often tightest
    return center[:, None, :] + u * half[:, None, :]


@settings(property_settings(80), derandomize=True)
@given(bounded_trees(max_leaves=6), st.integers(0, 2**31))
def test_interval_bounds_contain_sampled_values(scene, seed):
    node = sdf.load(scene)
    rng = np.random.default_rng(seed)
    center, half = _boxes(rng, node, 64)
    assert_intervals_hold(node, rng, center, half)


@settings(property_settings(60), derandomize=True)
@given(bounded_trees(max_leaves=6), st.integers(0, 2**31))
def test_pruned_trees_give_identical_values_inside_their_boxes(scene, seed):
    assert_pruned_values_identical(sdf.load(scene), seed)


def assert_pruned_values_identical(node, seed: int) -> None:
    """Each tree ``prune`` makes for random boxes gives exactly the whole tree's values inside them."""
    rng = np.random.default_rng(seed)
    center, half = _boxes(rng, node, 32)
    _, _, mask = assess(node, center, half)
    if mask is None:
        return
    points = _samples(rng, center, half, 16)
    full = node(points.reshape(-1, 3)).reshape(len(center), -1)
    for variant, boxes in prune(node, mask):
        pruned = variant(points[boxes].reshape(-1, 3)).reshape(len(boxes), -1)
        assert np.array_equal(pruned, full[boxes])


def test_pruning_shortens_the_tree_of_many_primitives():
    request = json.loads((BENCH / "S5_capsules.json").read_text())
    stats = SparseStats()
    sdf.mesh(sdf.load(request["scene"]), 256, request["bounds"], stats=stats)
    per_sample = stats.primitive_evaluations / stats.samples
    assert per_sample < 50, f"{per_sample:.1f} capsules per sample of 200: pruning is not working"
    assert stats.primitive_evaluations < 0.05 * stats.dense_primitive_evaluations


def test_progress_reaches_one_and_is_monotone():
    seen = []
    sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), 40, progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0)
    assert all(a <= b for a, b in zip(seen, seen[1:]))


# The script's own peak is its VmHWM, not getrusage's ru_maxrss: Linux carries the high-water mark of
# the mm a process had before exec into ru_maxrss, so a script started by a big pytest process (2.3 GiB
# after the whole suite) would report that process's size.
MEMORY_SCRIPT = """
import re, resource, sys, sdf
from sdf.mesh.sparse import worker_count
mesh = sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), int(sys.argv[1]))
own = int(re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1))
child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(len(mesh.faces), own, child, worker_count())
"""


def test_sphere_at_768_stays_under_1_5_gb():
    """Peak RSS of the process plus, as if all peaked at once, each worker process's peak (an
    upper bound: forked workers share the parent's pages, which both RSS figures count)."""
    out = subprocess.run([sys.executable, "-c", MEMORY_SCRIPT, "768"], check=True,
                         capture_output=True, text=True, timeout=600).stdout.split()
    triangles, own_kib, child_kib, workers = (int(x) for x in out)
    assert triangles > 4_000_000
    peak_kib = own_kib + workers * child_kib
    assert peak_kib < 1.5 * 1024 * 1024, (f"peak RSS {peak_kib / 1024:.0f} MiB: own {own_kib // 1024} MiB, "
                                          f"{workers} workers × {child_kib // 1024} MiB")


@pytest.mark.parametrize("name, resolution", [("THIN_CHAIN", 64), ("FINE_GYROID", 24)])
def test_sparse_equals_dense_with_cell_interior_vertices(name, resolution):
    import test_examples

    node = sdf.load(getattr(test_examples, name))
    sparse = sdf.mesh(node, resolution, method="sparse")
    assert_same_mesh(sdf.mesh(node, resolution, method="dense"), sparse)
    assert_welded(sparse)


def test_a_daemon_meshes_small_grids_in_its_own_thread(monkeypatch):
    from types import SimpleNamespace

    from sdf.mesh import sparse
    from sdf.mesh.grid import Grid
    from sdf.mesh.sparse import INLINE_MAX_SAMPLES, InlineExecutor, default_executor

    node = sdf.load({"type": "sphere", "radius": 1.0})
    small, large = (Grid(origin=(-1.0,) * 3, step=2.0 / r, samples=(r + 1,) * 3) for r in (64, 192))
    assert np.prod(small.padded_shape) < INLINE_MAX_SAMPLES <= np.prod(large.padded_shape)
    monkeypatch.setattr(sparse.multiprocessing, "current_process", lambda: SimpleNamespace(daemon=True))
    assert isinstance(default_executor(small, node), InlineExecutor)
    assert not isinstance(default_executor(large, node), InlineExecutor)
    failing = InlineExecutor().submit(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        failing.result()


def test_a_fused_blend_meshes_on_threads(monkeypatch):
    """A big grid of a blend of many short skeletons runs its blocks on threads (one compiled
    pass a block, GIL released), where other big trees may fork."""
    import threading
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    from sdf.mesh import sparse
    from sdf.mesh.grid import Grid

    monkeypatch.setattr(sparse, "worker_count", lambda: 2)
    grid = Grid(origin=(-1.0,) * 3, step=2.0 / 256, samples=(257,) * 3)
    children = [{"type": "skeleton", "shape": "segment", "points": [[0.1 * i, 0, 0], [0.1 * i, 0.3, 0]],
                 "radius": 0.05, "kernel": "wyvill"} for i in range(8)]
    fused = sparse.flatten(sdf.load({"type": "blend", "children": children}))
    assert sparse.fused_blend(fused)
    pool = sparse.default_executor(grid, fused)
    assert isinstance(pool, ThreadPoolExecutor)
    pool.shutdown()
    for child in children:
        child["kernel"] = "blinn"  # left to numpy: many small calls that hold the GIL
    other = sparse.flatten(sdf.load({"type": "blend", "children": children}))
    assert not sparse.fused_blend(other)
    pool = sparse.default_executor(grid, other)
    forks = "fork" in sparse.multiprocessing.get_all_start_methods() and threading.active_count() == 1
    assert isinstance(pool, ProcessPoolExecutor if forks else ThreadPoolExecutor)
    pool.shutdown()


@pytest.mark.parametrize("color", [None, "#ef476f"])
def test_a_collapsed_root_is_pruned_again_inside_its_child(color):
    """Leaves where a union collapses to its intersection child prune that child in turn — also
    under a coloured root, whose child comes back in the root's colour (a new node, not the
    child itself): deep inside the sphere the gyroid alone is left, in the root's colour, and
    the mesh is the dense one."""
    sparse = importlib.import_module("sdf.mesh.sparse")
    scene = {"type": "union", "children": [
        {"type": "intersection", "children": [{"type": "gyroid", "period": 0.8, "thickness": 0.08},
                                              {"type": "sphere", "radius": 0.95}]},
        {"type": "shell", "thickness": 0.06, "child": {"type": "sphere", "radius": 0.97}}],
        **({"color": color} if color else {})}
    node = sdf.load(scene)
    grid = make_grid(-1.05 * np.ones(3), 1.05 * np.ones(3), 48)
    groups = sparse.find_leaves(node, grid, SparseStats())
    alone = [tree for tree, _ in groups if isinstance(tree, sdf.nodes.Gyroid)]
    assert alone and all(tree.color == node.color for tree in alone)
    assert_same_mesh(sdf.mesh(node, 48, method="dense"), sdf.mesh(node, 48))
