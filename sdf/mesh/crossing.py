"""Exact triangle–triangle intersection: which triangles of a mesh cross or touch each other.

A closed mesh must not intersect itself (SPEC 6.4): two triangles may share an edge or a vertex
and nothing else. This module decides that exactly for float64 vertices: every decision is the
sign of an orientation determinant (orient3d, or orient2d in a coordinate plane for coplanar
pairs), computed in floating point with Shewchuk's static error bound and, where the bound cannot
decide the sign, again in exact integer arithmetic (the floats scaled by one power of two). Touching counts as
intersecting; sharing a vertex or an edge (by index) does not, unless the triangles overlap beyond
it (a fold, or an edge that passes through the other triangle).

``self_intersections(vertices, faces)`` finds candidate pairs with a uniform grid of the
triangles' bounding boxes and returns the pairs that intersect; ``pairs_intersect`` tests given
pairs (the marching-cubes fix tests the triangles of each cell against each other).
"""

from __future__ import annotations

import numpy as np

from sdf.jit import ENABLED
from sdf.mesh import dual_kernels

_EPS = np.finfo(np.float64).eps / 2  # Shewchuk's epsilon: half an ulp of 1
_O3_BOUND = (7.0 + 56.0 * _EPS) * _EPS
_O2_BOUND = (3.0 + 16.0 * _EPS) * _EPS


def _exact_integers(*arrays: np.ndarray) -> list[np.ndarray]:
    """The arrays' floats as Python integers (object arrays), all scaled by one power of two, so
    that sums and products of them are exact."""
    mantissas, exponents = zip(*(np.frexp(a) for a in arrays))
    shift = [e.astype(np.int64) - 53 for e in exponents]
    scale = -min(int(s.min()) for s in shift)
    return [(np.ldexp(m, 53).astype(np.int64).astype(object) << (s + scale).astype(object))
            for m, s in zip(mantissas, shift)]


def _sign(values: np.ndarray) -> np.ndarray:
    return (values > 0).astype(np.int8) - (values < 0).astype(np.int8)


def _on_axis_plane(first: np.ndarray, *others: np.ndarray) -> np.ndarray:
    """Rows whose points all share one coordinate exactly: their orientation is exactly 0 (a
    column of zero differences), with no exact arithmetic (a box's faces on a grid plane)."""
    same = np.ones(first.shape, dtype=bool)
    for other in others:
        same &= other == first
    return same.any(axis=1)


def _orient3d_exact(a, b, c, d) -> np.ndarray:
    sign = np.zeros(len(a), dtype=np.int8)
    rest = np.flatnonzero(~_on_axis_plane(d, a, b, c))
    if len(rest):
        a, b, c, d = _exact_integers(a[rest], b[rest], c[rest], d[rest])
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = ((p - d).T for p in (a, b, c))
        sign[rest] = _sign(ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx))
    return sign


def orient3d(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, exact: bool = True) -> np.ndarray:
    """Exact sign (−1, 0, 1) of det[a − d, b − d, c − d] for rows of points (N, 3); with
    ``exact=False``, 0 wherever the floating-point filter cannot decide the sign."""
    ad, bd, cd = a - d, b - d, c - d
    m1 = bd[:, 1] * cd[:, 2] - bd[:, 2] * cd[:, 1]
    m2 = bd[:, 0] * cd[:, 2] - bd[:, 2] * cd[:, 0]
    m3 = bd[:, 0] * cd[:, 1] - bd[:, 1] * cd[:, 0]
    det = ad[:, 0] * m1 - ad[:, 1] * m2 + ad[:, 2] * m3
    perm = (np.abs(ad[:, 0]) * (np.abs(bd[:, 1] * cd[:, 2]) + np.abs(bd[:, 2] * cd[:, 1]))
            + np.abs(ad[:, 1]) * (np.abs(bd[:, 0] * cd[:, 2]) + np.abs(bd[:, 2] * cd[:, 0]))
            + np.abs(ad[:, 2]) * (np.abs(bd[:, 0] * cd[:, 1]) + np.abs(bd[:, 1] * cd[:, 0])))
    sign = np.sign(det).astype(np.int8)
    unsure = np.flatnonzero(np.abs(det) <= _O3_BOUND * perm)
    if not exact:
        sign[unsure] = 0
    elif len(unsure):
        sign[unsure] = _orient3d_exact(a[unsure], b[unsure], c[unsure], d[unsure])
    return sign


def orient2d(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact sign of det[a − c, b − c] for rows of 2-D points (N, 2)."""
    left = (a[:, 0] - c[:, 0]) * (b[:, 1] - c[:, 1])
    right = (a[:, 1] - c[:, 1]) * (b[:, 0] - c[:, 0])
    det = left - right
    sign = np.sign(det).astype(np.int8)
    unsure = np.flatnonzero(np.abs(det) <= _O2_BOUND * (np.abs(left) + np.abs(right)))
    collinear = _on_axis_plane(c[unsure], a[unsure], b[unsure])
    sign[unsure[collinear]] = 0
    unsure = unsure[~collinear]
    if len(unsure):
        (ax, ay), (bx, by), (cx, cy) = (p.T for p in _exact_integers(a[unsure], b[unsure], c[unsure]))
        sign[unsure] = _sign((ax - cx) * (by - cy) - (ay - cy) * (bx - cx))
    return sign


def _drop_axis(a, b, c) -> np.ndarray:
    """For each triangle, the axis along which its normal is largest (projecting along it keeps
    the triangle non-degenerate)."""
    return np.argmax(np.abs(np.cross(b - a, c - a)), axis=1)


def _project(points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]
    return np.take_along_axis(points, keep, axis=1)


def _segments_meet_2d(p, q, a, b) -> np.ndarray:
    """Closed 2-D segments pq and ab share a point."""
    d1, d2 = orient2d(p, q, a), orient2d(p, q, b)
    d3, d4 = orient2d(a, b, p), orient2d(a, b, q)
    straddle = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    collinear = (d1 == 0) & (d2 == 0)
    lo1, hi1 = np.minimum(p, q), np.maximum(p, q)
    lo2, hi2 = np.minimum(a, b), np.maximum(a, b)
    boxes = np.all((lo1 <= hi2) & (lo2 <= hi1), axis=1)
    return straddle & (~collinear | boxes)


def _inside_2d(p, a, b, c) -> np.ndarray:
    o1, o2, o3 = orient2d(a, b, p), orient2d(b, c, p), orient2d(c, a, p)
    return ((o1 >= 0) & (o2 >= 0) & (o3 >= 0)) | ((o1 <= 0) & (o2 <= 0) & (o3 <= 0))


def segment_meets_triangle(p, q, a, b, c) -> np.ndarray:
    """Closed segment pq and closed triangle abc share a point (rows of (N, 3) points)."""
    out = np.zeros(len(p), dtype=bool)
    if not len(p):
        return out
    sp, sq = orient3d(a, b, c, p), orient3d(a, b, c, q)
    coplanar = (sp == 0) & (sq == 0)
    cross = np.flatnonzero((sp * sq <= 0) & ~coplanar)
    if len(cross):
        P, Q, A, B, C = (x[cross] for x in (p, q, a, b, c))
        s1, s2, s3 = orient3d(P, Q, A, B), orient3d(P, Q, B, C), orient3d(P, Q, C, A)
        out[cross] = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    flat = np.flatnonzero(coplanar)
    if len(flat):
        axis = _drop_axis(a[flat], b[flat], c[flat])
        P, Q, A, B, C = (_project(x[flat], axis) for x in (p, q, a, b, c))
        out[flat] = (_inside_2d(P, A, B, C) | _inside_2d(Q, A, B, C) | _segments_meet_2d(P, Q, A, B)
                     | _segments_meet_2d(P, Q, B, C) | _segments_meet_2d(P, Q, C, A))
    return out


def pairs_intersect(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """For each pair (i, j) of face indices, whether the two triangles meet anywhere beyond the
    vertices they share by index (see the module's docstring). ``pairs`` is (N, 2)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    X = vertices
    # Most pairs have one triangle strictly on one side of the other's plane (but for shared
    # vertices, which lie on both planes): those cannot meet beyond what they share.
    if ENABLED:  # on threads: each chunk of pairs writes its own rows
        apart = np.zeros(len(pairs), dtype=bool)
        dual_kernels.in_parallel(dual_kernels.apart_in_range, len(pairs), X, faces, pairs, apart)
    else:
        apart = np.zeros(len(pairs), dtype=bool)
        f1, f2 = faces[pairs[:, 0]], faces[pairs[:, 1]]
        in2 = (f1[:, :, None] == f2[:, None, :]).any(axis=2)  # (N, 3): vertex k of f1 is in f2
        in1 = (f2[:, :, None] == f1[:, None, :]).any(axis=2)
        for s, t, in_t in ((f1, f2, in2), (f2, f1, in1)):
            side = np.stack([orient3d(X[t[:, 0]], X[t[:, 1]], X[t[:, 2]], X[s[:, k]], exact=False)
                             for k in range(3)], axis=1)  # 0 where unsure: not apart, tested below
            positive, negative = (side > 0) | in_t, (side < 0) | in_t  # a shared vertex is on the plane
            apart |= (in2.sum(axis=1) < 2) & (np.all(positive, axis=1) | np.all(negative, axis=1))
    out = np.zeros(len(pairs), dtype=bool)
    near = np.flatnonzero(~apart)
    if ENABLED:  # the pairs the floating-point filter decides, then the rest exactly
        decided = np.empty(len(near), dtype=np.int8)
        dual_kernels.in_parallel(dual_kernels.meet_in_range, len(near), X, faces, pairs[near], decided)
        out[near] = decided == 1
        near = near[decided < 0]
    out[near] = _meet(X, faces, pairs[near])
    return out


def _meet(X: np.ndarray, faces: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``pairs_intersect`` for pairs that its plane-side filter did not settle. Triangles whose
    bounding boxes are apart do not meet: that settles degenerate ones too (a triangle whose
    corners lie on a line has no plane to project along)."""
    corners1, corners2 = X[faces[pairs[:, 0]]], X[faces[pairs[:, 1]]]
    apart = ((corners1.max(axis=1) < corners2.min(axis=1))
             | (corners2.max(axis=1) < corners1.min(axis=1))).any(axis=1)
    out = np.zeros(len(pairs), dtype=bool)
    near = np.flatnonzero(~apart)
    out[near] = _meet_near(X, faces, pairs[near])
    return out


def _meet_near(X: np.ndarray, faces: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``_meet`` for pairs whose bounding boxes meet."""
    f1, f2 = faces[pairs[:, 0]], faces[pairs[:, 1]]
    in2 = (f1[:, :, None] == f2[:, None, :]).any(axis=2)  # (N, 3): vertex k of f1 is in f2
    in1 = (f2[:, :, None] == f1[:, None, :]).any(axis=2)
    shared = in2.sum(axis=1)
    out = shared == 3
    none = np.flatnonzero(shared == 0)
    if len(none):
        t1, t2 = f1[none], f2[none]
        hit = np.zeros(len(none), dtype=bool)
        for s, t in ((t1, t2), (t2, t1)):
            for k in range(3):
                hit |= segment_meets_triangle(X[s[:, k]], X[s[:, (k + 1) % 3]], X[t[:, 0]], X[t[:, 1]],
                                              X[t[:, 2]])
        out[none] = hit
    one = np.flatnonzero(shared == 1)
    if len(one):
        rows = np.arange(len(one))
        k1, k2 = np.argmax(in2[one], axis=1), np.argmax(in1[one], axis=1)
        t1, t2 = f1[one], f2[one]
        a, b = t1[rows, (k1 + 1) % 3], t1[rows, (k1 + 2) % 3]  # the edge of t1 away from the shared vertex
        c, d = t2[rows, (k2 + 1) % 3], t2[rows, (k2 + 2) % 3]
        out[one] = (segment_meets_triangle(X[a], X[b], X[t2[:, 0]], X[t2[:, 1]], X[t2[:, 2]])
                    | segment_meets_triangle(X[c], X[d], X[t1[:, 0]], X[t1[:, 1]], X[t1[:, 2]]))
    two = np.flatnonzero(shared == 2)
    if len(two):
        rows = np.arange(len(two))
        t1, t2 = f1[two], f2[two]
        ka, kc = np.argmin(in2[two], axis=1), np.argmin(in1[two], axis=1)
        a, c = X[t1[rows, ka]], X[t2[rows, kc]]
        u, v = X[t1[rows, (ka + 1) % 3]], X[t1[rows, (ka + 2) % 3]]
        flat = orient3d(u, v, a, c) == 0
        axis = _drop_axis(u, v, a)
        U, V, A, C = (_project(x, axis) for x in (u, v, a, c))
        out[two] = flat & (orient2d(U, V, A) == orient2d(U, V, C))  # coplanar, on one side: a fold
    return out


def candidate_pairs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Pairs (i < j) of faces whose bounding boxes overlap, found through a uniform grid whose
    bins are as large as the largest box (so a box spans at most two bins per axis)."""
    corners = vertices[faces]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    size = float((hi - lo).max()) if len(faces) else 0.0
    if not len(faces) or size <= 0:
        return np.zeros((0, 2), dtype=np.int64)
    origin = lo.min(axis=0)
    first = np.floor((lo - origin) / size).astype(np.int64)
    last = np.floor((hi - origin) / size).astype(np.int64)
    dims = last.max(axis=0) + 2
    entries = []
    for offset in np.ndindex(2, 2, 2):
        cell = first + np.array(offset)
        ok = np.all(cell <= last, axis=1)
        key = (cell[ok, 0] * dims[1] + cell[ok, 1]) * dims[2] + cell[ok, 2]
        entries.append(np.stack([key, np.flatnonzero(ok)], axis=1))
    entries = np.concatenate(entries)
    entries = entries[np.lexsort((entries[:, 1], entries[:, 0]))]
    keys, tris = entries[:, 0], entries[:, 1]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], len(keys)]
    group_end = np.repeat(ends, ends - starts)
    counts = group_end - np.arange(len(keys)) - 1
    left = np.repeat(np.arange(len(keys)), counts)
    step = np.arange(len(left)) - np.repeat(np.cumsum(counts) - counts, counts) + 1
    i, j = tris[left], tris[left + step]
    key = np.sort(np.minimum(i, j) * len(faces) + np.maximum(i, j))
    key = key[np.r_[True, key[1:] != key[:-1]]]  # (a sort, not np.unique's hash: 5x faster here)
    i, j = key // len(faces), key % len(faces)
    overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    return np.stack([i[overlap], j[overlap]], axis=1)


def embedded_stars(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per vertex, whether its star (the faces around it) is proven not to intersect itself:
    projected along the star's mean normal, every face turns counterclockwise around the vertex
    by a clear margin, the faces' far edges close one cycle and their angles add up to one turn,
    so the projection is one-to-one and no two faces that share the vertex meet beyond their
    common edges. (Floating point with margins far above its rounding; a star that is not
    proven is tested pair by pair, exactly.)"""
    nv = len(vertices)
    v, u, w = faces.T, np.roll(faces, -1, axis=1).T, np.roll(faces, -2, axis=1).T
    v, u, w = v.ravel(), u.ravel(), w.ravel()
    X = vertices
    face_normal = np.cross(X[faces[:, 1]] - X[faces[:, 0]], X[faces[:, 2]] - X[faces[:, 0]])
    normal = np.zeros((nv, 3))
    np.add.at(normal, v, np.tile(face_normal, (3, 1)))
    length = np.linalg.norm(normal, axis=1)
    ok = length > 0
    n = normal / np.where(ok, length, 1.0)[:, None]
    helper = np.where(np.abs(n[:, :1]) < 0.6, [[1.0, 0, 0]], [[0, 1.0, 0]])
    e1 = np.cross(n, helper)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    e2 = np.cross(n, e1)
    du, dw = X[u] - X[v], X[w] - X[v]
    U = np.stack([np.einsum("ij,ij->i", du, e1[v]), np.einsum("ij,ij->i", du, e2[v])], axis=1)
    W = np.stack([np.einsum("ij,ij->i", dw, e1[v]), np.einsum("ij,ij->i", dw, e2[v])], axis=1)
    cross = U[:, 0] * W[:, 1] - U[:, 1] * W[:, 0]
    dot = np.einsum("ij,ij->i", U, W)
    scale = np.linalg.norm(U, axis=1) * np.linalg.norm(W, axis=1)
    turning = cross > STAR_MARGIN * scale
    ok &= np.bincount(v, ~turning, nv) == 0
    turn = np.bincount(v, np.arctan2(cross, dot), nv)
    ok &= np.abs(turn - 2 * np.pi) < STAR_TURN_TOLERANCE
    starts, ends = np.sort(v * nv + u), np.sort(v * nv + w)
    bad = np.unique(np.concatenate([v[np.argsort(v * nv + u)][starts != ends],
                                    (starts[1:] // nv)[starts[1:] == starts[:-1]]]))
    ok[bad] = False
    return ok


STAR_MARGIN = 1e-9  # a face must turn by at least this (sine of its angle) around its vertex
STAR_TURN_TOLERANCE = 1e-6  # radians: one turn, not two


def _star_pairs(faces: np.ndarray, vertices_to_test: np.ndarray) -> np.ndarray:
    """Every pair of faces around each of the given vertices."""
    corner_face = np.repeat(np.arange(len(faces)), 3)
    corner_vertex = faces.ravel()
    keep = np.isin(corner_vertex, vertices_to_test)
    cv, cf = corner_vertex[keep], corner_face[keep]
    order = np.argsort(cv, kind="stable")
    cv, cf = cv[order], cf[order]
    pairs = []
    bounds = np.flatnonzero(np.r_[True, cv[1:] != cv[:-1], True])
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        star = cf[lo:hi]
        i, j = np.triu_indices(len(star), 1)
        pairs.append(np.stack([star[i], star[j]], axis=1))
    return np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)


def self_intersections(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The pairs (i, j) of faces of the mesh that intersect (see the module's docstring). Pairs
    that share a vertex are settled by ``embedded_stars`` where it proves them, else exactly."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    pairs = candidate_pairs(vertices, faces)
    f1, f2 = faces[pairs[:, 0]], faces[pairs[:, 1]]
    touching = (f1[:, :, None] == f2[:, None, :]).any(axis=(1, 2))
    if len(faces):
        proven = embedded_stars(vertices, faces)
        unproven = np.flatnonzero(~proven)
        pairs = np.concatenate([pairs[~touching], _star_pairs(faces, unproven)])
    hits = np.zeros(len(pairs), dtype=bool)
    for lo in range(0, len(pairs), 1 << 18):  # bounded work arrays
        hits[lo : lo + (1 << 18)] = pairs_intersect(vertices, faces, pairs[lo : lo + (1 << 18)])
    found = pairs[hits]
    found = np.sort(found, axis=1)
    return np.unique(found, axis=0) if len(found) else found.reshape(0, 2)
