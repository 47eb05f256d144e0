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
    yield "S2 with its faces on grid planes", sdf.load(request["scene"]), 32, _faces_on_grid_planes(32)
    yield "gyroid tile", sdf.load({"type": "gyroid", "period": 1}), 32, {"min": [-1, -0.7, -0.5],
                                                                         "max": [1, 0.7, 0.5]}
    for seed in (1, 6, 14, 18, 42):
        yield f"seed {seed}", sdf.load(sharp_scene(seed)), 32, None


def _faces_on_grid_planes(resolution: int) -> dict:
    """Bounds that put S2's box faces (±0.75) exactly on grid planes: its own bounds plus 3 whole
    cells (the default margin is 3.5 cells, which keeps such faces between samples)."""
    margin = 1.5 * 3 / (resolution - 6)
    return {"min": [-0.75 - margin] * 3, "max": [0.75 + margin] * 3}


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


@pytest.mark.parametrize("case", list(_cases())[:3], ids=lambda c: c[0])
def test_meshes_on_many_threads_equal_one_thread(case, monkeypatch):
    """Every pass dual runs in chunks on threads (the QEF, the edges' zeros and gradients, the
    star proofs, the crossing tests), cut into chunks of 64 items on three threads, gives the
    one-thread mesh bit for bit."""
    _, node, resolution, bounds = case
    run = dual_kernels.in_parallel
    monkeypatch.setattr(dual_kernels, "THREADS", 1)
    single = sdf.mesh(node, resolution, bounds, extractor="dual")
    monkeypatch.setattr(dual_kernels, "THREADS", 3)
    monkeypatch.setattr(dual_kernels, "in_parallel", lambda fn, n, *args, least=64: run(fn, n, *args, least=least))
    threaded = sdf.mesh(node, resolution, bounds, extractor="dual")
    for name in ("vertices", "faces", "normals"):
        assert np.array_equal(getattr(threaded, name), getattr(single, name)), name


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


def test_exact_zeros_are_decided_by_the_kernel(monkeypatch):
    """With S2's box faces on grid planes, its mesh is full of exactly coplanar and collinear
    points (on axis planes and off them): the kernel decides every such pair exactly, none is
    left to the numpy path, and that path agrees."""
    request = json.loads(S2.read_text())
    mesh = sdf.mesh(sdf.load(request["scene"]), 48, _faces_on_grid_planes(48), extractor="dual")
    vertices, faces = mesh.vertices, mesh.faces.astype(np.int64)
    pairs = crossing.candidate_pairs(vertices, faces)
    left = []
    with monkeypatch.context() as m:
        m.setattr(crossing, "_meet", lambda X, f, p: left.append(len(p)) or np.zeros(len(p), dtype=bool))
        compiled = crossing.pairs_intersect(vertices, faces, pairs)
    assert left == [0]
    with monkeypatch.context() as m:
        _numpy_path(m)
        zeros = []
        exact = crossing._orient3d_exact
        def counted(*points):
            signs = exact(*points)
            zeros.append(int((signs == 0).sum()))
            return signs

        m.setattr(crossing, "_orient3d_exact", counted)
        reference = crossing.pairs_intersect(vertices, faces, pairs)
    assert sum(zeros) > 1000 and np.array_equal(compiled, reference)


def _orient3d_by_fractions(a, b, c, d) -> int:
    from fractions import Fraction
    rows = [[Fraction(x) - Fraction(y) for x, y in zip(p, d)] for p in (a, b, c)]
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = rows
    det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
    return (det > 0) - (det < 0)


def test_exact_orient3d_kernel_matches_fractions():
    """Parallelograms off the axes (exactly coplanar, which the filter cannot prove), the same
    an ulp off their plane, near-coplanar points of very different magnitudes, and points the
    kernel leaves to numpy (out of its range): its signs are the exact ones (Python's fractions)."""
    rng = np.random.default_rng(5)
    points = []
    for _ in range(300):
        a, u, w = rng.uniform(-1, 1, 3), rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.05, 0.05, 3)
        u, w = np.round(u * 2 ** 20) / 2 ** 20, np.round(w * 2 ** 20) / 2 ** 20  # exact sums
        a = np.round(a * 2 ** 30) / 2 ** 30
        b, c, d = a + u, a + w, a + u + w
        points += [(a, b, c, d), (a, b, c, np.nextafter(d, d + 1))]
        scale = 2.0 ** rng.integers(-20, 20)
        points.append((a * scale, b, c / scale, d))
        points.append((a * 1e-40, b * 1e-40, c * 1e-40, d * 1e-40))  # out of the kernel's range
    X = np.array([p for row in points for p in row])
    signs, unsure = [], 0
    for r in range(len(points)):
        sign = dual_kernels._orient_sign(X, 4 * r, 4 * r + 1, 4 * r + 2, 4 * r + 3)
        if sign == dual_kernels.UNSURE:  # out of the kernel's range: the numpy path's exact sign
            sign, unsure = crossing.orient3d(*(X[4 * r + i][None] for i in range(4)))[0], unsure + 1
        signs.append(sign)
    exact = np.array([_orient3d_by_fractions(*p) for p in points])
    assert np.array_equal(signs, exact) and unsure > 0
    assert (exact == 0).sum() > 200 and (exact != 0).sum() > 200


def _orient2d_by_fractions(a, b, c) -> int:
    from fractions import Fraction
    (ax, ay), (bx, by), (cx, cy) = ((Fraction(x), Fraction(y)) for x, y in (a, b, c))
    det = (ax - cx) * (by - cy) - (ay - cy) * (bx - cx)
    return (det > 0) - (det < 0)


def test_exact_orient2d_kernel_matches_fractions():
    """Collinear points off the axes (exact zeros the filter cannot prove), points an ulp off
    such lines, and coordinates of very different magnitudes: the kernel's expansion sign is
    the exact sign (Python's fractions) and crossing.orient2d's."""
    rng = np.random.default_rng(11)
    rows = []
    for _ in range(400):
        a, step = rng.uniform(-1, 1, 2), rng.uniform(-0.05, 0.05, 2)
        i, j = rng.integers(1, 40, 2)
        b, c = a + i * step, a + (i + j) * step  # collinear in exact arithmetic only sometimes
        rows.append((a, b, c))
        rows.append((a, np.nextafter(b, b + 1), c))
        scale = 2.0 ** rng.integers(-30, 30)
        rows.append((a * scale, b, c / scale))
        k = rng.integers(0, 3)
        rows.append((np.array([0.125, 0.25]) * k, np.array([0.375, 0.75]) * k, np.array([0.5, 1.0])))
    a, b, c = (np.array([r[n] for r in rows]) for n in range(3))
    compiled = np.array([dual_kernels._orient2_exact(p[0], p[1], q[0], q[1], r[0], r[1]) for p, q, r in rows])
    exact = np.array([_orient2d_by_fractions(*r) for r in rows])
    assert np.array_equal(compiled, exact) and np.array_equal(crossing.orient2d(a, b, c), exact)
    assert (exact == 0).sum() > 100 and (exact != 0).sum() > 100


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


def test_qef_kernels_on_threads_equal_one_thread(monkeypatch):
    """The QEF's sums and solve split over threads (chunks of groups, and of the rows sorted by
    group) give the one-thread answer bit for bit; rows out of group order are refused."""
    rng = np.random.default_rng(5)
    groups = 120_000  # past in_parallel's smallest chunk, twice
    group = np.sort(rng.integers(0, groups, 4 * groups))
    edges = rng.integers(0, 300_000, len(group))
    edge_pos, edge_normals = rng.normal(size=(300_000, 3)), rng.normal(size=(300_000, 3))
    edge_normals /= np.linalg.norm(edge_normals, axis=1, keepdims=True)
    origin = rng.normal(size=(groups, 3))
    own = rng.uniform(size=len(group)) < 0.8
    low, high = np.full((groups, 3), 1e-3), np.full((groups, 3), 1 - 1e-3)

    def solve():
        sums = dual_kernels.qef_sums_at(edge_pos, edge_normals, edges, np.arange(len(group)), group, origin, 0.01,
                                        groups, own)
        return sums, dual_kernels.qef_solve(*sums, low, high, dual.SINGULAR_CUTOFF ** 2, dual.REGULARISE,
                                            dual.JACOBI_SWEEPS, dual.DESCENT_SWEEPS)

    monkeypatch.setattr(dual_kernels, "THREADS", 2)
    threaded = solve()
    monkeypatch.setattr(dual_kernels, "THREADS", 1)
    single = solve()
    for a, b in zip((*threaded[0], *threaded[1]), (*single[0], *single[1])):
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8))  # NaNs of empty groups included
    assert 1_000 < single[1][1].sum() < groups
    with pytest.raises(ValueError, match="sorted by group"):
        dual_kernels.qef_sums_at(edge_pos, edge_normals, edges, np.arange(len(group)), group[::-1].copy(), origin,
                                 0.01, groups, own)
