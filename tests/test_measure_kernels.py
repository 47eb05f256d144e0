"""A mesh's compiled face measures (sdf.mesh.measure_kernels) against the numpy reference, to the
last bit: per-face areas and triple products, and so the area and the volume."""

from __future__ import annotations

import numpy as np
import pytest
from jitkit import both_paths

import sdf
from sdf.jit import ENABLED
from sdf.mesh import indexed

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba not installed or SDF_JIT=0")


@pytest.mark.parametrize("scene", [{"type": "sphere", "radius": 1.0},
                                   {"type": "box", "size": [1.0, 0.5, 0.25], "center": [0.3, -0.2, 0.1]}])
def test_compiled_measures_equal_numpy(scene, monkeypatch):
    mesh = sdf.mesh(sdf.load(scene), 40)
    def measures():
        fresh = indexed.Mesh(vertices=mesh.vertices, faces=mesh.faces, normals=mesh.normals)
        return (*fresh._face_measures, fresh.area, fresh.volume)

    results = both_paths(monkeypatch, indexed, measures)
    for got, want in zip(*results):
        np.testing.assert_array_equal(got, want)
    volume = results[0][3]
    assert abs(volume - (4 / 3 * np.pi if scene["type"] == "sphere" else 0.125)) < 0.02
