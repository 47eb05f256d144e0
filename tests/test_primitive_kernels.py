"""Compiled boxes, cylinders and rotations (sdf.eval.primitive_kernels) against the numpy
formulas, to the last bit, both dtypes, with points on the shapes' planes and signed zeros."""

from __future__ import annotations

import numpy as np
import pytest
from jitkit import both_paths

import sdf
from sdf.eval import point, primitive_kernels
from sdf.jit import ENABLED
from sdf.mesh import caps

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")
SCENES = [
    {"type": "box", "size": [1.2, 0.8, 0.5], "center": [0.1, -0.2, 0.0], "rounding": 0.05},
    {"type": "box", "size": [1.0, 1.0, 1.0]},
    {"type": "cylinder", "radius": 0.4, "height": 1.3, "center": [0.0, 0.2, -0.1]},
    {"type": "transform", "rotate": {"euler": [30, 45, 10]}, "translate": [0.2, 0.0, -0.3],
     "child": {"type": "box", "size": [0.5, 0.9, 0.4]}},
    {"type": "transform", "rotate": {"euler": [90, 0, 0]}, "scale": [1.0, 2.0, 0.5],
     "child": {"type": "cylinder", "radius": 0.5, "height": 4.0}},
]


def _points(dtype) -> np.ndarray:
    rng = np.random.default_rng(9)
    p = rng.uniform(-1.2, 1.2, (30000, 3))
    p[:1000] = np.round(p[:1000] * 4) / 4  # on the faces, edges and axes: exact zeros of q
    p[1000:1100] = -0.0
    p[1100:1200, 0] = 0.5
    return p.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s["type"] + str(len(s)))
def test_compiled_primitives_equal_numpy(scene, dtype, monkeypatch):
    node, p = sdf.load(scene), _points(dtype)
    results = both_paths(monkeypatch, point, lambda: sdf.evaluate(node, p, dtype=dtype))
    assert results[0].dtype == results[1].dtype == dtype
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(np.signbit(results[0]), np.signbit(results[1]))


def test_max_and_min_are_numpys_on_zeros_and_nan():
    values = [-0.0, 0.0, 1.0, -1.0, np.nan]
    for a in values:
        for b in values:
            for mine, numpys in ((primitive_kernels._max, np.maximum), (primitive_kernels._min, np.minimum)):
                got, want = mine(a, b), numpys(np.float64(a), np.float64(b))
                assert (np.isnan(got) and np.isnan(want)) or (got == want and np.signbit(got) == np.signbit(want))


def test_snapping_to_the_bounds_equals_numpy(monkeypatch):
    rng = np.random.default_rng(2)
    lo, hi, step = np.array([-1.0, -0.7, 0.0]), np.array([1.0, 0.7, 0.5]), 0.01
    v = rng.uniform(-1.02, 1.02, (20000, 3))
    v[:3000] = np.where(rng.random((3000, 3)) < 0.5, lo, hi) + rng.normal(0, 0.004, (3000, 3))
    v[3000:3100, 2] = -0.0
    results = both_paths(monkeypatch, caps, lambda: caps.snap_to_bounds(v.copy(), lo, hi, step))
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(np.signbit(results[0]), np.signbit(results[1]))
    assert np.all(results[0] >= lo) and np.all(results[0] <= hi)
