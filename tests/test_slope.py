"""sdf.slope: lipschitz(node) bounds |f(p) − f(q)| / |p − q| for pairs of points inside the node's
bounds grown by 10 %, for every node type."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trees
from hypothesis import assume, given, note
from hypothesis import strategies as st

import sdf
from sdf.eval.bounds import bounds
from sdf.eval.slope import lipschitz

PROPERTY = trees.property_settings(80)
LATTICE_BOX = (np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]))


def _pairs(box, seed: int, count: int = 4000):
    """Pairs of points in ``box`` grown by 10 %: half at small separations (local slope), half
    far apart."""
    lo, hi = box
    grow = 0.1 * (hi - lo) / 2
    lo, hi = lo - grow, hi + grow
    rng = np.random.default_rng(seed)
    p = rng.uniform(lo, hi, (count, 3))
    step = rng.normal(0, 1, (count // 2, 3)) * 10.0 ** rng.uniform(-4, -1, (count // 2, 1))
    q = np.concatenate([np.clip(p[: count // 2] + step, lo, hi), rng.uniform(lo, hi, (count - count // 2, 3))])
    return p, q


def assert_slope_bound(node, box, seed=0, count=4000):
    slope = lipschitz(node)
    assert slope > 0
    if math.isinf(slope):
        return
    p, q = _pairs(box, seed, count)
    ratio = np.abs(node(p) - node(q)) / np.maximum(np.linalg.norm(p - q, axis=1), 1e-300)
    worst = int(np.argmax(ratio))
    assert ratio[worst] <= slope * (1 + 1e-6) + 1e-9, (
        f"slope {ratio[worst]:.6g} > bound {slope:.6g} between {p[worst]} and {q[worst]}")


# Twist, bend and taper measure their stretch over their own bounds with a margin, so they are
# drawn at the root only (see the xfail below); repeats hold children centred in their cell.
TREES = trees.bounded_trees(max_leaves=4, warps=False, any_repeat=False)
WARPS = st.sampled_from([("twist", -150, 150), ("bend", -80, 80), ("taper", -0.7, 0.7)])


@PROPERTY
@given(TREES, st.integers(0, 2**16))
def test_slope_bound_holds_over_random_trees(scene, seed):
    note(json.dumps(scene))
    node = sdf.load(scene)
    box = bounds(node)
    assume(box is not None and np.all(box[1] > box[0]))
    assert_slope_bound(node, box, seed)


@PROPERTY
@given(TREES, WARPS, st.floats(0, 1), st.integers(0, 2**16))
def test_slope_bound_of_warps_over_random_children(child, warp, fraction, seed):
    kind, low, high = warp
    scene = {"type": kind, "rate": low + (high - low) * fraction, "child": child}
    note(json.dumps(scene))
    node = sdf.load(scene)
    box = bounds(node)
    assume(box is not None and np.all(box[1] > box[0]))
    assert_slope_bound(node, box, seed)


@pytest.mark.xfail(strict=True, reason="known limitation: a warp's stretch is measured over its own "
                   "bounds + 25 %; a parent whose bounds are larger (here a bend, whose box covers "
                   "every bend angle) samples the inner taper where its map stretches more")
def test_nested_warps_keep_their_slope_bound():
    scene = {"type": "bend", "rate": 0, "child": {"type": "taper", "rate": 0.5, "child": SPHERE_1}}
    node = sdf.load(scene)
    assert_slope_bound(node, bounds(node), 0, count=20_000)


@pytest.mark.xfail(strict=True, reason="known limitation: repeat evaluates the copies near a point's "
                   "own cell, so for a child that is not symmetric in its cell the field jumps at cell "
                   "faces (away from the surface, which stays exact)")
def test_repeat_of_an_off_centre_child_is_continuous():
    scene = {"type": "repeat", "spacing": [1, 1, 1], "count": [3, 1, 1],
             "child": {"type": "sphere", "radius": 0.2, "center": [0.25, 0, 0]}}
    node = sdf.load(scene)
    assert_slope_bound(node, bounds(node), 0, count=20_000)


SPHERE = {"type": "sphere", "radius": 0.6}
SPHERE_1 = {"type": "sphere", "radius": 1}
BAR = {"type": "box", "size": [0.5, 0.7, 2.0], "center": [0.2, 0, 0.3], "rounding": 0.05}
SCENES = {
    "superellipsoid convex": {"type": "superellipsoid", "radii": [1, 0.6, 0.4], "exponents": [0.3, 1.7]},
    "superellipsoid octahedron": {"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [2, 2]},
    "ellipsoid": {"type": "ellipsoid", "radii": [1.5, 0.5, 0.2]},
    "non-uniform scale": {"type": "transform", "scale": [3, 0.5, 1], "child": BAR},
    "non-uniform scale rotated": {"type": "transform", "scale": [0.2, 1, 2.5],
                                  "rotate": {"euler": [30, 40, 50]}, "child": BAR},
    "twist": {"type": "twist", "rate": 120, "child": BAR},
    "twist of offset box": {"type": "twist", "rate": -200, "child": {"type": "box", "size": [0.3, 0.3, 1],
                                                                     "center": [1, 0.5, 0]}},
    "bend": {"type": "bend", "rate": 60, "child": {"type": "capsule", "a": [-1.5, 0, 0], "b": [1.5, 0, 0],
                                                    "radius": 0.2}},
    "bend of lifted box": {"type": "bend", "rate": -90, "child": {**BAR, "center": [0, 0, 1]}},
    "taper": {"type": "taper", "rate": 0.4, "child": BAR},
    "taper to a point": {"type": "taper", "rate": -0.9, "child": {"type": "cylinder", "radius": 0.5,
                                                                  "height": 2.4}},
    "blend of skeletons": {"type": "blend", "children": [
        {"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 0.4, "kernel": "blinn"},
        {"type": "skeleton", "shape": "catmull_rom", "points": [[0, 0, 0], [1, 0.5, 0], [1, 1, 1]],
         "radius": [0.1, 0.3, 0.2], "kernel": "metaball"},
        {"type": "skeleton", "shape": "segment", "points": [[0, 0, 0], [0, 0, 1]], "radius": 0.2,
         "kernel": "soft_object", "weight": -0.6}]},
    "blend with a box": {"type": "blend", "reach": 0.1, "kernel": "soft_object", "children": [
        BAR, {"type": "skeleton", "shape": "bezier", "points": [[0, 0, 0], [1, 0, 1], [0, 1, 1]],
              "radius": [0.3, 0.1, 0.05]}]},
    "skeleton with varying radii": {"type": "skeleton", "shape": "polyline",
                                    "points": [[0, 0, 0], [2, 0, 0], [2, 1.2, 0], [0, 1.2, 0]],
                                    "radius": [0.1, 0.1, 0.8, 0.8]},
    "smooth union": {"type": "union", "smooth": 0.5, "children": [SPHERE, BAR, {**SPHERE, "center": [0.5, 0, 0]}]},
    "smooth union of many": {"type": "union", "smooth": 1.0, "children": [
        {"type": "sphere", "radius": 0.5, "center": c} for c in
        [[0.6, 0, 0], [-0.6, 0, 0], [0, 0.6, 0], [0, -0.6, 0], [0, 0, 0.6], [0, 0, -0.6], [0.35, 0.35, 0.35],
         [-0.35, -0.35, 0.35]]]},
    "smooth intersection of many": {"type": "intersection", "smooth": 0.8, "children": [
        {"type": "plane", "normal": n, "offset": 0.5} for n in
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1], [-1, -1, 1]]]
        + [{"type": "box", "size": [1.2, 1.2, 1.2]}]},
    "smooth difference": {"type": "difference", "smooth": 0.3, "children": [BAR, SPHERE]},
    "morph": {"type": "morph", "t": 0.3, "children": [BAR, {"type": "twist", "rate": 90, "child": BAR}]},
    "shell of non-uniform scale": {"type": "shell", "thickness": 0.1,
                                   "child": {"type": "transform", "scale": [2, 1, 0.5], "child": SPHERE}},
    "mirror": {"type": "mirror", "axes": ["x", "z"], "child": BAR},
    "repeat with count": {"type": "repeat", "spacing": [1.5, 1.5, 1.5], "count": [3, 2, 1], "child": SPHERE},
    "repeat of overlapping copies": {"type": "repeat", "spacing": [0.8, 1, 1], "count": [4, 1, 1],
                                     "child": SPHERE},
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_slope_bound_holds_for_each_node_type(name):
    node = sdf.load(SCENES[name])
    for seed in range(3):
        assert_slope_bound(node, bounds(node), seed)


@pytest.mark.parametrize("kind", ["gyroid", "schwarz_p", "diamond"])
@pytest.mark.parametrize("thickness, offset", [(0, 0), (0, 0.6), (0.1, -0.3)])
def test_slope_bound_holds_for_lattices(kind, thickness, offset):
    node = sdf.load({"type": kind, "period": 0.7, "thickness": thickness, "offset": offset})
    assert_slope_bound(node, LATTICE_BOX, 1, count=20_000)


def test_infinite_repeat_has_the_slope_of_its_child():
    node = sdf.load({"type": "repeat", "spacing": [1, 1, 1], "child": {**SPHERE, "radius": 0.4}})
    assert lipschitz(node) == 1.0
    assert_slope_bound(node, LATTICE_BOX)


def test_exact_primitives_have_slope_one():
    for scene in (SPHERE, BAR, {"type": "torus", "major_radius": 1, "minor_radius": 0.2},
                  {"type": "plane", "normal": [1, 1, 0]}):
        assert lipschitz(sdf.load(scene)) == 1.0
