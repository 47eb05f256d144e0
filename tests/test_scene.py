"""sdf.scene: every node type loads with its defaults; malformed scenes raise SceneError only,
with a JSON Pointer to each offending value."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
import trees
from hypothesis import given
from hypothesis import strategies as st

import sdf
from sdf import nodes as n
from sdf.scene import MAX_BEZIER_POINTS, MAX_DEPTH, MAX_ERRORS, NODE_TYPES, validate

SPHERE = {"type": "sphere", "radius": 1}

# One minimal scene per node type: the required keys only.
MINIMAL = {
    "sphere": SPHERE,
    "ellipsoid": {"type": "ellipsoid", "radii": [1, 2, 3]},
    "box": {"type": "box", "size": [1, 2, 3]},
    "cylinder": {"type": "cylinder", "radius": 1, "height": 2},
    "cone": {"type": "cone", "radius": 1, "height": 2},
    "capsule": {"type": "capsule", "a": [0, 0, 0], "b": [1, 0, 0], "radius": 0.5},
    "torus": {"type": "torus", "major_radius": 1, "minor_radius": 0.25},
    "plane": {"type": "plane", "normal": [0, 0, 2]},
    "superellipsoid": {"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [0.5, 1]},
    "gyroid": {"type": "gyroid", "period": 1},
    "schwarz_p": {"type": "schwarz_p", "period": 1},
    "diamond": {"type": "diamond", "period": 1},
    "skeleton": {"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 1},
    "blend": {"type": "blend", "children": [SPHERE]},
    "union": {"type": "union", "children": [SPHERE, SPHERE]},
    "intersection": {"type": "intersection", "children": [SPHERE, SPHERE]},
    "difference": {"type": "difference", "children": [SPHERE, SPHERE]},
    "complement": {"type": "complement", "child": SPHERE},
    "morph": {"type": "morph", "children": [SPHERE, SPHERE]},
    "shell": {"type": "shell", "child": SPHERE, "thickness": 0.1},
    "offset": {"type": "offset", "child": SPHERE, "distance": 0.1},
    "transform": {"type": "transform", "child": SPHERE},
    "twist": {"type": "twist", "child": SPHERE, "rate": 10},
    "bend": {"type": "bend", "child": SPHERE, "rate": 10},
    "taper": {"type": "taper", "child": SPHERE, "rate": 0.1},
    "mirror": {"type": "mirror", "child": SPHERE, "axes": ["x"]},
    "repeat": {"type": "repeat", "child": SPHERE, "spacing": [3, 3, 3]},
    "redistance": {"type": "redistance", "child": SPHERE, "resolution": 16},
    "mesh": {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
             "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]},
}


def problems(scene, **limits) -> list[dict]:
    """The errors sdf.load reports for ``scene`` (fails if it loads)."""
    with pytest.raises(sdf.SceneError) as info:
        sdf.load(scene, **limits)
    assert info.value.errors, "a SceneError must list at least one problem"
    return info.value.errors


def pointers(scene, **limits) -> list[str]:
    return [e["pointer"] for e in problems(scene, **limits)]


def test_every_spec_node_type_has_a_model():
    assert sorted(NODE_TYPES) == sorted(MINIMAL)


@pytest.mark.parametrize("kind", sorted(MINIMAL))
def test_minimal_scene_loads_with_defaults(kind):
    node = sdf.load(MINIMAL[kind])
    assert isinstance(node, n.Node)
    values = node(np.zeros((1, 3)))
    assert values.shape == (1,) and np.isfinite(values).all()


def test_defaults_follow_the_spec():
    assert sdf.load(MINIMAL["sphere"]).center == (0.0, 0.0, 0.0)
    box = sdf.load(MINIMAL["box"])
    assert box.rounding == 0.0 and box.center == (0.0, 0.0, 0.0)
    assert sdf.load(MINIMAL["plane"]).offset == 0.0
    assert sdf.load(MINIMAL["plane"]).normal == pytest.approx((0.0, 0.0, 1.0))  # normalised
    lattice = sdf.load(MINIMAL["gyroid"])
    assert (lattice.thickness, lattice.offset) == (0.0, 0.0)
    skeleton = sdf.load(MINIMAL["skeleton"])
    assert (skeleton.kernel, skeleton.falloff, skeleton.weight) == ("wyvill", 2.0, 1.0)
    assert sdf.load(MINIMAL["blend"]).iso == 0.5
    for kind in ("union", "intersection", "difference"):
        assert sdf.load(MINIMAL[kind]).smooth == 0.0
    assert sdf.load(MINIMAL["morph"]).t == 0.5
    transform = sdf.load(MINIMAL["transform"])
    assert transform.translate == (0, 0, 0) and transform.scale == (1, 1, 1)
    assert np.allclose(transform.rotation, np.eye(3))
    assert sdf.load(MINIMAL["repeat"]).count is None


@pytest.mark.parametrize("color, rgb", [
    ([0, 0.5, 1], (0.0, 0.5, 1.0)),
    ("#FF8000", (1.0, 128 / 255, 0.0)),
    ("#00ff7f", (0.0, 1.0, 127 / 255)),
])
def test_labels_and_colors_are_accepted(color, rgb):
    model = validate({**SPHERE, "name": "ball", "color": color})
    assert model.name == "ball"
    assert model.color == pytest.approx(rgb)
    # a label and a colour anywhere in the tree leave the field as it is without them
    plain = {"type": "union", "children": [{"type": "box", "size": [1, 2, 1]},
                                           {"type": "sphere", "radius": 0.7, "center": [0.5, 0, 0]}]}
    labelled = copy.deepcopy(plain)
    labelled.update(name="pair", color=color)
    labelled["children"][1].update(name="ball", color="#102030")
    node, plain_node = sdf.load(labelled), sdf.load(plain)
    assert isinstance(node, n.Union) and isinstance(node.children[1], n.Sphere)
    p = np.random.default_rng(5).uniform(-2, 2, (500, 3))
    np.testing.assert_array_equal(node(p), plain_node(p))


@pytest.mark.parametrize("key, value, pointer, words", [
    ("color", "#12345", "/children/1/color", "'#rrggbb'"),
    ("color", "red", "/children/1/color", "'#rrggbb'"),
    ("color", "#ff00zz", "/children/1/color", "'#rrggbb'"),
    ("color", [2, 0, 0], "/children/1/color/0", "less than or equal to 1"),
    ("color", [0, -0.1, 0], "/children/1/color/1", "greater than or equal to 0"),
    ("color", [0.5, 0.5], "/children/1/color/2", "missing"),
    ("color", True, "/children/1/color", "tuple"),
    ("name", 3, "/children/1/name", "string"),
])
def test_bad_labels_and_colors_point_at_the_value(key, value, pointer, words):
    scene = {"type": "union", "children": [SPHERE, {**SPHERE, key: value}]}
    (error,) = problems(scene)
    assert error["pointer"] == pointer and words in error["message"], error


def test_scale_accepts_a_number_or_a_vector():
    assert sdf.load({**MINIMAL["transform"], "scale": 2}).scale == (2, 2, 2)
    assert sdf.load({**MINIMAL["transform"], "scale": [1, 2, 3]}).scale == (1, 2, 3)


def test_load_accepts_json_text_and_paths(tmp_path):
    text = json.dumps(MINIMAL["union"])
    assert isinstance(sdf.load(text), n.Union)
    path = tmp_path / "scene.json"
    path.write_text(text)
    assert isinstance(sdf.load(path), n.Union)
    assert isinstance(sdf.load(str(path)), n.Union)


# --- malformed scenes -------------------------------------------------------------------------


def test_negative_radius_points_at_the_child():
    scene = {"type": "union", "children": [SPHERE, SPHERE, {"type": "sphere", "radius": -1}]}
    (error,) = problems(scene)
    assert error["pointer"] == "/children/2/radius"
    assert "greater than 0" in error["message"]


@pytest.mark.parametrize("scene, pointer", [
    ({"type": "sphere", "radius": "big"}, "/radius"),
    ({"type": "sphere", "radius": "1"}, "/radius"),  # numbers are JSON numbers, not strings
    ({"type": "sphere", "radius": True}, "/radius"),
    ({"type": "sphere", "radius": 1, "center": [0, 0]}, "/center/2"),
    ({"type": "sphere", "radius": 1, "center": [0, 0, 0, 0]}, "/center"),
    ({"type": "sphere", "radius": 1, "center": "origin"}, "/center"),
    ({"type": "box", "size": [1, -1, 1]}, "/size/1"),
    ({"type": "box", "size": [1, 1, 1], "rounding": 0.6}, ""),
    ({"type": "union", "children": "all"}, "/children"),
    ({"type": "union", "children": [SPHERE]}, "/children"),
    ({"type": "union", "children": [SPHERE, 3]}, "/children/1"),
    ({"type": "morph", "children": [SPHERE, SPHERE], "t": 1.5}, "/t"),
    ({"type": "repeat", "child": SPHERE, "spacing": [1, 1, 1], "count": [1, 2.5, 1]}, "/count/1"),
    ({"type": "repeat", "child": SPHERE, "spacing": [1, 1, 1], "count": [0, 1, 1]}, "/count/0"),
    ({"type": "mirror", "child": SPHERE, "axes": ["w"]}, "/axes/0"),
    ({"type": "mirror", "child": SPHERE, "axes": ["x", "x"]}, "/axes"),
    ({"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [0.01, 1]}, "/exponents/0"),
    ({"type": "plane", "normal": [0, 0, 0]}, "/normal"),
    ({"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 1, "kernel": "gauss"},
     "/kernel"),
    ({"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 1, "falloff": 1},
     "/falloff"),
])
def test_wrong_values_point_at_the_value(scene, pointer):
    assert pointer in pointers(scene)


def test_all_problems_are_listed_at_once():
    scene = {"type": "union", "children": [
        {"type": "sphere", "radius": -1},
        {"type": "box", "size": [1, 1]},
        {"type": "torus", "major_radius": 1},
    ]}
    assert set(pointers(scene)) == {"/children/0/radius", "/children/1/size/2",
                                    "/children/2/minor_radius"}


def test_unknown_type_missing_key_and_extra_key():
    (unknown,) = problems({"type": "union", "children": [SPHERE, {"type": "blob"}]})
    assert unknown["pointer"] == "/children/1" and "'blob'" in unknown["message"]
    assert "sphere" in unknown["message"]  # the valid types are listed
    (untyped,) = problems({"radius": 1})
    assert untyped["pointer"] == "" and "type" in untyped["message"]
    (missing,) = problems({"type": "offset", "child": SPHERE})
    assert missing["pointer"] == "/distance" and "required" in missing["message"]
    (extra,) = problems({"type": "sphere", "radius": 1, "radus": 2})
    assert extra["pointer"] == "/radus" and extra["kind"] == "extra_forbidden"


def test_keys_named_like_node_types_keep_their_pointer():
    # The discriminator's tag ("sphere", "offset") is not a key of the data.
    assert pointers({"type": "sphere", "radius": 1, "sphere": 1}) == ["/sphere"]
    offset = {"type": "offset", "child": SPHERE, "distance": 1, "offset": 2}
    assert pointers(offset) == ["/offset"]
    assert pointers({"type": "gyroid", "period": 1, "offset": "x"}) == ["/offset"]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_rejected(bad):
    assert pointers({"type": "sphere", "radius": bad}) == ["/radius"]
    assert pointers({"type": "sphere", "radius": 1, "center": [0, bad, 0]}) == ["/center/1"]
    rotated = {"type": "transform", "child": SPHERE, "rotate": {"axis": [0, 0, 1], "angle": bad}}
    assert pointers(rotated) == ["/rotate/angle"]


def test_nan_in_json_text_is_rejected():
    assert pointers('{"type": "sphere", "radius": NaN}') == ["/radius"]


@pytest.mark.parametrize("color, pointer", [
    ("#12345", "/color"), ("#gggggg", "/color"), ("red", "/color"), ([1, 0], "/color/2"),
    ([1, 0, 2], "/color/2"), ([0, -0.1, 0], "/color/1"), ([0, math.nan, 0], "/color/1"),
])
def test_bad_colors(color, pointer):
    scene = {"type": "union", "children": [SPHERE, {**SPHERE, "color": color}]}
    assert pointers(scene) == [f"/children/1{pointer}"]


@pytest.mark.parametrize("rotate", [
    {"axis": [0, 0, 1]}, {"angle": 30}, {"axis": [0, 0, 0], "angle": 30},
    {"axis": [0, 0, 1], "angle": 30, "euler": [0, 0, 0]}, {"euler": [0, 0]}, {}, {"quaternion": [1, 0, 0, 0]},
])
def test_bad_rotations(rotate):
    scene = {"type": "transform", "child": SPHERE, "rotate": rotate}
    assert all(p.startswith("/rotate") for p in pointers(scene))


@pytest.mark.parametrize("shape, count", [
    ("point", 0), ("point", 2), ("segment", 1), ("segment", 3), ("polyline", 1), ("bezier", 1),
    ("catmull_rom", 1), ("bezier", MAX_BEZIER_POINTS + 1),
])
def test_wrong_point_counts_for_skeleton_shapes(shape, count):
    scene = {"type": "skeleton", "shape": shape, "points": [[i, 0, 0] for i in range(count)], "radius": 1}
    errors = problems(scene)
    assert [e["pointer"] for e in errors] == ["/points"]


def test_per_point_radii_must_match_the_points():
    scene = {"type": "skeleton", "shape": "polyline", "points": [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
             "radius": [1, 2]}
    (error,) = problems(scene)
    assert error["pointer"] == "/radius" and "one per point" in error["message"]
    # A radius is a number or a list, and an error names only the form that was given.
    assert pointers({**scene, "radius": -1}) == ["/radius"]
    assert pointers({**scene, "radius": [1, -1, 1]}) == ["/radius/1"]
    assert pointers({**scene, "radius": {"r": 1}}) == ["/radius"]


def _deep(depth: int) -> dict:
    scene = SPHERE
    for _ in range(depth - 1):
        scene = {"type": "offset", "distance": 0, "child": scene}
    return scene


def _deep_text(depth: int) -> str:
    # json.dumps itself recurses, so the text is built by hand.
    return '{"type": "offset", "distance": 0, "child": ' * (depth - 1) + json.dumps(SPHERE) + "}" * (depth - 1)


def test_depth_limit():
    sdf.load(_deep(MAX_DEPTH))
    (error,) = problems(_deep(MAX_DEPTH + 1))
    assert error["kind"] == "too_deep" and str(MAX_DEPTH) in error["message"]
    assert error["pointer"].count("/child") == MAX_DEPTH
    assert problems(_deep(10), max_depth=5)[0]["kind"] == "too_deep"


def test_ten_thousand_deep_tree_is_a_clean_error():
    for scene in (_deep(10_000), _deep_text(10_000)):
        (error,) = problems(scene)
        assert error["kind"] == "too_deep"


def test_deep_json_garbage_is_a_clean_error():
    (error,) = problems("[" * 100_000 + "]" * 100_000)
    assert error["kind"] == "too_deep"
    nested = []
    for _ in range(10_000):
        nested = [nested]
    problems({"type": "sphere", "radius": nested})
    problems({"type": "sphere", "radius": 1, "extra": nested})


def test_node_count_limit():
    scene = {"type": "union", "children": [SPHERE] * 20}
    sdf.load(scene, max_nodes=21)
    (error,) = problems(scene, max_nodes=20)
    assert error["kind"] == "too_many_nodes" and "20" in error["message"]
    (error,) = problems({"type": "union", "children": [SPHERE] * 20_000})
    assert error["kind"] == "too_many_nodes"


def test_many_problems_are_capped():
    errors = problems({"type": "union", "children": [1] * (MAX_ERRORS + 50)})
    assert len(errors) == MAX_ERRORS + 1
    assert errors[-1]["kind"] == "too_many_errors" and "50 more" in errors[-1]["message"]


@pytest.mark.parametrize("garbage", [
    None, 5, 2.5, True, [], [SPHERE], "", "   ", "{", "[1, 2", "{\"type\": }", "nonexistent.json", ".", "/dev/zero",
    "x\0y", b"\xff\xfe", b'{"type": "sphere", "radius": 1', "[" + "1" * 5000 + "]",
    {"type": ["sphere"]}, {"type": None}, {"type": {}}, {10 ** 5000: 1}, {"type": "sphere", "radius": 10 ** 5000},
    {"type": "union", "children": [None, [], "x", 1.5]}, {"type": "transform", "child": SPHERE, "rotate": 5},
])
def test_garbage_raises_scene_error(garbage):
    problems(garbage)


@trees.property_settings(100)
@given(trees.json_values)
def test_random_json_only_ever_raises_scene_error(value):
    for scene in (value, _json_text(value)):
        try:
            sdf.load(scene)
        except sdf.SceneError as error:
            assert error.errors and all({"pointer", "message", "kind"} <= set(e) for e in error.errors)


def _json_text(value):
    try:
        return json.dumps(value)
    except (ValueError, TypeError):
        return "{"


@st.composite
def mutated_scenes(draw):
    """A valid scene with one value somewhere replaced by garbage (or one key dropped/added)."""
    scene = copy.deepcopy(draw(trees.bounded_trees(max_leaves=3)))
    spots = []

    def walk(obj):
        if isinstance(obj, dict):
            spots.extend((obj, k) for k in obj)
            for v in obj.values():
                walk(v)
        elif isinstance(obj, list):
            spots.extend((obj, i) for i in range(len(obj)))
            for v in obj:
                walk(v)

    walk(scene)
    container, key = draw(st.sampled_from(spots))
    action = draw(st.sampled_from(["replace", "drop", "add"]))
    if action == "replace":
        container[key] = draw(trees.json_values)
    elif action == "drop" and isinstance(container, dict):
        del container[key]
    elif isinstance(container, dict):
        container[draw(st.text(max_size=8))] = draw(trees.json_values)
    return scene


@trees.property_settings(100)
@given(mutated_scenes())
def test_mutated_scenes_only_ever_raise_scene_error(scene):
    try:
        node = sdf.load(scene)
    except sdf.SceneError as error:
        for e in error.errors:
            assert e["pointer"] == "" or e["pointer"].startswith("/")
        return
    assert np.isfinite(node(np.zeros((1, 3)))).all()


@pytest.mark.parametrize(("scene", "pointer"), [
    ({"type": "sphere", "radius": 1, "center": [1e200, 0, 0]}, "/center"),
    ({"type": "skeleton", "shape": "point", "points": [[1.34e154, 0, 0]], "radius": 1}, "/points"),
    ({"type": "union", "children": [SPHERE, {"type": "sphere", "radius": 10**200}]}, "/children/1/radius"),
])
def test_numbers_whose_squares_overflow_are_refused_naming_the_value(scene, pointer):
    errors = problems(scene)
    assert [e["pointer"] for e in errors] == [pointer]
    assert "out of range" in errors[0]["message"] and "e+" in errors[0]["message"]
    near = json.loads(json.dumps(scene).replace("1e+200", "1e+150").replace("1.34e+154", "1e+150"))
    if "10000000000" not in json.dumps(near):
        assert np.isfinite(sdf.load(near)(np.zeros((1, 3)))).all()  # the limit itself still works
