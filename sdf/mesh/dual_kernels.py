"""Compiled passes of the dual extractor (``sdf.jit``), beside their numpy references in
``sdf.mesh.dual`` and ``sdf.mesh.crossing``, which define the results (SDF_JIT=0 runs those).

Each kernel repeats its reference's arithmetic in its order, so the meshes agree to the last bit
(tests/test_dual_kernels.py). The crossing checks' filters (star proofs, plane sides, orientation
signs) are sound proofs in floating point with the references' margins; where an orientation's
filter cannot decide, exact floating-point expansions do (``_orient3_exact``, ``_orient2_exact``),
and only coordinates out of their range go on to the numpy path's exact integers, so a rounding
difference could never change a result.
``*_in_range`` kernels write only their own rows and run in chunks on threads (``in_parallel``)."""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from sdf.jit import kernel

STAR_MARGIN = 1e-9  # as crossing.STAR_MARGIN
STAR_TURN_TOLERANCE = 1e-6  # as crossing.STAR_TURN_TOLERANCE
O3_BOUND = (7.0 + 56.0 * (np.finfo(np.float64).eps / 2)) * (np.finfo(np.float64).eps / 2)
O2_BOUND = (3.0 + 16.0 * (np.finfo(np.float64).eps / 2)) * (np.finfo(np.float64).eps / 2)
UNSURE = 2  # an orient3d sign that needs exact arithmetic (left to crossing._meet)
THREADS = max(1, min(os.cpu_count() or 1, 8))


def in_parallel(fn, n: int, *args, least: int = 50_000) -> None:
    """``fn(*args, first, last)`` over chunks of range(n) on threads (the kernels release the
    GIL); each chunk writes its own rows, so the result does not depend on the split. The threads
    end with the call (a live thread would keep the sparse mesher from forking its workers)."""
    chunks = min(THREADS, max(1, n // least))
    cuts = [n * i // chunks for i in range(chunks + 1)]
    if chunks == 1:
        fn(*args, 0, n)
        return
    errors = []

    def run(lo, hi):
        try:
            fn(*args, lo, hi)
        except BaseException as error:  # re-raised in the caller
            errors.append(error)

    threads = [threading.Thread(target=run, args=(lo, hi)) for lo, hi in zip(cuts[1:-1], cuts[2:])]
    for thread in threads:
        thread.start()
    run(cuts[0], cuts[1])
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]


@kernel
def vertices_of(faces, chosen, nv):
    """Per vertex, whether it is a corner of a ``chosen`` face (``dual``'s touched)."""
    out = np.zeros(nv, np.bool_)
    for f in range(faces.shape[0]):
        if chosen[f]:
            out[faces[f, 0]] = out[faces[f, 1]] = out[faces[f, 2]] = True
    return out


@kernel
def faces_at(faces, marked):
    """Per face, whether one of its corners is ``marked`` (``dual``'s reaching)."""
    out = np.empty(faces.shape[0], np.bool_)
    for f in range(faces.shape[0]):
        out[f] = marked[faces[f, 0]] or marked[faces[f, 1]] or marked[faces[f, 2]]
    return out


@kernel
def _corners_of(faces, wanted, nv):
    """CSR of the corners (face, k) at each wanted vertex, in numpy's order (k, then face)."""
    start = np.zeros(nv + 1, np.int64)
    for k in range(3):
        for f in range(faces.shape[0]):
            if wanted[faces[f, k]]:
                start[faces[f, k] + 1] += 1
    for v in range(nv):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    face = np.empty(start[nv], np.int64)
    corner = np.empty(start[nv], np.int64)
    for k in range(3):
        for f in range(faces.shape[0]):
            v = faces[f, k]
            if wanted[v]:
                face[fill[v]] = f
                corner[fill[v]] = k
                fill[v] += 1
    return start, face, corner


@kernel
def star_proven(X, faces, wanted):
    """Per vertex, ``embedded_stars``' proof for the ``wanted`` ones (True for the others)."""
    start, face, corner = _corners_of(faces, wanted, X.shape[0])
    ok = np.ones(X.shape[0], np.bool_)
    stars_in_range(X, faces, wanted, start, face, corner, ok, 0, X.shape[0])
    return ok


@kernel
def stars_in_range(X, faces, wanted, start, face, corner, ok, first, last):
    """``star_proven`` for the vertices first … last − 1 (``_corners_of``' CSR given), into ``ok``."""
    most = 0
    for v in range(first, last):
        most = max(most, start[v + 1] - start[v])
    far_u = np.empty(most, np.int64)  # the star's far edges u → w
    far_w = np.empty(most, np.int64)
    for v in range(first, last):
        if not wanted[v]:
            continue
        lo, hi = start[v], start[v + 1]
        nx = ny = nz = 0.0
        for s in range(lo, hi):
            f, k = face[s], corner[s]
            far_u[s - lo], far_w[s - lo] = faces[f, (k + 1) % 3], faces[f, (k + 2) % 3]
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            p0, p1, p2 = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1], X[b, 2] - X[a, 2]
            q0, q1, q2 = X[c, 0] - X[a, 0], X[c, 1] - X[a, 1], X[c, 2] - X[a, 2]
            nx += p1 * q2 - p2 * q1
            ny += p2 * q0 - p0 * q2
            nz += p0 * q1 - p1 * q0
        count = hi - lo
        good = True
        for i in range(count):  # the far edges close one cycle: u's distinct, w's distinct, w's = u's
            seen = False
            for j in range(count):
                if j != i and (far_u[j] == far_u[i] or far_w[j] == far_w[i]):
                    good = False
                seen |= far_u[j] == far_w[i]
            good &= seen
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not good or not length > 0:
            ok[v] = False
            continue
        nx, ny, nz = nx / length, ny / length, nz / length
        hx, hy = (1.0, 0.0) if abs(nx) < 0.6 else (0.0, 1.0)
        e1x, e1y, e1z = -nz * hy, nz * hx, nx * hy - ny * hx  # n × helper (helper z = 0)
        size = max(math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z), 1e-300)
        e1x, e1y, e1z = e1x / size, e1y / size, e1z / size
        e2x, e2y, e2z = ny * e1z - nz * e1y, nz * e1x - nx * e1z, nx * e1y - ny * e1x
        turn = 0.0
        for i in range(count):
            u, w = far_u[i], far_w[i]
            d0, d1, d2 = X[u, 0] - X[v, 0], X[u, 1] - X[v, 1], X[u, 2] - X[v, 2]
            g0, g1, g2 = X[w, 0] - X[v, 0], X[w, 1] - X[v, 1], X[w, 2] - X[v, 2]
            u0, u1 = d0 * e1x + d1 * e1y + d2 * e1z, d0 * e2x + d1 * e2y + d2 * e2z
            w0, w1 = g0 * e1x + g1 * e1y + g2 * e1z, g0 * e2x + g1 * e2y + g2 * e2z
            cross = u0 * w1 - u1 * w0
            scale = math.sqrt(u0 * u0 + u1 * u1) * math.sqrt(w0 * w0 + w1 * w1)
            if not cross > STAR_MARGIN * scale:
                good = False
                break
            turn += math.atan2(cross, u0 * w0 + u1 * w1)
        ok[v] = good and abs(turn - 2 * math.pi) < STAR_TURN_TOLERANCE


@kernel
def group_pairs(member, start, stop, changed, required, only_required):
    """Every pair (i < j) of the distinct faces ``member[start[g]:stop[g]]`` of each group g
    with at least one ``changed`` face, and, in groups ``only_required``, one ``required`` face."""
    total = 0
    for g in range(len(start)):
        own = np.unique(member[start[g] : stop[g]])
        for i in range(len(own)):
            for j in range(i + 1, len(own)):
                a, b = own[i], own[j]
                total += (changed[a] or changed[b]) and (not only_required[g] or required[a] or required[b])
    out = np.empty((total, 2), np.int64)
    at = 0
    for g in range(len(start)):
        own = np.unique(member[start[g] : stop[g]])
        for i in range(len(own)):
            for j in range(i + 1, len(own)):
                a, b = own[i], own[j]
                if (changed[a] or changed[b]) and (not only_required[g] or required[a] or required[b]):
                    out[at, 0], out[at, 1] = a, b
                    at += 1
    return out


@kernel
def _orient(X, a, b, c, d):
    """Sign of det[a − d, b − d, c − d] (vertex indices) by the floating-point filter: 0 where
    it cannot decide (an exact zero included)."""
    a0, a1, a2 = X[a, 0] - X[d, 0], X[a, 1] - X[d, 1], X[a, 2] - X[d, 2]
    b0, b1, b2 = X[b, 0] - X[d, 0], X[b, 1] - X[d, 1], X[b, 2] - X[d, 2]
    c0, c1, c2 = X[c, 0] - X[d, 0], X[c, 1] - X[d, 1], X[c, 2] - X[d, 2]
    m1 = b1 * c2 - b2 * c1
    m2 = b0 * c2 - b2 * c0
    m3 = b0 * c1 - b1 * c0
    det = a0 * m1 - a1 * m2 + a2 * m3
    perm = (abs(a0) * (abs(b1 * c2) + abs(b2 * c1)) + abs(a1) * (abs(b0 * c2) + abs(b2 * c0))
            + abs(a2) * (abs(b0 * c1) + abs(b1 * c0)))
    if abs(det) <= O3_BOUND * perm:
        return 0
    return 1 if det > 0 else -1


@kernel
def apart_in_range(X, faces, pairs, out, first, last):
    """For the pairs first … last − 1: sharing fewer than two vertices and one triangle strictly
    on one side of the other's plane (but for shared vertices), so they cannot meet beyond what
    they share (into ``out``)."""
    for r in range(first, last):
        f1, f2 = faces[pairs[r, 0]], faces[pairs[r, 1]]
        shared = 0
        for i in range(3):
            for j in range(3):
                if f1[i] == f2[j]:
                    shared += 1
                    break
        if shared >= 2:
            continue
        for s, t in ((f1, f2), (f2, f1)):
            positive = negative = True
            for k in range(3):
                if s[k] == t[0] or s[k] == t[1] or s[k] == t[2]:
                    continue
                side = _orient(X, t[0], t[1], t[2], s[k])
                positive &= side > 0
                negative &= side < 0
            if positive or negative:
                out[r] = True


@kernel(error_model="numpy")  # a zero divisor gives inf/nan, as in numpy
def qef_sums(points, normals, group, groups, own):
    """Per group: the mass point (of the rows ``own``), AᵀA and Aᵀb about it (``dual.qef_points``'
    sums, in its order)."""
    count = np.zeros(groups)
    mass = np.zeros((groups, 3))
    for r in range(len(group)):
        if not own[r]:
            continue
        count[group[r]] += 1.0
        for a in range(3):
            mass[group[r], a] += points[r, a]
    for g in range(groups):
        for a in range(3):
            mass[g, a] = mass[g, a] / count[g]
    ata = np.zeros((groups, 3, 3))
    atb = np.zeros((groups, 3))
    for r in range(len(group)):
        g = group[r]
        n0, n1, n2 = normals[r, 0], normals[r, 1], normals[r, 2]
        offset = (n0 * (points[r, 0] - mass[g, 0]) + n1 * (points[r, 1] - mass[g, 1])
                  + n2 * (points[r, 2] - mass[g, 2]))
        for i in range(3):
            for j in range(3):
                ata[g, i, j] += normals[r, i] * normals[r, j]
            atb[g, i] += normals[r, i] * offset
    return mass, ata, atb


def qef_sums_at(edge_pos, edge_normals, edge_of, rows, group, origin, step, groups, own):
    """``qef_sums`` of the points (edge_pos[e] − origin[group]) / step and normals edge_normals[e],
    e = edge_of[rows], row by row in the same order, without gathering them first; ``group``
    ascending (each chunk of groups on its thread takes its own run of rows)."""
    mass = np.empty((groups, 3))
    ata = np.empty((groups, 3, 3))
    atb = np.empty((groups, 3))
    in_parallel(qef_sums_in_range, groups, edge_pos, edge_normals, edge_of, rows, group, origin, step, own, mass,
                ata, atb)
    return mass, ata, atb


@kernel(error_model="numpy")  # a zero divisor gives inf/nan, as in numpy
def qef_sums_in_range(edge_pos, edge_normals, edge_of, rows, group, origin, step, own, mass, ata, atb, first, last):
    """``qef_sums_at`` for groups first … last − 1 (their rows: a run of the ascending ``group``)."""
    lo, hi = np.searchsorted(group, first), np.searchsorted(group, last)
    for i in range(lo + 1, hi):
        if group[i] < group[i - 1]:
            raise ValueError("qef_sums_at needs its rows sorted by group")
    count = np.zeros(last - first)
    for g in range(first, last):
        for a in range(3):
            mass[g, a] = 0.0
            atb[g, a] = 0.0
            for b in range(3):
                ata[g, a, b] = 0.0
    for i in range(lo, hi):
        e, g = edge_of[rows[i]], group[i]
        if not own[i]:
            continue
        count[g - first] += 1.0
        for a in range(3):
            mass[g, a] += (edge_pos[e, a] - origin[g, a]) / step
    for g in range(first, last):
        for a in range(3):
            mass[g, a] = mass[g, a] / count[g - first]
    for i in range(lo, hi):
        e, g = edge_of[rows[i]], group[i]
        n0, n1, n2 = edge_normals[e, 0], edge_normals[e, 1], edge_normals[e, 2]
        offset = (n0 * ((edge_pos[e, 0] - origin[g, 0]) / step - mass[g, 0])
                  + n1 * ((edge_pos[e, 1] - origin[g, 1]) / step - mass[g, 1])
                  + n2 * ((edge_pos[e, 2] - origin[g, 2]) / step - mass[g, 2]))
        for a in range(3):
            for b in range(3):
                ata[g, a, b] += edge_normals[e, a] * edge_normals[e, b]
            atb[g, a] += edge_normals[e, a] * offset


@kernel
def neighbour_rows(patches, q1, q2, row_start, edge, normals, mean, patch_of_row, opposed):
    """The crossings each patch's QEF sees: for every patch (ascending) the rows of its own and
    its neighbours' crossings (``q1[i]`` – ``q2[i]``), one per grid edge (ascending), the first in
    the order (pairs as q1 → q2, pairs as q2 → q1, itself): ``dual``'s np.unique, row for row;
    then, as there, a neighbour's row only where its normal · the patch's ``mean`` ≥ ``opposed``;
    and whether each row's grid edge is one of the patch's own (``dual``'s ``own``)."""
    n = len(q1)
    start = np.zeros(patches + 1, np.int64)
    for i in range(n):
        start[q1[i] + 1] += 1
        start[q2[i] + 1] += 1
    for p in range(patches):
        start[p + 1] += start[p] + 1
    fill = start[:-1].copy()
    source = np.empty(start[patches], np.int64)
    for i in range(n):
        source[fill[q1[i]]] = q2[i]
        fill[q1[i]] += 1
    for i in range(n):
        source[fill[q2[i]]] = q1[i]
        fill[q2[i]] += 1
    for p in range(patches):
        source[fill[p]] = p
    total = 0
    for p in range(patches):
        for s in range(start[p], start[p + 1]):
            total += row_start[source[s] + 1] - row_start[source[s]]
    to = np.empty(total, np.int64)
    rows = np.empty(total, np.int64)
    is_own = np.zeros(total, np.bool_)
    most = 0
    for p in range(patches):
        size = 0
        for s in range(start[p], start[p + 1]):
            size += row_start[source[s] + 1] - row_start[source[s]]
        most = max(most, size)
    own = np.empty(most, np.int64)
    at = 0
    for p in range(patches):
        n_own = 0
        for s in range(start[p], start[p + 1]):
            for r in range(row_start[source[s]], row_start[source[s] + 1]):
                k = n_own  # insertion sort by edge, stable: a later row goes after equal edges
                while k > 0 and edge[own[k - 1]] > edge[r]:
                    own[k] = own[k - 1]
                    k -= 1
                own[k] = r
                n_own += 1
        for k in range(n_own):
            r = own[k]
            if k == 0 or edge[r] != edge[own[k - 1]]:
                dot = normals[r, 0] * mean[p, 0] + normals[r, 1] * mean[p, 1] + normals[r, 2] * mean[p, 2]
                if dot >= opposed or patch_of_row[r] == p:
                    to[at] = p
                    rows[at] = r
                    for mine in range(row_start[p], row_start[p + 1]):
                        is_own[at] |= edge[mine] == edge[r]
                    at += 1
    return to[:at], rows[:at], is_own[:at]


@kernel
def degenerate(X, faces):
    """``dual._degenerate``: a repeated vertex, or area² ≤ 1e-9 · (largest coordinate step)²."""
    out = np.zeros(len(faces), np.bool_)
    for f in range(len(faces)):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if a == b or b == c or a == c:
            out[f] = True
            continue
        p0, p1, p2 = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1], X[b, 2] - X[a, 2]
        q0, q1, q2 = X[c, 0] - X[a, 0], X[c, 1] - X[a, 1], X[c, 2] - X[a, 2]
        c0, c1, c2 = p1 * q2 - p2 * q1, p2 * q0 - p0 * q2, p0 * q1 - p1 * q0
        area2 = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        largest = max(abs(p0), abs(p1), abs(p2), abs(q0), abs(q1), abs(q2))
        out[f] = area2 <= 1e-9 * (largest * largest)
    return out


@kernel
def _orient_sign(X, a, b, c, d):
    """``crossing.orient3d``'s exact sign: 0 where the four points share a coordinate
    (``crossing._on_axis_plane``), the filter's where it decides, else the exact expansion;
    ``UNSURE`` only for coordinates too large or small for it (the exact numpy path decides)."""
    for k in range(3):
        if X[a, k] == X[d, k] and X[b, k] == X[d, k] and X[c, k] == X[d, k]:
            return 0
    sign = _orient(X, a, b, c, d)
    if sign != 0:
        return sign
    if not (_safe(X, a) and _safe(X, b) and _safe(X, c) and _safe(X, d)):
        return UNSURE
    return _orient3_exact(X, a, b, c, d)


@kernel
def _safe(X, i):
    """Point i's coordinates are 0 or within 1e-30 … 1e30 in magnitude, where no product of the
    exact expansions below can underflow or overflow."""
    for k in range(3):
        m = abs(X[i, k])
        if m != 0.0 and not (1e-30 <= m <= 1e30):
            return False
    return True


@kernel
def _two_sum(a, b):
    """a + b as x + y exactly (Knuth's error-free sum; needs IEEE rounding, no fast-math)."""
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@kernel
def _two_product(a, b):
    """a · b as x + y exactly (Dekker's product by splitting each factor in halves)."""
    x = a * b
    c = 134217729.0 * a  # 2^27 + 1
    ahi = c - (c - a)
    alo = a - ahi
    c = 134217729.0 * b
    bhi = c - (c - b)
    blo = b - bhi
    return x, alo * blo - (((x - ahi * bhi) - alo * bhi) - ahi * blo)


@kernel
def _exact_sign(terms, n):
    """The exact sign of the sum of ``terms[:n]``: Shewchuk's grow-expansion turns them into
    non-overlapping components in order of magnitude, whose largest non-zero one has the sum's
    sign. Zero components are dropped as they appear (most terms' tails are zero)."""
    parts = np.zeros(n, np.float64)
    m = 0
    for i in range(n):
        q = terms[i]
        if q == 0.0:
            continue
        kept = 0
        for j in range(m):
            q, h = _two_sum(q, parts[j])
            if h != 0.0:
                parts[kept] = h
                kept += 1
        if q != 0.0:
            parts[kept] = q
            kept += 1
        m = kept
    for j in range(m - 1, -1, -1):
        if parts[j] != 0.0:
            return 1 if parts[j] > 0.0 else -1
    return 0


@kernel
def _orient2_exact(au, av, bu, bv, cu, cv):
    """The exact sign of (a − c) × (b − c) in 2-D: each difference split exactly into two
    floats, the eight products of the expansion each into two, summed exactly."""
    x1, x1t = _two_sum(au, -cu)
    y1, y1t = _two_sum(bv, -cv)
    x2, x2t = _two_sum(av, -cv)
    y2, y2t = _two_sum(bu, -cu)
    terms = np.empty(16, np.float64)
    at = 0
    for p, q, sign in ((x1, y1, 1.0), (x1, y1t, 1.0), (x1t, y1, 1.0), (x1t, y1t, 1.0),
                       (x2, y2, -1.0), (x2, y2t, -1.0), (x2t, y2, -1.0), (x2t, y2t, -1.0)):
        hi, lo = _two_product(p, q)
        terms[at], terms[at + 1] = sign * hi, sign * lo
        at += 2
    return _exact_sign(terms, 16)


@kernel
def _orient3_exact(X, a, b, c, d):
    """The exact sign of det[a − d, b − d, c − d]: each difference split exactly into two
    floats (their tails are mostly zero: nearby points subtract exactly), every product of the
    determinant's six terms into floats that sum to it exactly, and the sum's sign."""
    hi = np.empty((3, 3), np.float64)
    lo = np.empty((3, 3), np.float64)
    for row in range(3):
        p = a if row == 0 else (b if row == 1 else c)
        for k in range(3):
            hi[row, k], lo[row, k] = _two_sum(X[p, k], -X[d, k])
    terms = np.empty(192, np.float64)
    n = 0
    for i, j, k, sign in ((0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 0, 2, -1.0), (1, 2, 0, 1.0),
                          (2, 0, 1, 1.0), (2, 1, 0, -1.0)):  # det = Σ sign · a_i b_j c_k
        for x in (hi[0, i], lo[0, i]):
            if x == 0.0:
                continue
            for y in (hi[1, j], lo[1, j]):
                if y == 0.0:
                    continue
                xy_hi, xy_lo = _two_product(x, y)
                for z in (hi[2, k], lo[2, k]):
                    if z == 0.0:
                        continue
                    for w in (xy_hi, xy_lo):
                        if w != 0.0:
                            t_hi, t_lo = _two_product(w, z)
                            terms[n], terms[n + 1] = sign * t_hi, sign * t_lo
                            n += 2
    return _exact_sign(terms, n)


@kernel
def _orient2(X, a, b, c, u, v):
    """``crossing.orient2d`` of points a, b, c projected on coordinates (u, v), exactly: 0 where
    they share a coordinate, the filter's sign, else the exact expansion (``UNSURE`` for
    coordinates out of its range)."""
    if (X[a, u] == X[c, u] and X[b, u] == X[c, u]) or (X[a, v] == X[c, v] and X[b, v] == X[c, v]):
        return 0
    left = (X[a, u] - X[c, u]) * (X[b, v] - X[c, v])
    right = (X[a, v] - X[c, v]) * (X[b, u] - X[c, u])
    det = left - right
    if abs(det) > O2_BOUND * (abs(left) + abs(right)):
        return 1 if det > 0 else -1
    if not (_safe(X, a) and _safe(X, b) and _safe(X, c)):
        return UNSURE
    return _orient2_exact(X[a, u], X[a, v], X[b, u], X[b, v], X[c, u], X[c, v])


@kernel
def _kept_axes(X, a, b, c):
    """``crossing._drop_axis`` and ``_project``: the two coordinates kept when triangle abc is
    projected along its normal's largest component (the first of equal ones, as np.argmax)."""
    p0, p1, p2 = X[b, 0] - X[a, 0], X[b, 1] - X[a, 1], X[b, 2] - X[a, 2]
    q0, q1, q2 = X[c, 0] - X[a, 0], X[c, 1] - X[a, 1], X[c, 2] - X[a, 2]
    n0, n1, n2 = abs(p1 * q2 - p2 * q1), abs(p2 * q0 - p0 * q2), abs(p0 * q1 - p1 * q0)
    if n0 >= n1 and n0 >= n2:
        return 1, 2
    if n1 >= n2:
        return 0, 2
    return 0, 1


@kernel
def _inside2(X, p, a, b, c, u, v):
    """``crossing._inside_2d``: point p in the closed triangle abc, projected on (u, v)."""
    o1, o2, o3 = _orient2(X, a, b, p, u, v), _orient2(X, b, c, p, u, v), _orient2(X, c, a, p, u, v)
    return (o1 >= 0 and o2 >= 0 and o3 >= 0) or (o1 <= 0 and o2 <= 0 and o3 <= 0)


@kernel
def _segments_meet2(X, p, q, a, b, u, v):
    """``crossing._segments_meet_2d``: the closed segments pq and ab, projected on (u, v), meet."""
    d1, d2 = _orient2(X, p, q, a, u, v), _orient2(X, p, q, b, u, v)
    d3, d4 = _orient2(X, a, b, p, u, v), _orient2(X, a, b, q, u, v)
    if not (d1 * d2 <= 0 and d3 * d4 <= 0):
        return False
    if not (d1 == 0 and d2 == 0):
        return True
    for k in (u, v):  # collinear: they meet where their boxes overlap
        if min(X[p, k], X[q, k]) > max(X[a, k], X[b, k]) or min(X[a, k], X[b, k]) > max(X[p, k], X[q, k]):
            return False
    return True


@kernel
def _segment_meets(X, p, q, a, b, c):
    """``crossing.segment_meets_triangle``, exactly: 1 or 0; −1 where an orient3d sign is
    ``UNSURE`` (the exact numpy path decides). Coplanar pairs (a box's faces on a grid plane) are
    decided in the triangle's projection."""
    sp, sq = _orient_sign(X, a, b, c, p), _orient_sign(X, a, b, c, q)
    if sp == UNSURE or sq == UNSURE:
        return -1
    if sp == 0 and sq == 0:
        u, v = _kept_axes(X, a, b, c)
        meet = (_inside2(X, p, a, b, c, u, v) or _inside2(X, q, a, b, c, u, v)
                or _segments_meet2(X, p, q, a, b, u, v) or _segments_meet2(X, p, q, b, c, u, v)
                or _segments_meet2(X, p, q, c, a, u, v))
        return 1 if meet else 0
    if sp * sq > 0:
        return 0
    s1, s2, s3 = _orient_sign(X, p, q, a, b), _orient_sign(X, p, q, b, c), _orient_sign(X, p, q, c, a)
    if s1 == UNSURE or s2 == UNSURE or s3 == UNSURE:
        return -1
    return 1 if (s1 >= 0 and s2 >= 0 and s3 >= 0) or (s1 <= 0 and s2 <= 0 and s3 <= 0) else 0


@kernel
def _boxes_apart(X, f1, f2):
    """The two triangles' bounding boxes are disjoint along some axis (exact comparisons)."""
    for k in range(3):
        lo1 = min(X[f1[0], k], X[f1[1], k], X[f1[2], k])
        hi1 = max(X[f1[0], k], X[f1[1], k], X[f1[2], k])
        lo2 = min(X[f2[0], k], X[f2[1], k], X[f2[2], k])
        hi2 = max(X[f2[0], k], X[f2[1], k], X[f2[2], k])
        if hi1 < lo2 or hi2 < lo1:
            return True
    return False


@kernel
def meet_in_range(X, faces, pairs, out, first, last):
    """``crossing._meet`` for the pairs first … last − 1, into ``out``: 1 (they meet beyond what
    they share), 0, or −1 (a sign out of the exact expansions' range: left to the exact path)."""
    in1 = np.zeros(3, np.bool_)
    in2 = np.zeros(3, np.bool_)
    for r in range(first, last):
        f1, f2 = faces[pairs[r, 0]], faces[pairs[r, 1]]
        if _boxes_apart(X, f1, f2):  # closed triangles inside disjoint boxes cannot meet
            out[r] = 0
            continue
        for k in range(3):
            in2[k] = f1[k] == f2[0] or f1[k] == f2[1] or f1[k] == f2[2]
            in1[k] = f2[k] == f1[0] or f2[k] == f1[1] or f2[k] == f1[2]
        shared = int(in2[0]) + int(in2[1]) + int(in2[2])
        result = 0
        if shared == 3:
            result = 1
        elif shared == 0:
            for s, t in ((f1, f2), (f2, f1)):
                for k in range(3):
                    hit = _segment_meets(X, s[k], s[(k + 1) % 3], t[0], t[1], t[2])
                    if hit == 1:
                        result = 1
                    elif hit == -1 and result == 0:
                        result = -1
        elif shared == 1:
            k1 = 0 if in2[0] else (1 if in2[1] else 2)
            k2 = 0 if in1[0] else (1 if in1[1] else 2)
            for hit in (_segment_meets(X, f1[(k1 + 1) % 3], f1[(k1 + 2) % 3], f2[0], f2[1], f2[2]),
                        _segment_meets(X, f2[(k2 + 1) % 3], f2[(k2 + 2) % 3], f1[0], f1[1], f1[2])):
                if hit == 1:
                    result = 1
                elif hit == -1 and result == 0:
                    result = -1
        else:  # an edge shared: only a coplanar fold meets beyond it
            ka = 0 if not in2[0] else (1 if not in2[1] else 2)
            kc = 0 if not in1[0] else (1 if not in1[1] else 2)
            a, c, pu, pv = f1[ka], f2[kc], f1[(ka + 1) % 3], f1[(ka + 2) % 3]
            flat = _orient_sign(X, pu, pv, a, c)
            if flat == UNSURE:
                result = -1
            elif flat == 0:  # coplanar: a fold if both lie on one side of the shared edge
                u, v = _kept_axes(X, pu, pv, a)
                result = int(_orient2(X, pu, pv, a, u, v) == _orient2(X, pu, pv, c, u, v))
        out[r] = result


@kernel
def assemble(use_fan, flip_ok, tri_patch, mc_faces, side_patch, a_id, b_id, p_id, s1, s2, q1, q2, patch_cell):
    """``dual._assemble`` and ``dual._face_cells`` in one pass, in their order: (fan side, faces,
    flip, origin, face cells) per face."""
    flip = np.empty(len(q1), np.bool_)
    flipped_side = np.zeros(len(side_patch), np.bool_)
    n_mc = n_fan = n_flip = 0
    for i in range(len(q1)):
        flip[i] = flip_ok[i] and use_fan[q1[i]] and use_fan[q2[i]]
        if flip[i]:
            flipped_side[s1[i]] = True
            flipped_side[s2[i]] = True
            n_flip += 1
    for t in range(len(tri_patch)):
        n_mc += not use_fan[tri_patch[t]]
    for s in range(len(side_patch)):
        n_fan += use_fan[side_patch[s]] and not flipped_side[s]
    total = n_mc + n_fan + 2 * n_flip
    faces = np.empty((total, 3), np.int64)
    fan_side = np.full(total, -1, np.int64)
    flip_of = np.full(total, -1, np.int64)
    origin = np.empty(total, np.int64)
    face_cells = np.full((total, 2), -1, np.int64)
    at = 0
    for t in range(len(tri_patch)):
        if not use_fan[tri_patch[t]]:
            faces[at] = mc_faces[t]
            origin[at] = t
            face_cells[at, 0] = patch_cell[tri_patch[t]]
            at += 1
    for s in range(len(side_patch)):
        if use_fan[side_patch[s]] and not flipped_side[s]:
            faces[at, 0], faces[at, 1], faces[at, 2] = a_id[s], b_id[s], p_id[side_patch[s]]
            fan_side[at] = s
            origin[at] = len(tri_patch) + s
            face_cells[at, 0] = patch_cell[side_patch[s]]
            at += 1
    second = at + n_flip
    for i in range(len(q1)):
        if flip[i]:
            a, b, p, q = a_id[s1[i]], b_id[s1[i]], p_id[q1[i]], p_id[q2[i]]
            faces[at, 0], faces[at, 1], faces[at, 2] = a, q, p
            faces[second, 0], faces[second, 1], faces[second, 2] = q, b, p
            for r in (at, second):
                flip_of[r] = i
                face_cells[r, 0], face_cells[r, 1] = patch_cell[q1[i]], patch_cell[q2[i]]
            origin[at] = len(tri_patch) + len(side_patch) + i
            origin[second] = len(tri_patch) + len(side_patch) + len(q1) + i
            at += 1
            second += 1
    return fan_side, faces, flip_of, origin, face_cells


@kernel
def changes(old_vertices, old_origin, old_degenerate, old_pairs, vertices, faces, origin):
    """``dual._changes`` for a previous round: (changed, degenerate, kept pairs)."""
    size = 0
    for f in range(len(origin)):
        size = max(size, origin[f] + 1)
    for f in range(len(old_origin)):
        size = max(size, old_origin[f] + 1)
    old_face = np.full(size, -1, np.int64)
    for f in range(len(old_origin)):
        old_face[old_origin[f]] = f
    moved = np.zeros(len(vertices), np.bool_)
    for v in range(len(vertices)):
        moved[v] = (vertices[v, 0] != old_vertices[v, 0] or vertices[v, 1] != old_vertices[v, 1]
                    or vertices[v, 2] != old_vertices[v, 2])
    changed = np.empty(len(faces), np.bool_)
    degenerate = np.zeros(len(faces), np.bool_)
    now = np.full(len(old_origin), -1, np.int64)
    for f in range(len(faces)):
        before = old_face[origin[f]]
        changed[f] = before < 0 or moved[faces[f, 0]] or moved[faces[f, 1]] or moved[faces[f, 2]]
        if not changed[f]:
            degenerate[f] = old_degenerate[before]
            now[before] = f
    kept = 0
    for r in range(len(old_pairs)):
        kept += now[old_pairs[r, 0]] >= 0 and now[old_pairs[r, 1]] >= 0
    pairs = np.empty((kept, 2), np.int64)
    at = 0
    for r in range(len(old_pairs)):
        i, j = now[old_pairs[r, 0]], now[old_pairs[r, 1]]
        if i >= 0 and j >= 0:
            pairs[at, 0], pairs[at, 1] = i, j
            at += 1
    return changed, degenerate, pairs


@kernel
def pairs_to_test(key, n_faces, faces, stars):
    """From sorted pair keys (i · n_faces + j, i < j, repeats allowed): each pair once, but for
    pairs that share a vertex where every vertex of both faces has a proven star."""
    out = np.empty((len(key), 2), np.int64)
    at = 0
    for r in range(len(key)):
        if r and key[r] == key[r - 1]:
            continue
        i, j = key[r] // n_faces, key[r] % n_faces
        shares = False
        for a in range(3):
            for b in range(3):
                shares |= faces[i, a] == faces[j, b]
        proven = True
        for a in range(3):
            proven &= stars[faces[i, a]] and stars[faces[j, a]]
        if not shares or not proven:
            out[at, 0], out[at, 1] = i, j
            at += 1
    return out[:at]


@kernel
def _box(X, face, origin, step, shape, lo, hi):
    """The cells (padded index) that a face's bounding box meets, as ``dual._crossings`` finds
    them (at most 4 per axis); False where the face meets none inside the grid."""
    for a in range(3):
        c0 = (X[face[0], a] - origin[a]) / step
        c1 = (X[face[1], a] - origin[a]) / step
        c2 = (X[face[2], a] - origin[a]) / step
        lo[a] = int(math.floor(min(c0, c1, c2) - 1e-6))
        hi[a] = min(int(math.floor(max(c0, c1, c2) + 1e-6)), lo[a] + 3, shape[a] - 2)
        lo[a] = max(lo[a], 0)
        if lo[a] > hi[a]:
            return False
    return True


@kernel
def _box_keys(X, faces, f, origin, step, shape, lo, hi, out, at):
    """The keys of the cells that face f's box meets (``_box``), appended to ``out`` at ``at``."""
    if _box(X, faces[f], origin, step, shape, lo, hi):
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    out[at] = (i * shape[1] + j) * shape[2] + k
                    at += 1
    return at


@kernel
def _within(sorted_keys, key):
    at = np.searchsorted(sorted_keys, key)
    return at < len(sorted_keys) and sorted_keys[at] == key


@kernel
def hot_registry(faces, face_cells, linear, unproven, reaching, X, origin, step, shape, changed, restrict):
    """``dual._crossings``' hot cells and their faces: the cells of ``unproven`` crossing cells
    and those that a ``reaching`` face's box meets (if ``restrict``, only those holding a
    ``changed`` face). Returns (hot cell keys ascending, start, stop, member faces, proven)."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    n_reach = 0
    for f in range(len(faces)):
        n_reach += reaching[f]
    keys = np.empty(len(linear) + 64 * n_reach, np.int64)
    at = 0
    for c in range(len(linear)):
        if unproven[c]:
            keys[at] = linear[c]
            at += 1
    unproven_keys = keys[:at].copy()  # ascending, as linear is
    for f in range(len(faces)):
        if reaching[f]:
            at = _box_keys(X, faces, f, origin, step, shape, lo, hi, keys, at)
    hot = np.unique(keys[:at])
    if restrict:  # only cells holding a changed face
        held = np.empty(2 * len(faces) + 64 * n_reach, np.int64)
        at = 0
        for f in range(len(faces)):
            if changed[f]:
                for side in range(2):
                    if face_cells[f, side] >= 0:
                        held[at] = linear[face_cells[f, side]]
                        at += 1
                if reaching[f]:
                    at = _box_keys(X, faces, f, origin, step, shape, lo, hi, held, at)
        held = np.unique(held[:at])
        keep = np.zeros(len(hot), np.bool_)
        for h in range(len(hot)):
            keep[h] = _within(held, hot[h])
        hot = hot[keep]
    proven = np.empty(len(hot), np.bool_)
    for h in range(len(hot)):
        proven[h] = not _within(unproven_keys, hot[h])
    hot_of_cell = np.full(len(linear), -1, np.int64)  # crossing cell → its index in hot, or −1
    for h in range(len(hot)):
        c = np.searchsorted(linear, hot[h])
        if c < len(linear) and linear[c] == hot[h]:
            hot_of_cell[c] = h
    count = np.zeros(len(hot) + 1, np.int64)
    box = np.empty(64, np.int64)
    where = np.empty(66, np.int64)  # the hot cells a face is registered in: two of its own, 4³ of its box
    for sweep in range(2):  # count, then fill
        if sweep:
            for h in range(len(hot)):
                count[h + 1] += count[h]
            fill = count[:-1].copy()
            member = np.empty(count[len(hot)], np.int64)
        for f in range(len(faces)):
            n = 0
            for side in range(2):
                if face_cells[f, side] >= 0 and hot_of_cell[face_cells[f, side]] >= 0:
                    where[n] = hot_of_cell[face_cells[f, side]]
                    n += 1
            if reaching[f]:
                for r in range(_box_keys(X, faces, f, origin, step, shape, lo, hi, box, 0)):
                    h = np.searchsorted(hot, box[r])
                    if h < len(hot) and hot[h] == box[r]:
                        where[n] = h
                        n += 1
            for r in range(n):
                if sweep:
                    member[fill[where[r]]] = f
                    fill[where[r]] += 1
                else:
                    count[where[r] + 1] += 1
    return hot, count[:-1], count[1:], member, proven


def qef_solve(mass, ata, atb, low, high, cutoff2, regularise, jacobi_sweeps, descent_sweeps):
    """``dual.qef_solve`` per group, on threads (``qef_solve_in_range``): the points and where
    it clipped."""
    out = np.empty_like(mass)
    clamped = np.zeros(len(mass), np.bool_)
    in_parallel(qef_solve_in_range, len(mass), mass, ata, atb, low, high, cutoff2, regularise, jacobi_sweeps,
                descent_sweeps, out, clamped)
    return out, clamped


@kernel(error_model="numpy")  # a zero divisor gives inf/nan, as in numpy
def qef_solve_in_range(mass, ata, atb, low, high, cutoff2, regularise, jacobi_sweeps, descent_sweeps, out, clamped,
                       first, last):
    """``dual.qef_solve`` for groups first … last − 1, its numpy reference's arithmetic in its
    order: the Jacobi eigenproblem (``dual.eigen_sym3``), the truncated solve from the mass
    point, the clip and, where it clipped, the box-constrained descent; into ``out`` and
    ``clamped`` (False where it did not clip)."""
    a = np.empty((3, 3))
    v = np.empty((3, 3))
    w = np.empty(3)
    inv = np.empty(3)
    z = np.empty(3)
    free = np.empty(3)
    y = np.empty(3)
    h = np.empty((3, 3))
    for g in range(first, last):
        for i in range(3):
            for j in range(3):
                a[i, j] = ata[g, i, j]
                v[i, j] = 1.0 if i == j else 0.0
        for _ in range(jacobi_sweeps):
            for p, q in ((0, 1), (0, 2), (1, 2)):
                r = 3 - p - q
                apq, app, aqq, arp, arq = a[p, q], a[p, p], a[q, q], a[r, p], a[r, q]
                t = 0.0
                if apq != 0:
                    theta = (aqq - app) / (2 * apq)
                    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1))
                c = 1 / math.sqrt(t * t + 1)
                s = t * c
                a[p, p], a[q, q] = app - t * apq, aqq + t * apq
                a[p, q] = a[q, p] = 0.0
                a[r, p] = a[p, r] = c * arp - s * arq
                a[r, q] = a[q, r] = s * arp + c * arq
                for k in range(3):
                    vp, vq = v[k, p], v[k, q]
                    v[k, p], v[k, q] = c * vp - s * vq, s * vp + c * vq
        for i in range(3):
            w[i] = a[i, i]
        for i, j in ((0, 1), (1, 2), (0, 1)):  # a stable sort of three
            if w[i] > w[j]:
                w[i], w[j] = w[j], w[i]
                for k in range(3):
                    v[k, i], v[k, j] = v[k, j], v[k, i]
        for j in range(3):
            inv[j] = 1.0 / w[j] if w[j] > cutoff2 * w[2] else 0.0
            z[j] = (v[0, j] * atb[g, 0] + v[1, j] * atb[g, 1] + v[2, j] * atb[g, 2]) * inv[j]
        outside = False
        for i in range(3):
            free[i] = mass[g, i] + (v[i, 0] * z[0] + v[i, 1] * z[1] + v[i, 2] * z[2])
            x = free[i]
            if x < low[g, i]:
                x = low[g, i]
            if x > high[g, i]:
                x = high[g, i]
            out[g, i] = x
            outside |= free[i] < low[g, i] or free[i] > high[g, i]
        clamped[g] = outside
        if not outside:
            continue
        for i in range(3):
            for j in range(3):
                h[i, j] = ata[g, i, j] + regularise * w[2] * (1.0 if i == j else 0.0)
            y[i] = out[g, i] - mass[g, i]
        for _ in range(descent_sweeps):
            for i in range(3):
                rest = h[i, 0] * y[0] + h[i, 1] * y[1] + h[i, 2] * y[2] - h[i, i] * y[i]
                x = (atb[g, i] - rest) / h[i, i]
                lo, hi = low[g, i] - mass[g, i], high[g, i] - mass[g, i]
                if x < lo:
                    x = lo
                if x > hi:
                    x = hi
                y[i] = x
        for i in range(3):
            out[g, i] = mass[g, i] + y[i]


@kernel
def _crossing(values, b, i, j, k, offsets):
    above = 0
    for c in range(8):
        above += values[b, i + offsets[c, 0], j + offsets[c, 1], k + offsets[c, 2]] > 0
    return 0 < above < 8


@kernel
def crossing_cells(values, origins, offsets):
    """``dual.crossing_cells`` of blocks (B, m0, m1, m2): the cells with corners of both signs
    (> 0 and not), in (block, i, j, k) order, their corner-0 index and their 8 corner values
    (``offsets``: the corners in Lewiner's order)."""
    blocks, m0, m1, m2 = values.shape
    n = 0
    for b in range(blocks):
        for i in range(m0 - 1):
            for j in range(m1 - 1):
                for k in range(m2 - 1):
                    n += _crossing(values, b, i, j, k, offsets)
    cells = np.empty((n, 3), np.int64)
    corners = np.empty((n, 8), values.dtype)
    n = 0
    for b in range(blocks):
        for i in range(m0 - 1):
            for j in range(m1 - 1):
                for k in range(m2 - 1):
                    if _crossing(values, b, i, j, k, offsets):
                        cells[n, 0], cells[n, 1], cells[n, 2] = origins[b, 0] + i, origins[b, 1] + j, origins[b, 2] + k
                        for c in range(8):
                            corners[n, c] = values[b, i + offsets[c, 0], j + offsets[c, 1], k + offsets[c, 2]]
                        n += 1
    return cells, corners
