"""The compiled sphere and capsule batches (sdf.eval.batch_kernels) against their numpy
references, to the last bit: row by row, and the fused smooth union over whole scenes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from jitkit import both_paths

import sdf
from sdf import nodes as n
from sdf.eval import batch
from sdf.eval.gradient import value_gradient
from sdf.jit import ENABLED

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")
SCENES = Path(sdf.__file__).parent / "bench" / "scenes"


def _children(rng, count: int):
    spheres = tuple(n.Sphere(radius=float(r), center=tuple(map(float, c)))
                    for r, c in zip(rng.uniform(0.01, 0.5, count), rng.uniform(-1, 1, (count, 3))))
    ends = rng.uniform(-1, 1, (count, 2, 3))
    ends[0, 1] = ends[0, 0]  # a degenerate capsule: a sphere
    capsules = tuple(n.Capsule(a=tuple(map(float, a)), b=tuple(map(float, b)), radius=float(r))
                     for (a, b), r in zip(ends, rng.uniform(0.01, 0.3, count)))
    return spheres, capsules


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rows_equal_the_numpy_reference(dtype):
    rng = np.random.default_rng(7)
    spheres, capsules = _children(rng, 37)
    p = rng.uniform(-1.5, 1.5, (5000, 3)).astype(dtype)
    for compiled, reference, children in ((batch.spheres, batch.spheres_numpy, spheres),
                                          (batch.capsules, batch.capsules_numpy, capsules)):
        got, want = compiled(children, p), reference(children, p)
        assert got.dtype == want.dtype == dtype
        np.testing.assert_array_equal(got, want)


def _scene_values(scene: dict, p: np.ndarray, monkeypatch, compiled: bool, dtype) -> np.ndarray:
    monkeypatch.setattr(batch, "ENABLED", compiled)
    return sdf.evaluate(sdf.load(scene), p, dtype=dtype)


@pytest.mark.parametrize("name", ["S3_blobs", "S5_capsules"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fused_union_equals_the_reference(name, dtype, monkeypatch):
    scene = json.loads((SCENES / f"{name}.json").read_text())["scene"]
    p = np.random.default_rng(3).uniform(-1.2, 1.2, (20000, 3))
    for smooth in (0.0, scene["smooth"], 0.3):
        variant = {**scene, "smooth": smooth}
        got = _scene_values(variant, p, monkeypatch, True, dtype)
        want = _scene_values(variant, p, monkeypatch, False, dtype)
        assert got.dtype == dtype
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name", ["S3_blobs", "S5_capsules"])
def test_fused_union_gradient_equals_the_reference(name, monkeypatch):
    scene = json.loads((SCENES / f"{name}.json").read_text())["scene"]
    rng = np.random.default_rng(5)
    p = rng.uniform(-1.2, 1.2, (20000, 3))
    p[:50] = p[50:100]  # repeated points: ties between equal children are common near joints
    for smooth in (0.0, scene["smooth"]):
        node = sdf.load({**scene, "smooth": smooth})
        results = both_paths(monkeypatch, batch, lambda: value_gradient(node, p, 1e-4), "ENABLED")
        for got, want in zip(*results):
            np.testing.assert_array_equal(got, want)


def test_ties_pick_the_first_child_as_argmin_does(monkeypatch):
    twin = n.Sphere(radius=0.5, center=(0.0, 0.0, 0.0))
    children = (n.Sphere(radius=0.2, center=(3.0, 0.0, 0.0)), twin, twin, twin)
    p = np.array([[0.1, 0.2, 0.3], [3.0, 0.0, 0.1]])
    first, second, low, second_value = batch.smallest_two_indexed(children, p)
    rows = batch.spheres_numpy(children, p)
    np.testing.assert_array_equal(first, np.argmin(rows, axis=0))
    masked = rows.copy()
    masked[first, [0, 1]] = np.inf
    np.testing.assert_array_equal(second, np.argmin(masked, axis=0))
    np.testing.assert_array_equal(low, rows.min(axis=0))
    np.testing.assert_array_equal(second_value, masked.min(axis=0))


@pytest.mark.parametrize("name", ["S3_blobs", "S5_capsules"])
def test_fused_union_assess_equals_the_reference(name, monkeypatch):
    from sdf.eval.prune import assess

    scene = json.loads((SCENES / f"{name}.json").read_text())["scene"]
    rng = np.random.default_rng(8)
    center = rng.uniform(-1.2, 1.2, (3000, 3))
    half = np.repeat(rng.uniform(0.005, 0.2, (3000, 1)), 3, axis=1)
    for smooth in (0.0, scene["smooth"]):
        node = sdf.load({**scene, "smooth": smooth})
        results = both_paths(monkeypatch, batch, lambda: assess(node, center, half), "ENABLED")
        for got, want in zip(*results):
            np.testing.assert_array_equal(got, want)


def test_batched_gradients_equal_the_reference(monkeypatch):
    import importlib

    gradient = importlib.import_module("sdf.eval.gradient")  # the module (sdf.eval.gradient is also a function)

    rng = np.random.default_rng(13)
    spheres, capsules = _children(rng, 23)
    p = rng.uniform(-1.5, 1.5, (6000, 3))
    p[0] = spheres[0].center  # on the medial axis: the zero vector
    p[1] = capsules[1].a
    rows = rng.integers(0, 23, len(p))
    rows[:2] = (0, 1)
    for children in (spheres, capsules):
        results = both_paths(monkeypatch, gradient, lambda: gradient._batched_gradient(children, rows, p))
        np.testing.assert_array_equal(results[0], results[1])
    assert not results[0][1].any()


@pytest.mark.parametrize("smooth", [0.0, 0.15])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_masked_union_equals_each_group_on_its_own(smooth, dtype):
    """One masked pass (each point in its own group's kept children) gives each group's pruned
    tree's own values and gradients (a union, or its one child), bit for bit."""
    from sdf.eval.gradient import gradient
    from sdf.eval.point import evaluate
    from sdf.eval.prune import restrict

    rng = np.random.default_rng(3)
    for children in _children(rng, 12):
        root = n.Union(children=children, smooth=smooth)
        keeps = [rng.random(len(children)) < f for f in (0.2, 0.5, 1.0)] + [np.eye(len(children), dtype=bool)[4]]
        keeps = [k if k.any() else np.eye(len(children), dtype=bool)[0] for k in keeps]
        trees = [restrict(root, k) for k in keeps]
        start = np.concatenate([[0], np.cumsum([k.sum() for k in keeps])]).astype(np.int64)
        members = np.concatenate([np.flatnonzero(k) for k in keeps]).astype(np.int64)
        p = rng.uniform(-1.2, 1.2, (4 * 300, 3))
        group = np.repeat(np.arange(4), 300)
        values = batch.masked_union_values(root, p.astype(dtype), group, start, members)
        grads = batch.masked_union_gradient(root, p, group, start, members)
        for g, tree in enumerate(trees):
            rows = slice(300 * g, 300 * (g + 1))
            assert np.array_equal(values[rows], evaluate(tree, p[rows], dtype=dtype))
            assert np.array_equal(grads[rows], gradient(tree, p[rows]))


def test_union_assess_among_a_parents_children_keeps_the_bounds():
    """Boxes weighed only over the children their parent box kept get the bounds and the mask
    of the boxes weighed over all children."""
    rng = np.random.default_rng(5)
    spheres, _ = _children(rng, 40)
    parent_c, parent_h = rng.uniform(-1, 1, (30, 3)), np.full((30, 3), 0.3)
    _, _, kept = batch.union_assess(spheres, parent_c, parent_h, 0.1, 1e-6)
    offsets = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * 0.15
    center = (parent_c[:, None, :] + offsets[None]).reshape(-1, 3)
    half = np.full_like(center, 0.15)
    among = np.repeat(kept, 8, axis=1)
    full = batch.union_assess(spheres, center, half, 0.1, 1e-6)
    limited = batch.union_assess(spheres, center, half, 0.1, 1e-6, among)
    assert np.array_equal(full[0], limited[0]) and np.array_equal(full[1], limited[1])
    assert np.array_equal(full[2], limited[2])
    assert (~among).any(), "some children were left out"
    grown = batch.union_assess(spheres, center, half, 0.1, 1e-6, grow=0.02)  # the mask for wider boxes
    wider = batch.union_assess(spheres, center, half + 0.02, 0.1, 1e-6)
    assert np.array_equal(grown[0], full[0]) and np.array_equal(grown[1], full[1])
    assert np.array_equal(grown[2], wider[2]) and (grown[2] & ~full[2]).any()
