"""Analytic gradients (sdf.gradient) against central differences and the field itself."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sdf
from sdf.eval.gradient import central_difference, value_gradient
from tests import trees

PROPERTY = trees.property_settings(60)
WITH_FIXTURE = settings(PROPERTY, suppress_health_check=[*PROPERTY.suppress_health_check,
                                                         HealthCheck.function_scoped_fixture])
EVALUATION = importlib.import_module("sdf.eval.point")  # the module (sdf.evaluate is the function)


def _analytic_tree():
    """Trees of nodes that have analytic rules (no warps, skeletons, blends or repeats): every
    gradient is analytic, so a mistake in a rule shows against fine central differences."""
    def extend(children):
        two = st.lists(children, min_size=2, max_size=4)
        smooth = st.sampled_from([0.0, 0.0, 0.1, 0.3])
        return st.one_of(
            *[st.builds(lambda c, k, t=t: {"type": t, "children": c, "smooth": k}, two, smooth)
              for t in ("union", "intersection", "difference")],
            st.builds(lambda c, t: {"type": "shell", "child": c, "thickness": t}, children,
                      st.floats(0.02, 0.3)),
            st.builds(lambda c, d: {"type": "offset", "child": c, "distance": d}, children,
                      st.floats(-0.1, 0.3)),
            st.builds(lambda a, b, t: {"type": "morph", "children": [a, b], "t": t}, children, children,
                      st.floats(0, 1)),
            st.builds(lambda c: {"type": "complement", "child": c}, children),
            st.builds(lambda c, a: {"type": "mirror", "child": c, "axes": a}, children,
                      st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)),
            st.builds(lambda c, t, r, s: {"type": "transform", "child": c, "translate": t,
                                          **({"rotate": r} if r else {}), "scale": s},
                      children, trees.vec, st.one_of(st.none(), trees.rotation),
                      st.one_of(trees.size.map(lambda x: 0.5 + x),
                                trees.sizes.map(lambda v: [0.4 + x for x in v]))),
        )
    return st.recursive(st.one_of(trees.exact_primitives, trees.lattice, trees.plane), extend, max_leaves=6)


@pytest.fixture
def exact_lattice_trig(monkeypatch):
    """float64 lattice trig: fine central differences need a field without float32 rounding."""
    monkeypatch.setattr(EVALUATION, "LATTICE_TRIG_DTYPE", np.float64)


@WITH_FIXTURE
@given(_analytic_tree(), st.integers(0, 2**16))
def test_analytic_gradient_matches_central_differences(exact_lattice_trig, scene, seed):
    node = sdf.load(scene)
    p = np.random.default_rng(seed).uniform(-2.0, 2.0, (1500, 3))
    values, grads = value_gradient(node, p)
    np.testing.assert_array_equal(values, sdf.evaluate(node, p))  # the value is the field's own
    fine, finer = central_difference(node, p, 1e-6), central_difference(node, p, 5e-7)
    # off kinks (boolean switches, edges), and farther from them than the step of the central
    # differences that nodes without an analytic rule (cones, ellipsoids) fall back to
    coarse = central_difference(node, p, 2e-4)
    smooth = (np.linalg.norm(fine - finer, axis=1) < 1e-5) & (np.linalg.norm(fine - coarse, axis=1) < 2e-5)
    assert smooth.mean() > 0.8
    np.testing.assert_allclose(grads[smooth], fine[smooth], atol=2e-4)


@PROPERTY
@given(trees.bounded_trees(), st.integers(0, 2**16))
def test_every_tree_gets_a_gradient_with_its_own_values(scene, seed):
    """Nodes without analytic rules fall back to central differences of their subtree."""
    node = sdf.load(scene)
    p = np.random.default_rng(seed).uniform(-2.0, 2.0, (500, 3))
    values, grads = value_gradient(node, p, 1e-4)
    np.testing.assert_array_equal(values, sdf.evaluate(node, p))
    assert np.isfinite(grads).all()
    coarse = central_difference(node, p, 1e-4)
    agree = np.linalg.norm(grads - coarse, axis=1) < 1e-3
    assert agree.mean() > 0.9


def test_gradient_of_a_union_of_many_capsules_is_the_nearest_capsules():
    rng = np.random.default_rng(3)
    children = [{"type": "capsule", "a": a.tolist(), "b": b.tolist(), "radius": 0.05}
                for a, b in zip(rng.uniform(-1, 1, (50, 3)), rng.uniform(-1, 1, (50, 3)))]
    node = sdf.load({"type": "union", "children": children})
    p = rng.uniform(-1, 1, (3000, 3))
    _, grads = value_gradient(node, p)
    fine = central_difference(node, p, 1e-7)
    smooth = np.linalg.norm(fine - central_difference(node, p, 5e-8), axis=1) < 1e-4
    np.testing.assert_allclose(grads[smooth], fine[smooth], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(grads, axis=1), 1.0, atol=1e-9)


def _mixed_blend(rng) -> dict:
    """A blend of skeletons of every kernel, constant and varying radii, one carving, and two
    primitives that enter through the blend's own kernel."""
    children = []
    for i, kernel in enumerate(("wyvill", "soft_object", "metaball", "blinn") * 3):
        size = (1, 2, 4)[i % 3]
        radius = 0.15 if i % 2 else rng.uniform(0.05, 0.2, size).round(3).tolist()
        children.append({"type": "skeleton", "shape": ("point", "segment", "polyline")[i % 3],
                         "points": rng.uniform(-0.8, 0.8, (size, 3)).round(3).tolist(), "radius": radius,
                         "kernel": kernel, "falloff": 2.0 + 0.1 * i, "weight": -0.3 if i == 5 else 1.0})
    children += [{"type": "sphere", "radius": 0.3, "center": [0.2, -0.1, 0.0]},
                 {"type": "box", "size": [0.5, 0.3, 0.4], "center": [-0.3, 0.2, 0.1]}]
    return {"type": "blend", "kernel": "soft_object", "children": children}


@pytest.mark.parametrize("fused", [True, False], ids=["skeletons only", "with primitives"])
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_blend_gradient_is_analytic(fused, compiled, monkeypatch):
    """A blend's gradient (Σ level·w·k'(u)·∇u) matches fine central differences where the field
    is smooth; its value is the field's own, bit for bit."""
    monkeypatch.setattr(importlib.import_module("sdf.eval.gradient"), "JIT", compiled)
    rng = np.random.default_rng(8)
    scene = _mixed_blend(rng)
    if fused:
        scene["children"] = [c for c in scene["children"] if c.get("kernel") not in ("blinn", None)]
    node = sdf.load(scene)
    p = rng.uniform(-1.0, 1.0, (4000, 3))
    values, grads = value_gradient(node, p)
    np.testing.assert_array_equal(values, sdf.evaluate(node, p))
    fine, finer = central_difference(node, p, 1e-6), central_difference(node, p, 5e-7)
    smooth = np.linalg.norm(fine - finer, axis=1) < 1e-6  # off the skeletons' switches of segment
    assert smooth.mean() > 0.95
    np.testing.assert_allclose(grads[smooth], fine[smooth], atol=1e-6)
    assert np.abs(grads).max() > 0.5  # the test points reach the blend's surface
