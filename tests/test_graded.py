"""Field-driven parameters (SPEC §6.2): a lattice's period, thickness and offset, a shell's
thickness and an offset's distance given as a map {"field", "from", "to"} of another node's field.

A graded node equals, point by point and bit for bit, the uniform node with that point's
parameters; its interval bounds hold over boxes, its slope bound over its region, its gradient
is the chain rule through the map, sparse meshes equal dense ones, and bad maps are 422s with
pointers. Node-count and depth limits count the nodes inside maps."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trees
from hypothesis import given, note
from hypothesis import strategies as st
from test_sparse import assert_intervals_hold, assert_same_mesh, assert_sparse_equals_dense, assert_welded

import sdf
import sdf.eval.point as EVALUATION
from sdf import nodes as n
from sdf.errors import SceneError
from sdf.eval.gradient import central_difference, value_gradient
from sdf.eval.interval import interval
from sdf.eval.point import parameter
from sdf.eval.slope import lipschitz
from sdf.scene import check_size

LATTICES = ["gyroid", "schwarz_p", "diamond"]
BALL = {"type": "sphere", "radius": 1.0}
PLANE_X = {"type": "plane", "normal": [1, 0, 0]}


def gmap(field, a, b, u, v) -> dict:
    return {"field": field, "from": [a, b], "to": [u, v]}


# --- strategies -------------------------------------------------------------------------------

# Map fields: exact distances (bounded or a plane) and a small boolean, each with its slope.
map_fields = st.one_of(
    st.builds(lambda r, c: {"type": "sphere", "radius": r, "center": c}, st.floats(0.3, 1.2), trees.vec),
    st.builds(lambda nrm, o: {"type": "plane", "normal": nrm, "offset": o},
              trees.vec.filter(lambda v: sum(x * x for x in v) > 0.01), trees.coord),
    st.builds(lambda a, b: {"type": "union", "children": [a, b]}, trees.exact_primitives,
              trees.exact_primitives),
)
ends = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).filter(lambda e: abs(e[0] - e[1]) > 0.05)


def a_map(low: float, high: float):
    """A map of a random field onto [u, v] within [low, high]."""
    value = st.floats(low, high)
    return st.builds(lambda f, e, u, v: gmap(f, *e, u, v), map_fields, ends, value, value)


@st.composite
def graded_lattices(draw):
    """A lattice with one to three of its keys graded (the others plain numbers)."""
    graded = draw(st.sets(st.sampled_from(["period", "thickness", "offset"]), min_size=1))
    ranges = {"period": (0.4, 1.5), "thickness": (0.0, 0.3), "offset": (-0.5, 0.5)}
    keys = {k: draw(a_map(*ranges[k]) if k in graded else st.floats(*ranges[k])) for k in ranges}
    if "thickness" not in graded:
        keys["thickness"] = draw(st.sampled_from([0.0, 0.0, 0.1]))
    return {"type": draw(st.sampled_from(LATTICES)), **keys}


graded_lattices = graded_lattices()
graded_shells = st.builds(lambda c, m: {"type": "shell", "child": c, "thickness": m},
                          trees.exact_primitives, a_map(0.02, 0.3))
graded_offsets = st.builds(lambda c, m: {"type": "offset", "child": c, "distance": m},
                           trees.exact_primitives, a_map(-0.1, 0.3))
graded_nodes = st.one_of(graded_lattices, graded_shells, graded_offsets)
# Bounded scenes: graded shells and offsets alone, graded lattices cut by a primitive.
graded_scenes = st.one_of(
    graded_shells, graded_offsets,
    st.builds(lambda lat, b: {"type": "intersection", "children": [lat, b]}, graded_lattices,
              trees.exact_primitives),
)


def _uniform(node: n.Node, p: np.ndarray) -> n.Node:
    """The uniform node with the graded node's parameters at the one point p (1, 3), its map
    evaluated in p's dtype as the graded node evaluates it."""
    def at(value):
        return float(parameter(value, p)[0]) if isinstance(value, n.Graded) else value

    if isinstance(node, n.Lattice):
        return type(node)(period=at(node.period), thickness=at(node.thickness), offset=at(node.offset))
    if isinstance(node, n.Shell):
        return n.Shell(child=node.child, thickness=at(node.thickness))
    return n.Offset(child=node.child, distance=at(node.distance))


# --- graded equals uniform, point by point ----------------------------------------------------


@trees.property_settings(60)
@given(graded_nodes, st.integers(0, 2**16), st.sampled_from([np.float64, np.float32]))
def test_graded_equals_the_uniform_node_with_each_points_parameters(scene, seed, dtype):
    note(json.dumps(scene))
    node = sdf.load(scene)
    p = np.random.default_rng(seed).uniform(-2.0, 2.0, (40, 3))
    graded = sdf.evaluate(node, p, dtype=dtype)
    for i in range(len(p)):
        point = p[i : i + 1]
        uniform = sdf.evaluate(_uniform(node, point.astype(dtype)), point, dtype=dtype)
        assert graded[i] == uniform[0], f"point {point[0]}: graded {graded[i]!r}, uniform {uniform[0]!r}"


def test_a_graded_period_is_the_cell_size_at_the_point():
    """g at 2πp/P(p): with P(p) = 1 + x/4 (a plane's field) the lattice at p is the gyroid of that
    period, and far past the map's ends it is the gyroid of u or of v."""
    node = sdf.load({"type": "gyroid", "period": gmap(PLANE_X, -2, 2, 0.5, 1.5)})
    p = np.random.default_rng(1).uniform(-3.0, 3.0, (200, 3))
    period = np.clip(1.0 + p[:, 0] / 4.0, 0.5, 1.5)
    angle = 2 * math.pi * p / period[:, None]
    g = (np.sin(angle[:, 0]) * np.cos(angle[:, 1]) + np.sin(angle[:, 1]) * np.cos(angle[:, 2])
         + np.sin(angle[:, 2]) * np.cos(angle[:, 0]))
    expected = g / (n.lattices.LATTICE_GRADIENT[n.Gyroid] * 2 * math.pi / period)
    np.testing.assert_allclose(node(p), expected, atol=1e-6)


@pytest.mark.parametrize("key, uniform_key", [("period", "period"), ("thickness", "thickness"),
                                              ("offset", "offset")])
def test_the_map_is_clamped_at_both_ends(key, uniform_key):
    """Where the map's field is past a (here x < −1) the lattice is the uniform one with u, past b
    (x > 1) the one with v: bit for bit, with v itself (not u + (v − u)·1)."""
    values = {"period": (0.7, 1.3), "thickness": (0.05, 0.2), "offset": (-0.3, 0.4)}[key]
    base = {"type": "gyroid", "period": 0.9, "thickness": 0.1}
    node = sdf.load({**base, key: gmap(PLANE_X, -1, 1, *values)})
    rng = np.random.default_rng(2)
    for x0, value in ((-1.0, values[0]), (1.0, values[1])):
        p = rng.uniform(-1, 1, (500, 3))
        p[:, 0] = x0 * rng.uniform(1.0, 3.0, 500)  # at and past the end
        uniform = sdf.load({**base, uniform_key: value})
        np.testing.assert_array_equal(node(p), uniform(p))


def test_a_reversed_map_and_the_spec_example_thicken_towards_the_centre():
    """from [0, −1] to [0.02, 0.2]: 0.02 on the sphere and outside it, 0.2 from 1 inside on."""
    m = n.Graded(n.Sphere(radius=2.0), 0.0, -1.0, 0.02, 0.2)
    assert m.at(np.array([0.5, 0.0, -0.5, -1.0, -1.5])).tolist() == pytest.approx([0.02, 0.02, 0.11, 0.2, 0.2])
    assert m.at(np.array([-1.0, -1.5]))[0] == 0.2


@pytest.mark.parametrize("scene", [
    {"type": "shell", "child": BALL, "thickness": gmap(PLANE_X, -1, 1, 0.05, 0.3)},
    {"type": "offset", "child": BALL, "distance": gmap(PLANE_X, -1, 1, -0.1, 0.3)},
], ids=["shell", "offset"])
def test_graded_shell_and_offset_follow_the_map(scene):
    node = sdf.load(scene)
    p = np.random.default_rng(3).uniform(-2, 2, (300, 3))
    param = np.where(p[:, 0] >= 1, 0.3, np.clip(p[:, 0], -1, 1) * 0.5 + 0.5)
    d = np.linalg.norm(p, axis=1) - 1
    if scene["type"] == "shell":
        param = np.where(p[:, 0] >= 1, 0.3, 0.05 + 0.25 * (np.clip(p[:, 0], -1, 1) + 1) / 2)
        np.testing.assert_allclose(node(p), np.abs(d) - param / 2, atol=1e-12)
    else:
        param = np.where(p[:, 0] >= 1, 0.3, -0.1 + 0.4 * (np.clip(p[:, 0], -1, 1) + 1) / 2)
        np.testing.assert_allclose(node(p), d - param, atol=1e-12)


def test_plain_numbers_take_the_uniform_path():
    node = sdf.load({"type": "gyroid", "period": 0.8, "thickness": 0.1, "offset": 0.2})
    assert not node.graded and type(node.period) is float
    assert sdf.load({"type": "shell", "child": BALL, "thickness": 0.1}).thickness == 0.1


# --- bounds, slopes and gradients ---------------------------------------------------------------


def _boxes(rng, count):
    center = rng.uniform(-1.8, 1.8, (count, 3))
    half = rng.uniform(0, 0.4, (count, 1)) * rng.uniform(0.1, 1.0, (count, 3))
    return center, half


@trees.property_settings(80)
@given(st.one_of(graded_nodes, graded_scenes), st.integers(0, 2**31))
def test_interval_bounds_of_graded_nodes_contain_sampled_values(scene, seed):
    note(json.dumps(scene))
    node = sdf.load(scene)
    rng = np.random.default_rng(seed)
    center, half = _boxes(rng, 48)
    assert_intervals_hold(node, rng, center, half)


def test_interval_of_a_graded_lattice_is_tight_for_small_boxes():
    """Not just sound: a box much smaller than a cell is bounded to about its own slope."""
    node = sdf.load({"type": "gyroid", "period": gmap(BALL, 0, -1, 0.5, 1.0), "thickness": 0.1})
    center = np.random.default_rng(4).uniform(-1, 1, (200, 3))
    lo, hi = interval(node, center, np.full((200, 3), 1e-3))
    assert np.median(hi - lo) < 0.05


def _pairs(rng, count, low=-1.5, high=1.5):
    p = rng.uniform(low, high, (count, 3))
    step = rng.normal(0, 1, (count, 3)) * 10.0 ** rng.uniform(-4, -1, (count, 1))
    return p, np.clip(p + step, low, high)


@trees.property_settings(60)
@given(graded_nodes, st.integers(0, 2**16))
def test_slope_bounds_cover_the_map(scene, seed):
    note(json.dumps(scene))
    node = sdf.load(scene)
    slope = lipschitz(node)
    if math.isinf(slope):
        thickness = node.thickness
        assert isinstance(thickness, n.Graded) and thickness.low == 0 < thickness.high or (
            isinstance(node.period, n.Graded) and sdf.bounds(node.period.field) is None)
        return
    p, q = _pairs(np.random.default_rng(seed), 6000)
    ratio = np.abs(node(p) - node(q)) / np.linalg.norm(p - q, axis=1)
    assert ratio.max() <= slope * (1 + 1e-6) + 1e-6, f"slope {ratio.max():.6g} > bound {slope:.6g}"


def test_slope_bound_of_graded_shell_thickness_and_offset_distance():
    shell = sdf.load({"type": "shell", "child": BALL, "thickness": gmap(PLANE_X, -1, 1, 0.1, 0.5)})
    assert lipschitz(shell) == pytest.approx(1 + 0.5 * 0.4 / 2)
    offset = sdf.load({"type": "offset", "child": BALL, "distance": gmap(PLANE_X, 1, -1, 0.1, 0.5)})
    assert lipschitz(offset) == pytest.approx(1 + 0.4 / 2)
    period = sdf.load({"type": "gyroid", "period": gmap(PLANE_X, -1, 1, 0.5, 1.0)})
    assert math.isinf(lipschitz(period))  # a plane's map is unbounded: |p| has no bound


@pytest.fixture
def exact_lattice_trig(monkeypatch):
    """float64 lattice trig: fine central differences need a field without float32 rounding."""
    monkeypatch.setattr(EVALUATION, "LATTICE_TRIG_DTYPE", np.float64)


@pytest.mark.parametrize("kind", LATTICES)
@pytest.mark.parametrize("keys", [
    {"period": gmap(BALL, 0, -1, 0.5, 1.0)},
    {"period": 0.8, "thickness": gmap(PLANE_X, -1, 1, 0.05, 0.3)},
    {"period": 0.8, "offset": gmap({"type": "box", "size": [1, 1, 1]}, 0.3, -0.3, -0.4, 0.4)},
    {"period": gmap(PLANE_X, -2, 2, 0.6, 1.2), "thickness": gmap(BALL, 0, -1, 0.02, 0.2),
     "offset": gmap(BALL, 0.5, -0.5, 0.3, -0.3)},
], ids=["period", "thickness", "offset", "all three"])
def test_gradient_of_graded_lattices_matches_central_differences(exact_lattice_trig, kind, keys):
    node = sdf.load({"type": kind, **keys})
    _assert_gradient(node)


@pytest.mark.parametrize("scene", [
    {"type": "shell", "child": {"type": "box", "size": [1, 1.5, 2]}, "thickness": gmap(BALL, 0, -1, 0.05, 0.3)},
    {"type": "offset", "child": BALL, "distance": gmap(PLANE_X, 1, -1, -0.2, 0.3)},
], ids=["shell", "offset"])
def test_gradient_of_graded_shell_and_offset_matches_central_differences(scene):
    _assert_gradient(sdf.load(scene))


def _assert_gradient(node):
    p = np.random.default_rng(5).uniform(-1.6, 1.6, (3000, 3))
    values, grads = value_gradient(node, p)
    np.testing.assert_array_equal(values, sdf.evaluate(node, p))  # the value is the field's own
    fine, finer = central_difference(node, p, 1e-6), central_difference(node, p, 5e-7)
    smooth = np.linalg.norm(fine - finer, axis=1) < 1e-5  # off kinks (the clamp, the sheet's |·|)
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(grads[smooth], fine[smooth], atol=2e-4)


# --- meshes -----------------------------------------------------------------------------------

GRADED_SPHERE = {"type": "intersection", "children": [
    {"type": "gyroid", "period": gmap(BALL, 0, -1, 0.9, 0.5), "thickness": gmap(BALL, 0, -1, 0.06, 0.25)},
    BALL]}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sparse_equals_dense_on_a_graded_lattice(dtype):
    node = sdf.load(GRADED_SPHERE)
    dense = sdf.mesh(node, 40, method="dense", dtype=dtype)
    sparse = sdf.mesh(node, 40, method="sparse", dtype=dtype)
    assert_same_mesh(dense, sparse)
    assert_welded(sparse)


@trees.property_settings(25)
@given(graded_scenes, st.sampled_from([12, 17, 24]))
def test_sparse_equals_dense_on_random_graded_scenes(scene, resolution):
    note(json.dumps(scene))
    node = sdf.load(scene)
    assert_sparse_equals_dense(node, resolution)


# --- the scene language -------------------------------------------------------------------------


def _errors(scene) -> list[tuple[str, str]]:
    with pytest.raises(SceneError) as caught:
        sdf.load(scene)
    return [(e["pointer"], e["kind"]) for e in caught.value.errors]


def test_a_map_with_equal_ends_is_an_error_at_from():
    scene = {"type": "shell", "child": BALL, "thickness": gmap(BALL, 0.5, 0.5, 0.1, 0.2)}
    with pytest.raises(SceneError) as caught:
        sdf.load(scene)
    (error,) = caught.value.errors
    assert error["pointer"] == "/thickness/from" and "different" in error["message"]


@pytest.mark.parametrize("scene, expected", [
    ({"type": "gyroid", "period": 1, "thickness": gmap(BALL, 0, -1, -0.02, 0.2)},
     [("/thickness/to/0", "greater_than_equal")]),
    ({"type": "gyroid", "period": gmap(BALL, 0, -1, 0.5, 0)}, [("/period/to/1", "greater_than")]),
    ({"type": "shell", "child": BALL, "thickness": gmap(BALL, 0, -1, 0, 0.1)},
     [("/thickness/to/0", "greater_than")]),
    ({"type": "offset", "child": BALL, "distance": gmap(3, 0, 1, 0, 0.1)},
     [("/distance/field", "model_attributes_type")]),
    ({"type": "offset", "child": BALL, "distance": gmap({"type": "teapot"}, 0, 1, 0, 0.1)},
     [("/distance/field", "union_tag_invalid")]),
    ({"type": "offset", "child": BALL, "distance": gmap({"type": "sphere", "radius": -1}, 0, 1, 0, 0.1)},
     [("/distance/field/radius", "greater_than")]),
    ({"type": "offset", "child": BALL, "distance": {"field": BALL, "to": [0, 1]}},
     [("/distance/from", "missing")]),
    ({"type": "offset", "child": BALL, "distance": {**gmap(BALL, 0, 1, 0, 1), "form": [0, 1]}},
     [("/distance/form", "extra_forbidden")]),
    ({"type": "offset", "child": BALL, "distance": "0.1"}, [("/distance", "float_type")]),
], ids=["negative thickness in to", "zero period in to", "zero shell thickness", "non-node field",
        "unknown field type", "bad field node", "missing from", "unknown key", "string"])
def test_bad_maps_are_errors_with_pointers(scene, expected):
    assert _errors(scene) == expected


def test_the_service_answers_422_with_the_pointer():
    from fastapi.testclient import TestClient

    from service.app import create_app

    scene = {"type": "shell", "child": BALL, "thickness": gmap(BALL, 0.5, 0.5, 0.1, 0.2)}
    with TestClient(create_app()) as client:
        response = client.post("/v1/validate", json={"scene": scene})
    assert response.status_code == 422
    assert "/thickness/from" in response.text


def test_node_count_and_depth_limits_count_nodes_inside_maps():
    inner = {"type": "union", "children": [dict(BALL) for _ in range(20)]}
    scene = {"type": "gyroid", "period": 1, "thickness": gmap(inner, 0, -1, 0.02, 0.2)}
    assert check_size(scene) == (22, 3)
    with pytest.raises(SceneError) as caught:
        sdf.load(scene, max_nodes=21)
    assert caught.value.errors[0]["kind"] == "too_many_nodes"
    deep = BALL
    for _ in range(10):
        deep = {"type": "offset", "child": BALL, "distance": gmap(deep, 0, 1, 0, 0.1)}
    assert check_size(deep)[1] == 11
    with pytest.raises(SceneError) as caught:
        sdf.load(deep, max_depth=10)
    assert caught.value.errors[0]["pointer"].startswith("/distance/field/distance/field")


def test_map_nodes_are_part_of_the_tree():
    node = sdf.load({"type": "intersection", "children": [
        {"type": "gyroid", "period": 1, "thickness": gmap({"type": "union", "children": [BALL, BALL]},
                                                          0, -1, 0.02, 0.2)}, BALL]})
    lattice = node.children[0]
    assert lattice.map_nodes() == (lattice.thickness.field,)
    assert lattice.children_nodes() == lattice.map_nodes()
    from sdf.eval.point import widest
    from sdf.eval.prune import primitive_count
    assert primitive_count(node) == 3 and widest(node) == 2
