"""The compiled skeleton minima (sdf.eval.segment_kernels) against sdf.eval.segments' numpy
loops, to the last bit: values and the segment that attains them, every measure, both dtypes."""

from __future__ import annotations

import numpy as np
import pytest
from jitkit import both_paths

from sdf.eval import segments
from sdf.jit import ENABLED

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")


def _polyline(rng, count: int):
    points = np.cumsum(rng.normal(0, 0.08, (count, 3)), axis=0)
    points[3] = points[2]  # a zero-length segment
    return points, rng.uniform(0.02, 0.12, count)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("measure", ["distance", "field", "ratio"])
def test_indexed_minimum_equals_the_numpy_loop(dtype, measure, monkeypatch):
    rng = np.random.default_rng(11)
    points, radii = _polyline(rng, 90)
    index = segments.SegmentIndex(points, radii, measure, 2.0)
    inner = "squared" if measure == "distance" else measure
    p = np.concatenate([rng.uniform(points.min(0) - 0.3, points.max(0) + 0.3, (30000, 3)),
                        rng.uniform(-9, 9, (200, 3))]).astype(dtype)  # some outside the index's cube
    got, want = both_paths(monkeypatch, segments, lambda: index.minimum(p, inner, which=True), "ENABLED")
    for a, b in zip(got, want):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("measure", ["squared", "field", "ratio"])
def test_full_minimum_equals_the_numpy_loop(dtype, measure, monkeypatch):
    rng = np.random.default_rng(12)
    points, radii = _polyline(rng, 7)
    rows = segments.SegmentTable.of(points, radii).rows(dtype)
    p = rng.uniform(-1, 1, (20000, 3)).astype(dtype)
    p[:100] = p[100:200]
    got, want = both_paths(monkeypatch, segments, lambda: segments.minimum_over_all(rows, p, measure, True),
                           "ENABLED")
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("measure", ["distance", "field", "ratio"])
def test_compiled_index_lists_the_numpy_candidates(measure, monkeypatch):
    """The index built by the compiled refinement (segment_kernels.refine_level, children) has
    the numpy build's grid, candidate count per finest cell, and in the cells of 20,000 random
    points the same candidates in the same order."""
    rng = np.random.default_rng(13)
    points, radii = _polyline(rng, 400)
    probes = rng.uniform(points.min(0) - 0.3, points.max(0) + 0.3, (20000, 3))

    def lists():
        index = segments.SegmentIndex(points, radii, measure, 2.5)
        ids = index.lists_of(probes)
        return (index.grid.shape, index.list_length[index.grid],
                [tuple(index.candidates[index.list_start[i] : index.list_start[i] + index.list_length[i]])
                 for i in ids[ids >= 0]])

    (shape, counts, got), (want_shape, want_counts, want) = both_paths(monkeypatch, segments, lists, "ENABLED")
    assert shape == want_shape and shape[0] > 4  # refined past the root cells
    np.testing.assert_array_equal(counts, want_counts)
    assert got == want and len(got) > 10000
    assert np.percentile(counts, 10) < 20  # the lists near the polyline are pruned


@pytest.mark.parametrize("measure", ["distance", "field", "ratio"])
def test_lists_run_nearest_first_and_stopping_early_loses_nothing(measure):
    """Each cell's candidates run in ascending lower bound, and a point that stops at the first
    bound above its minimum gets what every segment gives: the value and the lowest segment
    attaining it — also at vertices, where a segment, the zero-length one after it and the
    next tie exactly."""
    rng = np.random.default_rng(14)
    points, radii = _polyline(rng, 120)
    index = segments.SegmentIndex(points, radii, measure, 2.0)
    for first, length in zip(index.list_start, index.list_length):
        assert np.all(np.diff(index.lower[first : first + length]) >= 0)
    inner = "squared" if measure == "distance" else measure
    p = np.concatenate([rng.uniform(points.min(0) - 0.2, points.max(0) + 0.2, (40000, 3)),
                        points[1:6] + rng.normal(0, 1e-3, (5, 3)), points[2:3]])
    got = index.minimum(p, inner, which=True)
    want = segments.minimum_over_all(segments.SegmentTable.of(points, radii).rows(np.float64), p, inner, True)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    if measure == "distance":  # the exact vertex: segments 1, 2 (zero length) and 3 tie, 1 wins
        assert want[1][-1] == 1
