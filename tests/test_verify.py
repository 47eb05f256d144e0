"""The manifold3d cross-check of booleans, and exact booleans."""

from __future__ import annotations

import dataclasses
import json

import manifold3d
import numpy as np
from hypothesis import Phase, assume, given, note, settings
from hypothesis import strategies as st
from trees import EXACT, property_settings, rotation, vec

import sdf
from sdf import nodes as n
from sdf.bench import DEFAULT_SCENES
from sdf.eval.point import field
from sdf.verify import verify

BENCH = DEFAULT_SCENES

csg_leaves = st.one_of(EXACT["sphere"], EXACT["box"], EXACT["cylinder"], EXACT["torus"])


def _csg(children):
    pair = st.lists(children, min_size=2, max_size=3)
    return st.one_of(
        st.builds(lambda c: {"type": "union", "children": c}, pair),
        st.builds(lambda c: {"type": "intersection", "children": c}, pair),
        st.builds(lambda c: {"type": "difference", "children": c}, pair),
        st.builds(lambda c, t, r: {"type": "transform", "child": c, "translate": t, "rotate": r},
                  children, vec, rotation),
    )


def _jitter(scene: dict, counter=None) -> dict:
    """Moves and grows the i-th leaf by a distinct small amount, so that no two children
    coincide or touch exactly: coincident and tangent surfaces have features thinner than any
    grid, which neither mesh can be compared on."""
    counter = counter if counter is not None else iter(range(1, 1000))
    scene = dict(scene)
    if "children" in scene:
        scene["children"] = [_jitter(c, counter) for c in scene["children"]]
    elif "child" in scene:
        scene["child"] = _jitter(scene["child"], counter)
    else:
        i = next(counter)
        scene["center"] = [x + d * i for x, d in zip(scene["center"], (0.0137, 0.0071, -0.0093))]
        for key in ("radius", "height", "major_radius"):
            if key in scene:
                scene[key] *= 1 + 0.031 * i
        if "size" in scene:
            scene["size"] = [x * (1 + 0.031 * i) for x in scene["size"]]
    return scene


csg_trees = st.recursive(csg_leaves, _csg, max_leaves=4).filter(
    lambda s: s["type"] in ("union", "intersection", "difference"))


# Each example meshes several booleans at 96³: no shrinking (a failure prints its scene instead).
@settings(property_settings(30), derandomize=True, phases=[Phase.explicit, Phase.generate])
@given(csg_trees)
def test_every_boolean_of_random_csg_trees_agrees_with_manifold3d(scene):
    scene = _jitter(scene)
    note(json.dumps(scene))
    report = verify(sdf.load(scene), resolution=96)
    unresolved = [e for e in report["booleans"] if "thinner than the grid" in (e.get("reason") or "")]
    assume(report["checked"] >= 1 or not unresolved)  # only slivers: nothing to compare at 96³
    assert report["checked"] >= 1
    for entry in report["booleans"]:
        assert entry["agrees"] or entry in unresolved, entry


def test_a_sliver_below_the_grid_is_reported_as_unresolved_not_as_agreeing():
    """The difference of two nearly coincident tori is a shell far thinner than a cell: neither
    mesh is within a cell of it, so it is not comparable at this resolution (and says why)."""
    torus = {"type": "torus", "minor_radius": 0.5732}
    scene = {"type": "difference", "children": [
        {**torus, "major_radius": 0.7992, "center": [-0.3678, 0.9879, 0.4907]},
        {**torus, "major_radius": 0.8233, "center": [-0.3541, 0.995, 0.4814]}]}
    entry = verify(sdf.load(scene), resolution=96)["booleans"][0]
    assert entry["comparable"] is False and entry["agrees"] is None
    assert "raise the resolution" in entry["reason"]
    assert entry["exact_volume"] > 0  # the measures are still reported


@dataclasses.dataclass(frozen=True, eq=False)
class SwappedUnion(n.Union):
    """A deliberately wrong union whose field takes the maximum (an intersection)."""


@field.register
def _swapped(node: SwappedUnion, p):
    return np.maximum.reduce([field(c, p) for c in node.children])


def test_a_wrong_boolean_field_is_reported_as_disagreeing():
    a, b = n.Sphere(radius=0.6, center=(-0.3, 0, 0)), n.Sphere(radius=0.6, center=(0.3, 0, 0))
    report = verify(SwappedUnion(children=(a, b)), resolution=64)
    assert report["booleans"][0]["agrees"] is False
    assert report["agrees"] is False
    assert verify(n.Union(children=(a, b)), resolution=64)["agrees"] is True


def test_smooth_booleans_and_blends_are_reported_not_comparable():
    scene = {"type": "union", "smooth": 0.2, "children": [
        {"type": "sphere", "radius": 0.5},
        {"type": "blend", "children": [{"type": "skeleton", "shape": "point", "points": [[1, 0, 0]],
                                        "radius": 0.3}]}]}
    report = verify(sdf.load(scene), resolution=32)
    assert [e["comparable"] for e in report["booleans"]] == [False, False]
    assert all(e["reason"] for e in report["booleans"])
    assert report["checked"] == 0


def test_exact_booleans_on_s2_match_manifold3d_csg_better_than_the_field():
    request = json.loads((BENCH / "S2_csg.json").read_text())
    node = sdf.load(request["scene"])
    segments = 1024
    cylinder = manifold3d.Manifold.cylinder(4.0, 0.5, 0.5, segments, True)
    reference = ((manifold3d.Manifold.cube([1.5] * 3, True) ^ manifold3d.Manifold.sphere(1.0, segments))
                 - (cylinder + cylinder.rotate([90, 0, 0]) + cylinder.rotate([0, 90, 0]))).volume()
    exact = sdf.mesh(node, 128, request["bounds"], booleans="exact")
    field_mesh = sdf.mesh(node, 128, request["bounds"])
    exact_error = abs(exact.volume - reference) / reference
    field_error = abs(field_mesh.volume - reference) / reference
    assert exact_error < 0.002, f"exact {exact_error:.4%} vs field {field_error:.4%}"
    assert exact_error < field_error
    assert exact.is_closed() and exact.degenerate_faces() == 0
    exact.check_manifold3d()
