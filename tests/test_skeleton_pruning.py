"""Pruning inside skeletons and blends: the segment index gives every segment's minimum bit for
bit, sparse meshes of skeletal scenes equal dense ones, their intervals hold, and the sampled
curves stay within their documented chord error of the analytic curves."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_sparse import (
    _boxes,
    _samples,
    assert_intervals_hold,
    assert_pruned_values_identical,
    assert_sparse_equals_dense,
)
from trees import property_settings, skeletal_trees

import sdf
from sdf.bench.gallery import LARGE
from sdf.eval.bounds import bounds
from sdf.eval.curves import CURVE_TOLERANCE, SAMPLES_PER_SPAN
from sdf.eval.prune import assess, prune
from sdf.eval.segments import SegmentIndex, SegmentTable, minimum_over_all, skeleton_minimum


def _walk(rng, count, step):
    return np.cumsum(rng.normal(size=(count, 3)) * step, axis=0)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("measure", ["squared", "field", "ratio"])
def test_the_index_gives_the_minimum_over_every_segment_bit_for_bit(measure, dtype):
    rng = np.random.default_rng(7)
    line = _walk(rng, 300, 0.05)
    line[40] = line[39]  # a zero-length segment
    radii = 0.03 + 0.05 * rng.random(len(line))
    index = SegmentIndex(line, radii, "distance" if measure == "squared" else measure, 2.0)
    low, high = line.min(axis=0), line.max(axis=0)
    near = line[rng.integers(0, len(line), 20000)] + rng.normal(size=(20000, 3)) * 0.1
    far = rng.uniform(low - 1.0, high + 1.0, (5000, 3))  # some outside the index's cube
    points = np.vstack([near, far]).astype(dtype)
    every = minimum_over_all(SegmentTable.of(line, radii).rows(dtype), points, measure)
    fast = index.minimum(points, measure)
    assert fast.dtype == dtype
    assert np.array_equal(fast, every)
    assert (index.lists_of(points) < 0).any() and (index.lists_of(points) >= 0).any()
    assert index.list_length.mean() < len(line) / 4  # it does prune


def test_constant_radius_minimum_equals_the_direct_one():
    """min √(d²) − r (what a constant radius takes) against min (d − r) segment by segment."""
    rng = np.random.default_rng(3)
    line, points = _walk(rng, 60, 0.1), rng.normal(size=(4000, 3))
    node = sdf.load({"type": "skeleton", "shape": "polyline", "points": line.tolist(), "radius": 0.07})
    rows = SegmentTable.of(node.polyline, node.radii).rows(np.float64)
    for measure in ("field", "ratio"):
        assert np.array_equal(skeleton_minimum(node, points, measure), minimum_over_all(rows, points, measure))


def _bernstein(control, t):
    degree = len(control) - 1
    basis = np.stack([comb(degree, i) * t**i * (1 - t) ** (degree - i) for i in range(degree + 1)], axis=1)
    return basis @ control


def _distance_to_polyline(points, line):
    best = np.full(len(points), np.inf)
    for a, b in zip(line[:-1], line[1:]):
        ba = b - a
        h = np.clip((points - a) @ ba / max(ba @ ba, 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(points - a - h[:, None] * ba, axis=1))
    return best


def test_a_sampled_bezier_stays_within_its_chord_tolerance():
    rng = np.random.default_rng(11)
    control = _walk(rng, 12, 0.4)
    r = 0.1
    node = sdf.load({"type": "skeleton", "shape": "bezier", "points": control.tolist(), "radius": r})
    assert len(node.polyline) - 1 < SAMPLES_PER_SPAN * (len(control) - 1)  # fewer than the old count
    curve = _bernstein(control, np.linspace(0, 1, 20001))  # the analytic curve, independently
    assert _distance_to_polyline(curve, node.polyline).max() <= CURVE_TOLERANCE * r


def test_a_sampled_catmull_rom_stays_within_its_chord_tolerance():
    points = np.array([[0, 0, 0], [1, 0.5, 0], [1.2, 0.5, 0.1], [2, 0, 0.5], [3, 1, 0.5], [4, 1, 0.5]])
    r = 0.4  # every span's sample count below the cap (a capped span may stray further)
    node = sdf.load({"type": "skeleton", "shape": "catmull_rom", "points": points.tolist(), "radius": r})
    ext = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    t = np.linspace(0, 1, 4001)[:, None]
    spans = []
    for i in range(len(points) - 1):  # the matrix form of the uniform Catmull-Rom span
        p = ext[i : i + 4]
        m = 0.5 * np.array([[0, 2, 0, 0], [-1, 0, 1, 0], [2, -5, 4, -1], [-1, 3, -3, 1]])
        spans.append(np.hstack([np.ones_like(t), t, t * t, t**3]) @ m @ p)
    curve = np.vstack(spans)
    assert len(node.polyline) - 1 < SAMPLES_PER_SPAN * (len(points) - 1)  # not at the cap
    assert _distance_to_polyline(curve, node.polyline).max() <= CURVE_TOLERANCE * r
    straight = sdf.load({"type": "skeleton", "shape": "catmull_rom", "radius": r,
                         "points": [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]})
    assert len(straight.polyline) == 4  # a straight span needs no samples between its points


@settings(property_settings(20), derandomize=True)
@given(skeletal_trees(), st.sampled_from([12, 17, 24]))
def test_sparse_equals_dense_on_skeletons_and_blends(scene, resolution):
    node = sdf.load(scene)
    # a shell thicker than a blend's far value (iso × scale) is inside everywhere: truly unbounded
    assume(bounds(node) is not None)
    assert_sparse_equals_dense(node, resolution)


@settings(property_settings(30), derandomize=True)
@given(skeletal_trees(), st.integers(0, 2**31))
def test_intervals_hold_over_skeletons_and_blends(scene, seed):
    node = sdf.load(scene)
    assume(sdf.bounds(node) is not None)  # a blend of carving children only is empty
    rng = np.random.default_rng(seed)
    assert_intervals_hold(node, rng, *_boxes(rng, node, 48))


@settings(property_settings(20), derandomize=True)
@given(skeletal_trees(), st.integers(0, 2**31))
def test_pruned_skeletal_trees_give_identical_values_inside_their_boxes(scene, seed):
    node = sdf.load(scene)
    assume(sdf.bounds(node) is not None)
    assert_pruned_values_identical(node, seed)


@pytest.mark.parametrize("name", sorted(LARGE))
def test_sparse_equals_dense_on_the_large_skeletal_scenes(name):
    assert_sparse_equals_dense(sdf.load(LARGE[name]()), 40)


def test_a_blend_drops_the_children_out_of_reach_of_a_box():
    node = sdf.load(LARGE["segment_blend_60"]())
    lo, hi = sdf.bounds(node)
    rng = np.random.default_rng(5)
    center = rng.uniform(lo, hi, (200, 3))
    half = np.full((200, 3), 0.05)
    _, _, mask = assess(node, center, half)
    assert mask.sum(axis=0).max() < len(node.children) / 4  # each box keeps a few children
    points = _samples(rng, center, half, 8)
    full = node(points.reshape(-1, 3)).reshape(len(center), -1)
    for variant, boxes in prune(node, mask):
        assert np.array_equal(variant(points[boxes].reshape(-1, 3)).reshape(len(boxes), -1), full[boxes])


@pytest.mark.parametrize("radius", [0.08, [0.05, 0.2, 0.1, 0.15, 0.05, 0.1, 0.2, 0.08, 0.1, 0.12]])
@pytest.mark.parametrize("shape", ["polyline", "catmull_rom"])
def test_the_skeleton_gradient_is_that_of_its_field(shape, radius):
    """The analytic gradient (closest segment) against central differences of the field, away
    from the medial kinks where two segments tie (the central differences straddle those)."""
    from sdf.eval.gradient import central_difference, value_gradient

    rng = np.random.default_rng(2)
    line = _walk(rng, 10, 0.3)
    node = sdf.load({"type": "skeleton", "shape": shape, "points": line.tolist(), "radius": radius})
    p = node.polyline[rng.integers(0, len(node.polyline), 3000)] + rng.normal(size=(3000, 3)) * 0.2
    values, grads = value_gradient(node, p)
    assert np.array_equal(values, node(p))
    numeric = central_difference(node, p, 1e-6)
    close = np.linalg.norm(grads - numeric, axis=1) < 1e-4
    assert close.mean() > 0.97, f"{(~close).sum()} of {len(p)} points disagree"


def test_a_scene_loaded_again_finds_its_index_built():
    from sdf.eval import segments

    scene = LARGE["polyline_300"]()
    first, again = sdf.load(scene), sdf.load(scene)
    p = np.random.default_rng(0).normal(size=(100, 3)) * 0.5
    assert np.array_equal(first(p), again(p))
    assert segments._index(first, "distance") is segments._index(again, "distance")
    other = sdf.load(scene | {"radius": 0.06})
    other(p)
    assert segments._index(other, "distance") is not segments._index(first, "distance")
    assert len(segments._INDEXES) <= segments.INDEX_CACHE
