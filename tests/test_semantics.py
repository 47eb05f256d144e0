"""The semantics of SPEC §2 that are easy to get subtly wrong, each against an independent oracle:
superellipsoids, skeletons and blends, smooth booleans, warps, repeat, mirror, morph, shell,
offset and lattices."""

from __future__ import annotations

import numpy as np
import pytest
import trees
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.special import comb

import sdf
from sdf import nodes as n
from sdf.eval.curves import CURVE_TOLERANCE
from sdf.eval.point import LATTICE_G_ERROR, lattice_error
from sdf.eval.slope import lipschitz

KERNELS = ["wyvill", "blinn", "metaball", "soft_object"]
PROPERTY = trees.property_settings(60)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _normals(tangents, seed=0):
    """A random unit vector orthogonal to each tangent."""
    r = np.random.default_rng(seed).normal(size=tangents.shape)
    t = _unit(tangents)
    return _unit(r - np.sum(r * t, axis=1, keepdims=True) * t)


# --- superellipsoids --------------------------------------------------------------------------


def _barr_surface(radii, e1, e2, count=2000, seed=0):
    """Barr's parametric surface: η ∈ [−π/2, π/2] (latitude), ω ∈ [−π, π) (longitude)."""
    rng = np.random.default_rng(seed)
    eta, omega = rng.uniform(-np.pi / 2, np.pi / 2, count), rng.uniform(-np.pi, np.pi, count)

    def spow(x, e):
        return np.sign(x) * np.abs(x) ** e

    a, b, c = radii
    return np.stack([a * spow(np.cos(eta), e1) * spow(np.cos(omega), e2),
                     b * spow(np.cos(eta), e1) * spow(np.sin(omega), e2),
                     c * spow(np.sin(eta), e1)], axis=1)


@pytest.mark.parametrize("e1, e2", [(1, 1), (0.3, 1), (1, 0.3), (0.5, 1.7), (2, 2), (3, 0.6), (0.1, 4)])
def test_superellipsoid_contains_barrs_parametric_surface(e1, e2):
    radii, center = (1.2, 0.7, 0.5), np.array([0.3, -0.2, 0.1])
    node = sdf.load({"type": "superellipsoid", "radii": radii, "exponents": [e1, e2],
                     "center": center.tolist()})
    surface = _barr_surface(radii, e1, e2)
    np.testing.assert_allclose(node(surface + center), 0.0, atol=1e-9)
    assert np.all(node(0.9 * surface + center) < 0) and np.all(node(1.1 * surface + center) > 0)


def test_superellipsoid_with_unit_exponents_is_the_ellipsoid():
    radii = [1.2, 0.7, 0.5]
    superellipsoid = sdf.load({"type": "superellipsoid", "radii": radii, "exponents": [1, 1]})
    ellipsoid = sdf.load({"type": "ellipsoid", "radii": radii})
    p = np.random.default_rng(0).uniform(-1.5, 1.5, (5000, 3))
    np.testing.assert_array_equal(np.sign(superellipsoid(p)), np.sign(ellipsoid(p)))
    surface = _unit(np.random.default_rng(1).normal(size=(500, 3))) * radii
    np.testing.assert_allclose(superellipsoid(surface), 0, atol=1e-12)


def test_superellipsoid_exponents_act_on_their_own_axes():
    # e1 (north-south) squares the profile in z; e2 (east-west) squares the cross-section in xy.
    square_xy = sdf.load({"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [1, 0.1]})
    square_xz = sdf.load({"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [0.1, 1]})
    corner_xy, corner_xz = [[0.9, 0.9, 0.0]], [[0.9, 0.0, 0.9]]
    assert square_xy(corner_xy)[0] < 0 < square_xy(corner_xz)[0]
    assert square_xz(corner_xz)[0] < 0 and square_xz(corner_xy)[0] > 0
    box_like = sdf.load({"type": "superellipsoid", "radii": [1, 2, 3], "exponents": [0.05, 0.05]})
    assert box_like([[0.95, 1.9, 2.85]])[0] < 0 < box_like([[1.05, 0, 0]])[0]


# --- skeletons --------------------------------------------------------------------------------


def test_point_and_segment_skeletons_are_exact_distances():
    p = np.random.default_rng(2).uniform(-2, 2, (3000, 3))
    point = sdf.load({"type": "skeleton", "shape": "point", "points": [[0.1, 0.2, 0.3]], "radius": 0.5})
    np.testing.assert_allclose(point(p), np.linalg.norm(p - [0.1, 0.2, 0.3], axis=1) - 0.5, atol=1e-12)
    segment = sdf.load({"type": "skeleton", "shape": "segment", "points": [[0, 0, 0], [1, 1, 0]],
                        "radius": 0.3})
    capsule = sdf.load({"type": "capsule", "a": [0, 0, 0], "b": [1, 1, 0], "radius": 0.3})
    np.testing.assert_allclose(segment(p), capsule(p), atol=1e-12)


def test_polyline_has_no_bulge_at_its_joints():
    r = 0.2
    points = np.array([[0, 0, 0], [1, 0, 0], [1.3, 0.8, 0], [0.5, 1.2, 0.4]])
    node = sdf.load({"type": "skeleton", "shape": "polyline", "points": points.tolist(), "radius": r})
    for i in (1, 2):
        before, after = _unit(points[i - 1] - points[i]), _unit(points[i + 1] - points[i])
        outside = _unit(-(before + after))  # the bisector, away from the angle between the segments
        assert node([points[i] + r * outside])[0] == pytest.approx(0, abs=1e-12)
        # a sphere of radius r caps the joint: every direction on the outer side is at r
        side = _unit(np.cross(before, after))
        for direction in (side, -side, _unit(outside + 0.5 * side)):
            assert node([points[i] + r * direction])[0] == pytest.approx(0, abs=1e-12)
    # the surface along the middle of each segment is at r
    mid = (points[:-1] + points[1:]) / 2
    np.testing.assert_allclose(node(mid + r * _normals(np.diff(points, axis=0))), 0, atol=1e-12)


def _bezier(control, t):
    degree = len(control) - 1
    basis = np.stack([comb(degree, i) * t**i * (1 - t) ** (degree - i) for i in range(degree + 1)], axis=1)
    return basis @ control


def test_bezier_surface_lies_at_radius_from_the_analytic_curve():
    control = np.array([[0, 0, 0], [1, 0, 1], [2, 1, -0.5], [2.5, 1.5, 0.5]])
    r = 0.15
    node = sdf.load({"type": "skeleton", "shape": "bezier", "points": control.tolist(), "radius": r})
    t = np.linspace(0.02, 0.98, 200)
    h = 1e-6
    tangent = _bezier(control, t + h) - _bezier(control, t - h)
    surface = _bezier(control, t) + r * _normals(tangent)
    np.testing.assert_allclose(node(surface), 0, atol=CURVE_TOLERANCE * r)  # the sampled curve's chord error
    # the ends are the first and last control points, capped by spheres
    end = _unit(control[0] - control[1])
    assert node([control[0] + r * end])[0] == pytest.approx(0, abs=1e-9)


def test_catmull_rom_passes_through_its_points_at_radius():
    points = np.array([[0, 0, 0], [1, 0.5, 0], [2, 0, 0.5], [3, 1, 0.5], [3.5, 2, 0]])
    r = 0.2
    node = sdf.load({"type": "skeleton", "shape": "catmull_rom", "points": points.tolist(), "radius": r})
    # a uniform Catmull-Rom spline passes through P_i with tangent (P_{i+1} − P_{i−1}) / 2
    inner = points[1:-1]
    tangents = points[2:] - points[:-2]
    np.testing.assert_allclose(node(inner + r * _normals(tangents)), 0, atol=1e-3 * r)
    # between the points: the analytic span (matrix form) offset along its normal
    for i in range(1, len(points) - 2):
        p0, p1, p2, p3 = points[i - 1 : i + 3]
        t = np.linspace(0.05, 0.95, 19)[:, None]

        def span(t, p0=p0, p1=p1, p2=p2, p3=p3):
            return 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                          + (3 * p1 - p0 - 3 * p2 + p3) * t**3)

        tangent = span(t + 1e-6) - span(t - 1e-6)
        np.testing.assert_allclose(node(span(t) + r * _normals(tangent, i)), 0, atol=CURVE_TOLERANCE * r)


def test_per_point_radii_interpolate_along_the_skeleton():
    node = sdf.load({"type": "skeleton", "shape": "polyline", "points": [[0, 0, 0], [2, 0, 0], [2, 2, 0]],
                     "radius": [0.1, 0.3, 0.2]})
    for x, radius in ((0.5, 0.15), (1.0, 0.2), (1.5, 0.25)):
        assert node([[x, 0, radius]])[0] == pytest.approx(0, abs=1e-12)
    assert node([[2.0, 1.0, 0.25]])[0] == pytest.approx(0, abs=1e-12)
    assert node([[-0.1, 0, 0]])[0] == pytest.approx(0, abs=1e-12)  # the thin end cap


def test_a_thin_segment_never_eats_a_thick_one():
    # A U-shaped polyline, thin along the bottom, thick along the top: a point inside the thick
    # arm but nearer the thin one is inside (each segment keeps its own thickness).
    node = sdf.load({"type": "skeleton", "shape": "polyline",
                     "points": [[0, 0, 0], [2, 0, 0], [2, 1.2, 0], [0, 1.2, 0]], "radius": [0.1, 0.1, 0.8, 0.8]})
    assert node([[0.5, 0.45, 0]])[0] == pytest.approx(-0.05)


@pytest.mark.parametrize("shape, points", [
    ("point", [[0, 0, 0]]), ("segment", [[0, 0, 0], [1, 0, 0]]),
    ("polyline", [[0, 0, 0], [1, 0, 0], [1, 1, 0]]), ("bezier", [[0, 0, 0], [1, 1, 0], [2, 0, 0]]),
    ("catmull_rom", [[0, 0, 0], [1, 1, 0], [2, 0, 0]]),
])
@pytest.mark.parametrize("kernel", KERNELS)
def test_a_skeleton_alone_in_a_blend_keeps_its_surface(shape, points, kernel):
    skeleton = {"type": "skeleton", "shape": shape, "points": points, "radius": 0.3, "kernel": kernel,
                "falloff": 2.5}
    alone, blended = sdf.load(skeleton), sdf.load({"type": "blend", "children": [skeleton], "iso": 0.4})
    p = np.random.default_rng(3).uniform(-1, 2, (3000, 3))
    np.testing.assert_array_equal(np.sign(blended(p)), np.sign(alone(p)))
    near = p[np.abs(alone(p)) < 0.05]
    surface = near - alone(near)[:, None] * sdf.gradient(alone, near)  # project onto the surface
    np.testing.assert_allclose(blended(surface), 0, atol=1e-6)


@pytest.mark.parametrize("kernel", KERNELS)
def test_far_spheres_keep_their_surfaces_and_close_ones_fuse(kernel):
    def blend(gap):
        children = [{"type": "skeleton", "shape": "point", "points": [[x, 0, 0]], "radius": 0.5,
                     "kernel": kernel} for x in (-gap / 2, gap / 2)]
        return sdf.load({"type": "blend", "children": children})

    far = blend(3.0)  # supports (falloff 2 × radius) do not overlap
    directions = _unit(np.random.default_rng(4).normal(size=(200, 3)))
    for centre in ([-1.5, 0, 0], [1.5, 0, 0]):
        np.testing.assert_allclose(far(np.asarray(centre) + 0.5 * directions), 0, atol=1e-12)
    assert far([[0, 0, 0]])[0] > 0
    close = blend(1.1)  # the spheres do not touch (gap 0.1) but their potentials add up
    assert close([[0, 0, 0]])[0] < 0
    alone = sdf.load({"type": "sphere", "radius": 0.5, "center": [0.55, 0, 0]})
    assert alone([[0, 0, 0]])[0] > 0


def test_negative_weight_carves():
    body = {"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 1}
    carver = {"type": "skeleton", "shape": "point", "points": [[0, 0, 1]], "radius": 0.4, "weight": -1}
    plain, carved = sdf.load({"type": "blend", "children": [body]}), sdf.load(
        {"type": "blend", "children": [body, carver]})
    top, bottom = [[0, 0, 0.9]], [[0, 0, -0.9]]
    assert plain(top)[0] < 0 < carved(top)[0]
    assert carved(bottom)[0] < 0 and carved([[0, 0, -1]])[0] == pytest.approx(0, abs=1e-12)  # out of reach
    assert sdf.bounds(carved) is not None


def test_non_skeleton_children_enter_a_blend_with_their_own_surface():
    box = {"type": "box", "size": [1, 0.6, 0.4], "rounding": 0.1}
    blended = sdf.load({"type": "blend", "children": [box], "reach": 0.2})
    alone = sdf.load(box)
    p = np.random.default_rng(5).uniform(-1, 1, (5000, 3))
    np.testing.assert_array_equal(np.sign(blended(p)), np.sign(alone(p)))
    assert blended([[0.5, 0, 0]])[0] == pytest.approx(0, abs=1e-12)


# --- smooth booleans --------------------------------------------------------------------------


@PROPERTY
@given(st.lists(trees.exact_primitives, min_size=2, max_size=5), st.floats(0.01, 1.0),
       st.sampled_from(["union", "intersection", "difference"]), st.integers(0, 2**16))
def test_smooth_booleans_stay_within_k_of_the_sharp_result(children, k, kind, seed):
    sharp = sdf.load({"type": kind, "children": children})
    smooth = sdf.load({"type": kind, "children": children, "smooth": k})
    p = np.random.default_rng(seed).uniform(-2, 2, (3000, 3))
    deviation = smooth(p) - sharp(p)
    assert np.all(np.abs(deviation) <= k + 1e-12)
    if kind == "union":
        assert np.all(deviation <= 1e-12)  # a smooth union only grows the solid
    else:
        assert np.all(deviation >= -1e-12)  # a smooth intersection or difference only shrinks it
    # Two children that differ by more than k: exactly the sharp result.
    pair_sharp = sdf.load({"type": kind, "children": children[:2]})
    pair_smooth = sdf.load({"type": kind, "children": children[:2], "smooth": k})
    a, b = sdf.load(children[0])(p), sdf.load(children[1])(p)
    other = -b if kind == "difference" else b
    apart = np.abs(a - other) > k
    np.testing.assert_array_equal(pair_smooth(p)[apart], pair_sharp(p)[apart])


def test_smooth_union_of_many_children_meeting_at_a_point_stays_within_k():
    spheres = [{"type": "sphere", "radius": 0.5, "center": c}
               for c in _unit(np.random.default_rng(6).normal(size=(12, 3))).tolist()]
    sharp = sdf.load({"type": "union", "children": spheres})
    smooth = sdf.load({"type": "union", "children": spheres, "smooth": 0.8})
    p = np.random.default_rng(7).uniform(-1.5, 1.5, (5000, 3))
    deviation = sharp(p) - smooth(p)
    assert np.all((deviation >= 0) & (deviation <= 0.8))
    assert sharp([[0, 0, 0]])[0] - smooth([[0, 0, 0]])[0] == pytest.approx(0.2)  # k/4 where all meet


# --- transforms and warps ---------------------------------------------------------------------


def test_non_uniform_scale_of_a_sphere_is_the_ellipsoid():
    radii = np.array([2.0, 0.5, 1.0])
    scaled = sdf.load({"type": "transform", "scale": radii.tolist(), "translate": [0.1, 0.2, 0.3],
                       "rotate": {"axis": [1, 1, 0], "angle": 40}, "child": {"type": "sphere", "radius": 1}})
    ellipsoid = sdf.load({"type": "transform", "translate": [0.1, 0.2, 0.3],
                          "rotate": {"axis": [1, 1, 0], "angle": 40},
                          "child": {"type": "ellipsoid", "radii": radii.tolist()}})
    matrix = Rotation.from_rotvec(_unit(np.array([1.0, 1, 0])) * np.radians(40)).as_matrix()
    surface = (_unit(np.random.default_rng(7).normal(size=(500, 3))) * radii) @ matrix.T + [0.1, 0.2, 0.3]
    np.testing.assert_allclose(scaled(surface), 0, atol=1e-12)
    p = np.random.default_rng(8).uniform(-2.5, 2.5, (5000, 3))
    np.testing.assert_array_equal(np.sign(scaled(p)), np.sign(ellipsoid(p)))
    assert lipschitz(scaled) == 1.0  # the field is scaled by min(scale): still 1-Lipschitz


BAR = {"type": "box", "size": [0.6, 0.3, 2.0], "center": [0.2, 0.1, 0.0]}


def _rotations(axis: int, angles: np.ndarray) -> Rotation:
    """One rotation per angle (radians) about the x, y or z axis."""
    vectors = np.zeros((len(angles), 3))
    vectors[:, axis] = angles
    return Rotation.from_rotvec(vectors)


def _box_surface(count=2000, seed=9):
    """Random points on the surface of BAR."""
    rng = np.random.default_rng(seed)
    half, centre = np.array(BAR["size"]) / 2, np.array(BAR["center"])
    p = rng.uniform(-1, 1, (count, 3)) * half
    axis = rng.integers(0, 3, count)
    p[np.arange(count), axis] = np.where(rng.random(count) < 0.5, -1, 1) * half[axis]
    return p + centre


def test_twist_maps_surface_points_by_a_rotation_about_z():
    rate = 70.0
    node = sdf.load({"type": "twist", "rate": rate, "child": BAR})
    q = _box_surface()
    world = _rotations(2, np.radians(rate) * q[:, 2]).apply(q)
    np.testing.assert_allclose(node(world), 0, atol=1e-12)
    assert node([[0.2, 0.1, 0.0]])[0] < 0


def test_bend_maps_surface_points_by_a_rotation_in_the_xz_plane():
    rate = 25.0
    node = sdf.load({"type": "bend", "rate": rate, "child": {**BAR, "size": [2.0, 0.3, 0.4]}})
    child = sdf.load({**BAR, "size": [2.0, 0.3, 0.4]})
    q = _box_surface()
    q = (q - BAR["center"]) * [2.0 / 0.6, 1, 0.2] + BAR["center"]  # the same points on the wider bar
    assert np.allclose(child(q), 0, atol=1e-12)
    # p_child = Ry(rate · x) p: find the world point p of each child point by fixed-point iteration
    world = q.copy()
    for _ in range(60):
        world = _rotations(1, -np.radians(rate) * world[:, 0]).apply(q)
    np.testing.assert_allclose(node(world), 0, atol=1e-9)


def test_taper_scales_the_cross_section_along_z():
    rate = 0.3
    node = sdf.load({"type": "taper", "rate": rate, "child": BAR})
    q = _box_surface()
    s = 1 + rate * q[:, 2]
    world = np.column_stack([q[:, 0] * s, q[:, 1] * s, q[:, 2]])
    np.testing.assert_allclose(node(world), 0, atol=1e-12)


def _twist_map(p, rate):
    return _rotations(2, -np.radians(rate) * p[:, 2]).apply(p)


def _bend_map(p, rate):
    return _rotations(1, np.radians(rate) * p[:, 0]).apply(p)


def _taper_map(p, rate):
    s = 1 + rate * p[:, 2]
    return np.column_stack([p[:, 0] / s, p[:, 1] / s, p[:, 2]])


@pytest.mark.parametrize("kind, rate, mapping", [
    ("twist", 90, _twist_map), ("bend", 40, _bend_map), ("taper", -0.4, _taper_map),
])
def test_warps_are_the_child_at_the_mapped_point_over_their_stretch(kind, rate, mapping):
    node = sdf.load({"type": kind, "rate": rate, "child": BAR})
    assert node.lipschitz >= 1.0
    p = np.random.default_rng(10).uniform(-1.2, 1.2, (1000, 3))
    expected = sdf.load(BAR)(mapping(p, rate)) / node.lipschitz
    np.testing.assert_allclose(node(p), expected, atol=1e-12)


# --- repeat, mirror, morph, shell, offset -----------------------------------------------------


def _copies(node, centres):
    return n.Union(children=tuple(n.Transform(child=node, translate=tuple(c)) for c in centres))


@pytest.mark.parametrize("count", [[3, 2, 1], [2, 2, 2], [1, 4, 1]])
def test_repeat_with_count_makes_exactly_count_copies_centred(count):
    spacing = np.array([1.0, 0.8, 1.2])
    sphere = {"type": "sphere", "radius": 0.3}
    node = sdf.load({"type": "repeat", "child": sphere, "spacing": spacing.tolist(), "count": count})
    grid = [(np.arange(c) - (c - 1) / 2) * s for c, s in zip(count, spacing)]
    centres = np.array(np.meshgrid(*grid, indexing="ij")).reshape(3, -1).T
    np.testing.assert_allclose(node(centres), -0.3)
    p = np.random.default_rng(11).uniform(-3, 3, (20_000, 3))
    np.testing.assert_allclose(node(p), _copies(sdf.load(sphere), centres)(p), atol=1e-12)
    mesh = sdf.mesh(node, resolution=48)
    assert mesh.components == int(np.prod(count))


def test_repeat_with_count_unions_overlapping_copies():
    sphere = {"type": "sphere", "radius": 0.6, "center": [0.1, 0, 0]}
    node = sdf.load({"type": "repeat", "child": sphere, "spacing": [0.8, 1, 1], "count": [4, 1, 1]})
    centres = np.array([[(i - 1.5) * 0.8, 0, 0] for i in range(4)])
    p = np.random.default_rng(12).uniform(-3, 3, (20_000, 3))
    expected = _copies(sdf.load(sphere), centres)(p)
    np.testing.assert_array_equal(np.sign(node(p)), np.sign(expected))
    near = np.abs(expected) < 0.3
    np.testing.assert_allclose(node(p)[near], expected[near], atol=1e-12)
    assert sdf.mesh(node, resolution=48).components == 1


def test_infinite_repeat_is_periodic():
    spacing = np.array([0.7, 1.0, 1.3])
    node = sdf.load({"type": "repeat", "child": {"type": "box", "size": [0.3, 0.5, 0.2]},
                     "spacing": spacing.tolist()})
    p = np.random.default_rng(13).uniform(-3, 3, (5000, 3))
    for shift in ([1, 0, 0], [0, -2, 0], [3, 1, -4]):
        np.testing.assert_allclose(node(p + spacing * shift), node(p), atol=1e-12)
    assert sdf.bounds(node) is None


def test_mirror_reflects_the_positive_side():
    child = {"type": "sphere", "radius": 0.4, "center": [1, 0.5, 0.2]}
    node = sdf.load({"type": "mirror", "axes": ["x", "z"], "child": child})
    sphere = sdf.load(child)
    p = np.random.default_rng(14).uniform(-2, 2, (5000, 3))
    np.testing.assert_array_equal(node(p), sphere(np.abs(p) * [1, 0, 1] + p * [0, 1, 0]))
    for sx in (1, -1):
        for sz in (1, -1):
            assert node([[sx, 0.5, 0.2 * sz]])[0] == pytest.approx(-0.4)
    negative_only = sdf.load({"type": "mirror", "axes": ["y"],
                              "child": {"type": "sphere", "radius": 0.4, "center": [0, -1, 0]}})
    assert negative_only([[0, -1, 0]])[0] > 0  # the negative side is replaced by the reflection


def test_morph_ends_are_the_children():
    a, b = {"type": "box", "size": [1, 1, 1]}, {"type": "sphere", "radius": 0.7, "center": [0.2, 0, 0]}
    p = np.random.default_rng(15).uniform(-1.5, 1.5, (3000, 3))
    np.testing.assert_array_equal(sdf.load({"type": "morph", "children": [a, b], "t": 0})(p), sdf.load(a)(p))
    np.testing.assert_array_equal(sdf.load({"type": "morph", "children": [a, b], "t": 1})(p), sdf.load(b)(p))
    half = sdf.load({"type": "morph", "children": [a, b], "t": 0.5})(p)
    np.testing.assert_allclose(half, (sdf.load(a)(p) + sdf.load(b)(p)) / 2)


def test_shell_is_a_wall_centred_on_the_surface():
    node = sdf.load({"type": "shell", "thickness": 0.2, "child": {"type": "sphere", "radius": 1}})
    np.testing.assert_allclose(node([[0.9, 0, 0], [1.1, 0, 0], [1, 0, 0], [0, 0, 0]]), [0, 0, -0.1, 0.9],
                               atol=1e-15)


def test_offset_grows_and_shrinks():
    sphere = {"type": "sphere", "radius": 1}
    p = np.random.default_rng(16).uniform(-2, 2, (3000, 3))
    for distance in (0.3, -0.4):
        grown = sdf.load({"type": "offset", "distance": distance, "child": sphere})
        np.testing.assert_allclose(grown(p), sdf.load({"type": "sphere", "radius": 1 + distance})(p))


# --- lattices ---------------------------------------------------------------------------------


def _tpms(kind, p, period):
    x, y, z = (2 * np.pi / period * p).T
    if kind == "gyroid":
        return np.sin(x) * np.cos(y) + np.sin(y) * np.cos(z) + np.sin(z) * np.cos(x)
    if kind == "schwarz_p":
        return np.cos(x) + np.cos(y) + np.cos(z)
    return (np.sin(x) * np.sin(y) * np.sin(z) + np.sin(x) * np.cos(y) * np.cos(z)
            + np.cos(x) * np.sin(y) * np.cos(z) + np.cos(x) * np.cos(y) * np.sin(z))


@pytest.mark.parametrize("kind", ["gyroid", "schwarz_p", "diamond"])
def test_lattice_period_offset_and_network(kind):
    period, offset = 0.7, 0.3
    node = sdf.load({"type": kind, "period": period, "offset": offset})
    p = np.random.default_rng(17).uniform(-2, 2, (5000, 3))
    error = lattice_error(node)  # float32 trig (sdf.evaluate.LATTICE_TRIG_ERROR)
    for shift in np.eye(3):
        np.testing.assert_allclose(node(p + period * shift), node(p), atol=2 * error)
    g = _tpms(kind, p, period)
    np.testing.assert_allclose(node(p), (g - offset) * error / LATTICE_G_ERROR[type(node)], atol=error)
    clear = np.abs(g - offset) > LATTICE_G_ERROR[type(node)]
    np.testing.assert_array_equal(np.sign(node(p))[clear], np.sign(g - offset)[clear])  # solid: g < offset


@pytest.mark.parametrize("kind", ["gyroid", "schwarz_p", "diamond"])
def test_lattice_sheet_has_about_the_given_thickness(kind):
    period, thickness = 1.0, 0.1
    network = sdf.load({"type": kind, "period": period})
    sheet = sdf.load({"type": kind, "period": period, "thickness": thickness})
    p = np.random.default_rng(18).uniform(-1, 1, (4000, 3))
    np.testing.assert_allclose(sheet(p), np.abs(network(p)) - thickness / 2)
    # Measure the wall along the gradient through points of the level set g = 0.
    near = p[np.abs(network(p)) < 0.02][:300]
    level = near - network(near)[:, None] * sdf.gradient(network, near)
    normal = _unit(sdf.gradient(network, level))
    steps = np.linspace(-thickness, thickness, 401)
    walls = []
    for point, direction in zip(level, normal):
        inside = sheet(point + steps[:, None] * direction) < 0
        walls.append(inside.sum() * (steps[1] - steps[0]))
    assert np.median(walls) == pytest.approx(thickness, rel=0.25)
