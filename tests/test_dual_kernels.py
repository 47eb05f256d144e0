"""The dual extractor's compiled path (sdf.mesh.dual_kernels) gives its numpy path's meshes to the
last bit, and its kernels their references' answers."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest
from test_self_intersection import sharp_scene

import sdf
from sdf.jit import ENABLED
from sdf.mesh import dual_kernels

dual = importlib.import_module("sdf.mesh.dual")
crossing = importlib.import_module("sdf.mesh.crossing")

pytestmark = pytest.mark.skipif(not ENABLED, reason="numba off (SDF_JIT=0): nothing compiled to compare")
S2 = Path(sdf.__file__).parent / "bench" / "scenes" / "S2_csg.json"


def _numpy_path(monkeypatch):
    monkeypatch.setattr(dual, "ENABLED", False)
    monkeypatch.setattr(crossing, "ENABLED", False)


def _cases():
    request = json.loads(S2.read_text())
    yield "S2", sdf.load(request["scene"]), 40, request["bounds"]
    yield "gyroid tile", sdf.load({"type": "gyroid", "period": 1}), 32, {"min": [-1, -0.7, -0.5],
                                                                         "max": [1, 0.7, 0.5]}
    for seed in (1, 6, 14, 18, 42):
        yield f"seed {seed}", sdf.load(sharp_scene(seed)), 32, None


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[0])
def test_compiled_meshes_equal_the_numpy_ones_bit_for_bit(case, monkeypatch):
    _, node, resolution, bounds = case
    compiled = sdf.mesh(node, resolution, bounds, extractor="dual")
    with monkeypatch.context() as m:
        _numpy_path(m)
        reference = sdf.mesh(node, resolution, bounds, extractor="dual")
    assert len(compiled.faces)
    for name in ("vertices", "faces", "normals"):
        assert np.array_equal(getattr(compiled, name), getattr(reference, name)), name


def _mesh():
    request = json.loads(S2.read_text())
    mesh = sdf.mesh(sdf.load(request["scene"]), 24, request["bounds"], extractor="dual")
    return mesh.vertices, mesh.faces.astype(np.int64)


def test_star_proofs_match_embedded_stars():
    vertices, faces = _mesh()
    wanted = np.ones(len(vertices), dtype=bool)
    wanted[::3] = False
    proven = dual_kernels.star_proven(vertices, faces, wanted)
    assert np.array_equal(proven[wanted], crossing.embedded_stars(vertices, faces)[wanted])
    assert proven[~wanted].all()


def test_pairs_intersect_compiled_equals_numpy(monkeypatch):
    """Pairs of faces near each other, and the same pairs with one triangle folded onto the
    other's plane (coplanar, touching: the exact path's cases)."""
    vertices, faces = _mesh()
    pairs = crossing.candidate_pairs(vertices, faces)
    folded = vertices.copy()
    folded[faces[pairs[::7, 1], 0]] = vertices[faces[pairs[::7, 0], 0]]  # shared points, by position
    for v in (vertices, folded):
        compiled = crossing.pairs_intersect(v, faces, pairs)
        with monkeypatch.context() as m:
            _numpy_path(m)
            reference = crossing.pairs_intersect(v, faces, pairs)
        assert np.array_equal(compiled, reference)
    assert reference.any()


def test_degenerate_faces_compiled_equals_numpy(monkeypatch):
    vertices, faces = _mesh()
    faces = np.concatenate([faces, faces[:5, [0, 0, 1]]])  # repeated vertices
    vertices = np.concatenate([vertices, vertices[faces[:3, :1]].reshape(-1, 3) * (1 + 1e-12)])
    faces = np.concatenate([faces, faces[:3, :2].copy()[:, [0, 1, 1]]])
    faces[-3:, 2] = np.arange(len(vertices) - 3, len(vertices))  # slivers: near-zero area
    compiled = dual._degenerate(vertices, faces)
    with monkeypatch.context() as m:
        _numpy_path(m)
        reference = dual._degenerate(vertices, faces)
    assert np.array_equal(compiled, reference) and reference[-8:].all()


def test_qef_solve_compiled_equals_numpy(monkeypatch):
    """Random, rank-deficient (flat, edge) and zero quadrics, boxes that clip some of them, the
    mass point of all rows or of some (``own``): the same points and clamped flags."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=(400, 4, 3))
    n[100:200, 1:] = n[100:200, :1]  # one normal: a flat patch
    n[200:300, 2:] = n[200:300, 1:2]  # two: an edge
    n[300:320] = 0.0  # no gradient at all
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-300)
    p = rng.uniform(-0.5, 1.5, size=(400, 4, 3))
    group = np.repeat(np.arange(400), 4)
    points, normals = p.reshape(-1, 3), n.reshape(-1, 3)
    low, high = np.full((400, 3), 1e-3), np.full((400, 3), 1 - 1e-3)
    low[::3] -= 1
    own = rng.uniform(size=len(group)) < 0.7
    own[::4] = True  # every group has one
    for mass_rows in (None, own):
        compiled = dual.qef_points(points, normals, group, 400, low, high, mass_rows)
        with monkeypatch.context() as m:
            _numpy_path(m)
            with np.errstate(all="ignore"):
                reference = dual.qef_points(points, normals, group, 400, low, high, mass_rows)
        assert np.array_equal(compiled[0], reference[0], equal_nan=True)
        assert np.array_equal(compiled[1], reference[1]) and 50 < reference[1].sum() < 390
    w, v = dual.eigen_sym3(np.einsum("gki,gkj->gij", n, n))
    assert np.allclose(np.einsum("gij,gj,gkj->gik", v, w, v), np.einsum("gki,gkj->gij", n, n), atol=1e-12)
