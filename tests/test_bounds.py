"""sdf.bounds: bounds(node, pad) contains every point where f ≤ pad, over random trees."""

from __future__ import annotations

import numpy as np
import pytest
import trees
from hypothesis import assume, given
from hypothesis import strategies as st

import sdf
from sdf.eval.bounds import bounds

PROPERTY = trees.property_settings(80)
PADS = (0.0, -0.05, 0.1, 0.3)


def _samples(node, seed: int, count: int = 6000) -> np.ndarray:
    """Points over the largest padded box grown by half its size, plus jittered copies of the
    points that lie inside (so thin solids get samples next to their surface)."""
    lo, hi = max((b for b in (bounds(node, pad) for pad in PADS) if b is not None),
                 key=lambda b: float(np.prod(b[1] - b[0])))
    grow = 0.5 * (hi - lo) + 0.1
    rng = np.random.default_rng(seed)
    p = rng.uniform(lo - grow, hi + grow, (count, 3))
    near = p[node(p) <= max(PADS)]
    if len(near):
        jitter = near[rng.integers(0, len(near), count // 2)] + rng.normal(0, 0.05, (count // 2, 3))
        p = np.concatenate([p, jitter])
    return p


def _contains(box, p, tol=1e-9):
    lo, hi = box
    return np.all((p >= lo - tol) & (p <= hi + tol), axis=1)


@PROPERTY
@given(trees.bounded_trees(max_leaves=5), st.integers(0, 2**16))
def test_bounds_contain_every_point_at_or_below_the_pad(scene, seed):
    node = sdf.load(scene)
    assume(bounds(node) is not None)
    p = _samples(node, seed)
    f = node(p)
    for pad in PADS:
        box = bounds(node, pad)
        if box is None:
            continue  # e.g. a blend asked for a level its potential can reach everywhere
        outside = (f <= pad) & ~_contains(box, p)
        assert not outside.any(), (f"pad {pad}: {outside.sum()} points with f ≤ pad outside "
                                   f"{box}, e.g. {p[outside][0]} f={f[outside][0]}")


@pytest.mark.parametrize("scene", [
    {"type": "plane", "normal": [0, 0, 1]},
    {"type": "gyroid", "period": 1},
    {"type": "complement", "child": {"type": "sphere", "radius": 1}},
    {"type": "repeat", "child": {"type": "sphere", "radius": 0.2}, "spacing": [1, 1, 1]},
    {"type": "union", "children": [{"type": "sphere", "radius": 1}, {"type": "plane", "normal": [1, 0, 0]}]},
])
def test_unbounded_nodes_have_no_bounds(scene):
    assert bounds(sdf.load(scene)) is None


@pytest.mark.parametrize("scene", [
    {"type": "intersection", "children": [{"type": "gyroid", "period": 1}, {"type": "sphere", "radius": 1}]},
    {"type": "difference", "children": [{"type": "box", "size": [1, 1, 1]},
                                        {"type": "plane", "normal": [0, 0, 1]}]},
    {"type": "repeat", "child": {"type": "sphere", "radius": 0.2}, "spacing": [1, 1, 1], "count": [2, 1, 3]},
])
def test_bounded_by_intersection_difference_or_count(scene):
    assert bounds(sdf.load(scene)) is not None


def test_tight_bounds_of_simple_primitives():
    lo, hi = bounds(sdf.load({"type": "sphere", "radius": 1, "center": [1, 2, 3]}))
    np.testing.assert_allclose(lo, [0, 1, 2])
    np.testing.assert_allclose(hi, [2, 3, 4])
    lo, hi = bounds(sdf.load({"type": "torus", "major_radius": 1, "minor_radius": 0.25}), 0.1)
    np.testing.assert_allclose(hi, [1.35, 1.35, 0.35])
    lo, hi = bounds(sdf.load({"type": "repeat", "child": {"type": "sphere", "radius": 0.5},
                              "spacing": [2, 2, 2], "count": [2, 1, 3]}))
    np.testing.assert_allclose(hi, [1.5, 0.5, 2.5])
    np.testing.assert_allclose(lo, -hi)
