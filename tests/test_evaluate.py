"""sdf.evaluate: booleans against min/max, rigid motions against moved points, exact distances
against independent oracles, chunking and precision."""

from __future__ import annotations

import numpy as np
import pytest
import trees
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import sdf
from sdf import nodes as n
from sdf.eval.point import evaluate

PROPERTY = trees.property_settings(60)


def _points(seed: int, count: int = 2000, scale: float = 2.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-scale, scale, (count, 3))


@PROPERTY
@given(st.lists(trees.bounded_trees(max_leaves=2), min_size=2, max_size=4), st.integers(0, 2**16))
def test_union_and_intersection_are_elementwise_min_and_max(children, seed):
    nodes = [sdf.load(c) for c in children]
    p = _points(seed, 500)
    values = np.stack([c(p) for c in nodes])
    assert np.array_equal(n.Union(children=tuple(nodes))(p), values.min(axis=0))
    assert np.array_equal(n.Intersection(children=tuple(nodes))(p), values.max(axis=0))
    difference = n.Difference(children=tuple(nodes))(p)
    assert np.array_equal(difference, np.maximum(values[0], -values[1:].min(axis=0)))
    assert np.array_equal(n.Complement(child=nodes[0])(p), -values[0])


@PROPERTY
@given(trees.bounded_trees(max_leaves=3), trees.vec, st.integers(0, 2**16))
def test_translating_the_node_equals_translating_the_points(scene, shift, seed):
    node = sdf.load(scene)
    moved = sdf.load({"type": "transform", "child": scene, "translate": shift})
    p = _points(seed, 500)
    np.testing.assert_allclose(moved(p + shift), node(p), atol=1e-9)


@PROPERTY
@given(trees.bounded_trees(max_leaves=3), trees.rotation, st.integers(0, 2**16))
def test_rotating_the_node_equals_rotating_the_points(scene, rotate, seed):
    node = sdf.load(scene)
    moved = sdf.load({"type": "transform", "child": scene, "rotate": rotate})
    # An independent oracle for the rotation: scipy, extrinsic x-then-y-then-z for euler.
    if "euler" in rotate:
        matrix = Rotation.from_euler("xyz", rotate["euler"], degrees=True).as_matrix()
    else:
        axis = np.asarray(rotate["axis"]) / np.linalg.norm(rotate["axis"])
        matrix = Rotation.from_rotvec(axis * np.radians(rotate["angle"])).as_matrix()
    p = _points(seed, 500)
    np.testing.assert_allclose(moved(p @ matrix.T), node(p), atol=1e-9)


@PROPERTY
@given(trees.bounded_trees(max_leaves=3), st.floats(0.2, 5.0), st.integers(0, 2**16))
def test_uniform_scale_scales_points_and_distances(scene, factor, seed):
    node = sdf.load(scene)
    scaled = sdf.load({"type": "transform", "child": scene, "scale": factor})
    p = _points(seed, 500)
    np.testing.assert_allclose(scaled(p * factor), node(p) * factor, rtol=1e-9, atol=1e-9)


def test_euler_angles_apply_x_then_y_then_z():
    # x by 90° takes +y to +z; then z by 90° leaves +z alone: a sphere at +y ends at +z.
    scene = {"type": "transform", "rotate": {"euler": [90, 0, 90]},
             "child": {"type": "sphere", "radius": 0.1, "center": [0, 1, 0]}}
    assert sdf.load(scene)([[0, 0, 1]])[0] == pytest.approx(-0.1)


# --- exact distances --------------------------------------------------------------------------


def _gradient(node, p, h):
    return np.stack([(node(p + h * e) - node(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)


@PROPERTY
@given(trees.exact_primitives, st.integers(0, 2**16))
def test_exact_primitives_are_1_lipschitz(scene, seed):
    node = sdf.load(scene)
    rng = np.random.default_rng(seed)
    p = rng.uniform(-2.5, 2.5, (2000, 3))
    q = np.concatenate([p[:1000] + rng.normal(0, 1e-3, (1000, 3)), rng.uniform(-2.5, 2.5, (1000, 3))])
    ratio = np.abs(node(p) - node(q)) / np.linalg.norm(p - q, axis=1)
    assert ratio.max() <= 1 + 1e-9


@PROPERTY
@given(st.one_of(trees.exact_primitives, st.just({"type": "plane", "normal": [1, 2, 3], "offset": 0.5})),
       st.integers(0, 2**16))
def test_exact_primitives_have_unit_gradient_off_the_medial_axis(scene, seed):
    node = sdf.load(scene)
    p = np.random.default_rng(seed).uniform(-2.5, 2.5, (2000, 3))
    g1 = np.linalg.norm(_gradient(node, p, 1e-6), axis=1)
    g2 = np.linalg.norm(_gradient(node, p, 5e-7), axis=1)
    smooth = np.abs(g1 - g2) < 1e-5  # differentiable here: not on (or next to) the medial axis
    assert smooth.mean() > 0.95
    np.testing.assert_allclose(g1[smooth], 1.0, atol=1e-5)


def _profile_distance(rho, z, polygon):
    """Signed distance in the (ρ, z) half-plane to a polygon (closed), by brute force."""
    q = np.stack([rho, z], axis=1)
    best = np.full(len(q), np.inf)
    a, b = polygon, np.roll(polygon, -1, axis=0)
    inside = np.zeros(len(q), bool)
    for pa, pb in zip(a, b):
        ab = pb - pa
        h = np.clip(((q - pa) @ ab) / (ab @ ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(q - pa - h[:, None] * ab, axis=1))
        crosses = (pa[1] > q[:, 1]) != (pb[1] > q[:, 1])
        x = pa[0] + (q[:, 1] - pa[1]) * ab[0] / np.where(ab[1] == 0, 1, ab[1])
        inside ^= crosses & (q[:, 0] < x)
    return np.where(inside, -best, best)


@pytest.mark.parametrize("scene, profile", [
    ({"type": "cone", "radius": 0.8, "height": 1.5, "center": [0.1, -0.2, 0.3]},
     [[-0.8, -0.75], [0.8, -0.75], [0, 0.75]]),
    ({"type": "cylinder", "radius": 0.6, "height": 1.2, "center": [0.1, -0.2, 0.3]},
     [[-0.6, -0.6], [0.6, -0.6], [0.6, 0.6], [-0.6, 0.6]]),
])
def test_solids_of_revolution_match_their_profile_distance(scene, profile):
    node = sdf.load(scene)
    p = _points(1, 5000)
    q = p - np.asarray(scene["center"])
    # Mirror the profile about the axis so the axis is inside it, then measure in the half-plane.
    expected = _profile_distance(np.hypot(q[:, 0], q[:, 1]), q[:, 2], np.asarray(profile, float))
    np.testing.assert_allclose(node(p), expected, atol=1e-12)


def test_capsule_torus_and_rounded_box_match_brute_force():
    p = _points(2, 3000)
    capsule = sdf.load({"type": "capsule", "a": [-0.5, 0.2, 0], "b": [0.7, -0.1, 0.4], "radius": 0.3})
    t = np.linspace(0, 1, 20001)[:, None]
    axis = np.array([-0.5, 0.2, 0]) + t * np.array([1.2, -0.3, 0.4])
    brute = np.min(np.linalg.norm(p[:, None, :] - axis[None, ::20], axis=2), axis=1) - 0.3
    np.testing.assert_allclose(capsule(p), brute, atol=2e-3)
    torus = sdf.load({"type": "torus", "major_radius": 1, "minor_radius": 0.3})
    angle = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle), 0 * angle], axis=1)
    brute = np.min(np.linalg.norm(p[:, None, :] - ring[None], axis=2), axis=1) - 0.3
    np.testing.assert_allclose(torus(p), brute, atol=2e-3)
    # A rounded box is the inner box grown by the rounding radius.
    rounded = sdf.load({"type": "box", "size": [1, 1.4, 0.8], "rounding": 0.2})
    inner = sdf.load({"type": "box", "size": [0.6, 1.0, 0.4]})
    np.testing.assert_allclose(rounded(p), inner(p) - 0.2, atol=1e-12)


def test_plane_uses_the_unit_normal():
    plane = sdf.load({"type": "plane", "normal": [0, 0, 5], "offset": 1})
    np.testing.assert_allclose(plane([[3, 4, 0], [0, 0, 1], [0, 0, 3]]), [-1, 0, 2])
    tiny = sdf.load({"type": "plane", "normal": [0, 0, 1e-200], "offset": 1})  # |n|² underflows
    np.testing.assert_allclose(tiny([[0, 0, 3]]), [2])
    turned = sdf.load({"type": "transform", "rotate": {"axis": [0, 0, 1e-300], "angle": 90},
                       "child": {"type": "sphere", "radius": 0.1, "center": [1, 0, 0]}})
    assert turned([[0, 1, 0]])[0] == pytest.approx(-0.1)


# --- chunking and precision -------------------------------------------------------------------


def test_chunked_evaluation_equals_whole():
    node = sdf.load({"type": "union", "smooth": 0.2, "children": [
        {"type": "sphere", "radius": 1}, {"type": "gyroid", "period": 0.7}]})
    p = _points(3, 10_001)
    np.testing.assert_array_equal(evaluate(node, p, chunk=1000), evaluate(node, p))


def test_float32_is_kept_and_close():
    node = sdf.load({"type": "twist", "rate": 30, "child": {"type": "box", "size": [1, 1, 2]}})
    p = _points(4, 1000)
    f32 = evaluate(node, p.astype(np.float32), dtype=np.float32)
    assert f32.dtype == np.float32
    np.testing.assert_allclose(f32, evaluate(node, p), atol=1e-5)


def test_points_must_be_n_by_3():
    with pytest.raises(ValueError, match="shape"):
        sdf.load({"type": "sphere", "radius": 1})(np.zeros((4, 2)))


def test_operator_sugar_builds_booleans():
    a, b = sdf.load({"type": "sphere", "radius": 1}), sdf.load({"type": "box", "size": [1, 1, 3]})
    p = _points(5, 200)
    np.testing.assert_array_equal((a | b)(p), np.minimum(a(p), b(p)))
    np.testing.assert_array_equal((a & b)(p), np.maximum(a(p), b(p)))
    np.testing.assert_array_equal((a - b)(p), np.maximum(a(p), -b(p)))
    np.testing.assert_array_equal((~a)(p), -a(p))
