"""The compiled blend of short skeletons (sdf.eval.blend_kernels) against the numpy sum of
potentials, to the last bit: every exact kernel, constant and varying radii, weights that carve,
both dtypes."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from jitkit import both_paths

import sdf
from sdf.eval import blend_kernels, point, prune
from sdf.jit import ENABLED

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")


def _blend(rng, count: int, kernels) -> dict:
    children = []
    for i in range(count):
        shape = ("point", "segment", "polyline")[i % 3]
        size = {"point": 1, "segment": 2, "polyline": 5}[shape]
        radius = float(rng.uniform(0.05, 0.2)) if i % 2 else [float(r) for r in rng.uniform(0.05, 0.2, size)]
        children.append({"type": "skeleton", "shape": shape, "radius": radius,
                         "points": rng.uniform(-0.8, 0.8, (size, 3)).round(4).tolist(),
                         "kernel": kernels[i % len(kernels)], "falloff": float(rng.uniform(1.5, 3.0)),
                         "weight": -0.4 if i % 7 == 3 else 1.0})
    return {"type": "blend", "iso": 0.4, "children": children}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("kernels", [("wyvill",), ("soft_object",), ("metaball",),
                                     ("wyvill", "metaball", "soft_object")])
def test_fused_blend_equals_the_numpy_sum(dtype, kernels, monkeypatch):
    rng = np.random.default_rng(len(kernels) * 10 + len(kernels[0]))
    node = sdf.load(_blend(rng, 40, kernels))
    assert blend_kernels.fusible(node)
    p = rng.uniform(-1.2, 1.2, (30000, 3)).astype(dtype)
    values = both_paths(monkeypatch, point, lambda: sdf.evaluate(node, p, dtype=dtype))
    assert values[0].dtype == values[1].dtype == dtype
    np.testing.assert_array_equal(values[0], values[1])


def test_blinn_and_long_polylines_stay_on_numpy():
    rng = np.random.default_rng(1)
    assert not blend_kernels.fusible(sdf.load(_blend(rng, 6, ("blinn", "wyvill"))))
    long = _blend(rng, 4, ("wyvill",))
    long["children"][0] = {"type": "skeleton", "shape": "polyline", "radius": 0.1,
                           "points": rng.uniform(-0.8, 0.8, (20, 3)).tolist()}
    assert not blend_kernels.fusible(sdf.load(long))


@pytest.mark.parametrize("kernels", [("wyvill",), ("wyvill", "metaball", "soft_object")])
def test_fused_blend_bounds_equal_the_numpy_assess(kernels, monkeypatch):
    rng = np.random.default_rng(21)
    node = sdf.load(_blend(rng, 30, kernels))
    center = rng.uniform(-1.2, 1.2, (4000, 3))
    half = np.repeat(rng.uniform(0.005, 0.3, (4000, 1)), 3, axis=1)
    results = both_paths(monkeypatch, prune, lambda: prune.assess(node, center, half))
    for got, want in zip(*results):
        np.testing.assert_array_equal(got, want)
    assert 0 < results[0][2].mean() < 1  # some children pruned, some kept


@pytest.mark.parametrize("kernels", [("wyvill",), ("soft_object",), ("metaball",),
                                     ("wyvill", "metaball", "soft_object")])
def test_fused_blend_gradient_equals_the_numpy_rule(kernels, monkeypatch):
    """The one-pass value and gradient: the value bit for bit the field's, the gradient the numpy
    rule's (sdf.eval.gradient, child after child) to rounding."""
    rng = np.random.default_rng(len(kernels) + 40)
    node = sdf.load(_blend(rng, 40, kernels))
    p = rng.uniform(-1.2, 1.2, (30000, 3))
    module = importlib.import_module("sdf.eval.gradient")
    (f_fast, g_fast), (f_ref, g_ref) = both_paths(monkeypatch, module, lambda: module.value_gradient(node, p))
    np.testing.assert_array_equal(f_fast, f_ref)
    np.testing.assert_array_equal(f_fast, sdf.evaluate(node, p))
    np.testing.assert_allclose(g_fast, g_ref, rtol=1e-12, atol=1e-12)
    assert (np.abs(g_ref).sum(axis=1) > 0).mean() > 0.2  # many points inside some support
