"""The tape (sdf.eval.tape): values, gradients and normals equal to the node-by-node evaluators
to the last bit, in float32 and float64, on random trees of every node type it has and of
lattices (its inputs) at the trees' own frame; trees with other nodes keep the node-by-node
evaluators."""

from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from jitkit import both_paths
from trees import EXACT, plane, property_settings, rotation, size, sizes, vec

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.bench.gallery import EXAMPLES
from sdf.eval import tape_kernels as tk
from sdf.eval.prune import assess, flatten, restrict
from sdf.eval.tape import EXTERNAL, supported, tape_for
from sdf.jit import ENABLED

point = importlib.import_module("sdf.eval.point")  # the modules (sdf.eval exports functions of these names)
gradient_module = importlib.import_module("sdf.eval.gradient")
prune = importlib.import_module("sdf.eval.prune")
pytestmark = pytest.mark.skipif(not ENABLED, reason="the tape is compiled (numba)")

TAPED_LEAVES = st.one_of(*(EXACT[k] for k in ("sphere", "box", "cylinder", "capsule", "torus")))


def _operators(children, frames: bool = True):
    """Every taped operator over ``children``; without ``frames``, none that moves the points
    (transforms, mirrors): what may sit above a lattice."""
    two = st.lists(children, min_size=2, max_size=4)
    smooth = st.sampled_from([0.0, 0.0, 0.1, 0.3])
    return st.one_of(
        *(st.builds(lambda c, k, kind=kind: {"type": kind, "children": c, "smooth": k}, two, smooth)
          for kind in ("union", "intersection", "difference")),
        st.builds(lambda a, u, k: {"type": "intersection", "children": [a, u], "smooth": k}, children,
                  st.one_of(plane, children.map(lambda c: {"type": "complement", "child": c})), smooth),
        st.builds(lambda a, b, t: {"type": "morph", "children": [a, b], "t": t}, children, children,
                  st.floats(0, 1)),
        st.builds(lambda c, t: {"type": "shell", "child": c, "thickness": t}, children, st.floats(0.02, 0.3)),
        st.builds(lambda c, d: {"type": "offset", "child": c, "distance": d}, children, st.floats(-0.1, 0.3)),
    ) if not frames else st.one_of(
        _operators(children, frames=False),
        st.builds(lambda c, t, r, s: {"type": "transform", "child": c, "translate": t,
                                      **({"rotate": r} if r else {}), **({"scale": s} if s else {})},
                  children, vec, st.one_of(st.none(), rotation),
                  st.one_of(st.none(), size.map(lambda x: 0.5 + x), sizes.map(lambda v: [0.4 + x for x in v]))),
        st.builds(lambda c, a: {"type": "mirror", "child": c, "axes": a}, children,
                  st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)),
    )


taped_trees = st.recursive(TAPED_LEAVES, _operators, max_leaves=6)
GRADED_THICKNESS = {"field": {"type": "sphere", "radius": 1.0}, "from": [0, -1], "to": [0.05, 0.2]}
LATTICES = st.builds(lambda kind, period, thickness, offset: {"type": kind, "period": period, "thickness": thickness,
                                                             "offset": offset},
                     st.sampled_from(["gyroid", "schwarz_p", "diamond"]), st.floats(0.3, 1.5),
                     st.sampled_from([0.0, 0.05, 0.2, GRADED_THICKNESS]), st.sampled_from([0.0, 0.3]))
lattice_trees = st.recursive(st.one_of(LATTICES, taped_trees), lambda c: _operators(c, frames=False), max_leaves=5)


def _points(seed: int) -> np.ndarray:
    """Random points, grid-like points with exact zeros and ties, and points on the axes."""
    rng = np.random.default_rng(seed)
    axis = np.linspace(-1.5, 1.5, 7)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.concatenate([rng.uniform(-1.6, 1.6, (600, 3)), grid, [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64 if a.dtype == np.float64 else np.uint32)


def _same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(_bits(a), _bits(b))


@property_settings(120)
@given(st.one_of(taped_trees, lattice_trees), st.integers(0, 2**32 - 1))
def test_values_equal_the_node_evaluators_bit_for_bit(scene, seed):
    node = sdf.load(scene)
    assert (tape_for(node, np.dtype(np.float64)) is not None or isinstance(node, sdf.nodes.Union)
            or type(node) in EXTERNAL)
    p = _points(seed)
    mp = pytest.MonkeyPatch()
    try:
        for dtype in (np.float64, np.float32):
            taped, reference = both_paths(mp, point, lambda: point.evaluate(node, p, dtype=dtype), "TAPE")
            _same(taped, reference)
    finally:
        mp.undo()


@property_settings(120)
@given(st.one_of(taped_trees, lattice_trees), st.integers(0, 2**32 - 1))
def test_gradients_and_normals_equal_the_node_rules_bit_for_bit(scene, seed):
    node = sdf.load(scene)
    p = _points(seed)
    mp = pytest.MonkeyPatch()
    try:
        for run in (lambda: gradient_module.gradient(node, p),
                    lambda: gradient_module.normals(node, p, 1e-4),
                    lambda: np.column_stack(gradient_module.value_gradient(node, p))):
            taped, reference = both_paths(mp, gradient_module, run, "TAPE")
            _same(taped, reference)
    finally:
        mp.undo()


def test_a_union_of_many_spheres_keeps_its_fused_kernel():
    node = sdf.load({"type": "union", "children": [{"type": "sphere", "radius": 0.2, "center": [x, 0, 0]}
                                                   for x in (-0.5, 0.0, 0.5)]})
    assert supported(node) and tape_for(node, np.dtype(np.float64)) is None


@pytest.mark.parametrize("scene", [
    {"type": "intersection", "children": [  # a lattice is an input at the tree's own frame only
        {"type": "transform", "translate": [0.1, 0, 0], "child": {"type": "gyroid", "period": 0.5}},
        {"type": "sphere", "radius": 1.0}]},
    {"type": "mirror", "axes": ["x"], "child": {"type": "union", "children": [
        {"type": "diamond", "period": 0.5}, {"type": "sphere", "radius": 1.0}]}},
    {"type": "gyroid", "period": 0.5},  # alone: its own evaluators
    {"type": "twist", "child": {"type": "box", "size": [1, 1, 1]}, "rate": 30},
    {"type": "offset", "child": {"type": "sphere", "radius": 1.0},
     "distance": {"field": {"type": "sphere", "radius": 1.0}, "from": [-1, 1], "to": [0.0, 0.1]}},
])
def test_trees_with_other_nodes_keep_the_node_evaluators(scene):
    assert tape_for(sdf.load(scene), np.dtype(np.float64)) is None


def test_a_thickness_graded_lattice_runs_on_the_tape_where_its_map_does():
    """Its sheet is a GRADED_SHEET over the uniform network (an input) and the map's own
    instructions, in float64 tapes; float32 tapes, a graded period and a map with no
    instructions (a blend) keep the lattice an input, on its own evaluators."""
    def gyroid(**keys):
        return {"type": "intersection", "children": [{"type": "gyroid", "period": 0.8, **keys},
                                                     {"type": "sphere", "radius": 0.9}]}

    graded = sdf.load(gyroid(thickness=GRADED_THICKNESS))
    tape = tape_for(graded, np.dtype(np.float64))
    assert tk.GRADED_SHEET in tape.ops[:, 0] and tape.externals[0].thickness == 0.0
    assert tk.GRADED_SHEET not in tape_for(graded, np.dtype(np.float32)).ops[:, 0]
    blend_map = {"field": {"type": "blend", "children": [{"type": "skeleton", "shape": "point", "points": [[0, 0, 0]],
                                                          "radius": 0.5}]}, "from": [0, -1], "to": [0.05, 0.2]}
    for keys in ({"thickness": 0.1, "period": GRADED_THICKNESS | {"to": [0.5, 1.0]}}, {"thickness": blend_map}):
        tape = tape_for(sdf.load(gyroid(**keys)), np.dtype(np.float64))
        assert tk.GRADED_SHEET not in tape.ops[:, 0] and tape.externals[0].graded


@pytest.mark.parametrize("name", ["S2_csg", "S4_gyroid", "graded_gyroid_ball"])
def test_the_benchmark_scenes_mesh_the_same_on_tapes(monkeypatch, name):
    """S2's tree runs on a tape, S4's with its gyroid as an input, the graded gyroid ball's
    with its sheet as GRADED_SHEET; their meshes (sparse and dense: pruned trees, the leaves'
    samples on the grid's axes, the normals) are the node-by-node ones to the last bit."""
    folder = EXAMPLES if name == "graded_gyroid_ball" else DEFAULT_SCENES
    request = json.loads((folder / f"{name}.json").read_text())
    request.setdefault("bounds", {"min": [-1.0] * 3, "max": [1.0] * 3})
    node = sdf.load(request["scene"])
    assert tape_for(node, np.dtype(np.float64)) is not None

    def meshes():
        return [sdf.mesh(node, 40, request["bounds"], method=m) for m in ("sparse", "dense")]

    def both():
        monkeypatch.setattr(gradient_module, "TAPE", point.TAPE)
        return meshes()

    taped, reference = both_paths(monkeypatch, point, both, "TAPE")
    for a, b in zip(taped, reference):
        np.testing.assert_array_equal(a.faces, b.faces)
        _same(a.vertices, b.vertices)
        _same(a.normals, b.normals)


@property_settings(80)
@given(st.one_of(taped_trees, lattice_trees), st.integers(0, 2**32 - 1))
def test_box_bounds_are_sound_and_prune_exactly(scene, seed):
    """The tape's bounds over boxes hold at points inside them, agree with the node-by-node
    bounds, and the children its mask drops leave every value inside the box unchanged."""
    node = flatten(sdf.load(scene))
    rng = np.random.default_rng(seed)
    center, half = rng.uniform(-1.5, 1.5, (40, 3)), rng.uniform(0.01, 0.4, (40, 3))
    mp = pytest.MonkeyPatch()
    try:
        (low, high, mask), (ref_low, ref_high, _) = both_paths(mp, prune, lambda: assess(node, center, half), "TAPE")
    finally:
        mp.undo()
    np.testing.assert_allclose(low, ref_low, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(high, ref_high, rtol=1e-12, atol=1e-12)
    for b in range(len(center)):
        inside = center[b] + half[b] * rng.uniform(-1.0, 1.0, (30, 3))
        values = point.evaluate(node, inside)
        assert np.all(values >= low[b] - 1e-9) and np.all(values <= high[b] + 1e-9)
        if mask is not None and mask[:, b].any():
            _same(point.evaluate(restrict(node, mask[:, b]), inside), values)


def test_a_subclass_with_its_own_evaluator_keeps_it():
    """A node type derived from a taped one may register its own field: no tape for it."""

    @dataclasses.dataclass(frozen=True, eq=False)
    class Doubled(sdf.nodes.Sphere):
        pass

    assert tape_for(Doubled(radius=1.0), np.dtype(np.float64)) is None
    assert tape_for(sdf.nodes.Union(children=(Doubled(radius=1.0), sdf.nodes.Box(size=(1, 1, 1)))),
                    np.dtype(np.float64)) is None
