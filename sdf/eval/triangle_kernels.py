"""Closest points on a triangle mesh (sdf.jit): a bounding-volume tree walked per point.

Each (point, triangle) pair's closest point is Ericson's Voronoi-region test
(``closest_on_triangle``; a degenerate face, or one whose regions fail in rounding, takes the
closest of its three edges), and a point's answer is the pair of smallest squared distance, ties
to the lowest face index. The compiled walk (``closest_points``) starts each point from the face
that answered the previous one (grid points come in neighbourhoods: a tight first bound) and
skips a box only when it lies farther than the best distance so far plus ``slack`` (far above
the rounding of either), so it finds that same pair whatever the start; the numpy reference
(``closest_points_numpy``) takes it over every triangle whose box is that near. Both compute
each pair with the same operations in the same order: the same bits, and a point's answer does
not depend on its batch (sparse meshing equals dense).
"""

from __future__ import annotations

import math

import numpy as np

from sdf.jit import kernel

LEAF = 4  # triangles per leaf of the tree
SLACK = 1e-10  # a box is skipped only this much (a fraction of the mesh's diagonal) past the best
CHUNK = 1 << 14  # points per step of the numpy reference
GROUP = 64  # points per run of the compiled query (the sparse mesher's leaves: 4³ neighbours)
MOST = 1024  # a run with more faces than this to look at walks the tree per point
SPREAD = 4.0  # so does a run wider (half-diagonal) than this many times its first point's distance


# --- the tree -------------------------------------------------------------------------------------


class Tree:
    """A bounding-volume tree of the triangles: node boxes (lo, hi), each node's first slot and
    count of faces (count 0: an inner node, children ``left`` and ``right``), and the faces by
    slot (``order``)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, degenerate: np.ndarray):
        corners = np.ascontiguousarray(vertices[faces], dtype=np.float64).reshape(-1, 3, 3)
        self.corners = triangle_rows(corners)
        self.degenerate = np.ascontiguousarray(degenerate, dtype=np.uint8)
        self.tri_lo, self.tri_hi = corners.min(axis=1), corners.max(axis=1)
        diagonal = float(np.linalg.norm(self.tri_hi.max(0) - self.tri_lo.min(0))) if len(faces) else 0.0
        self.slack = SLACK * max(diagonal, np.finfo(float).tiny)
        self._build(corners.mean(axis=1))

    def _build(self, centroid: np.ndarray) -> None:
        """Each node's faces sorted along the longest side of their centroids' box and halved
        into its two children, level by level (vectorized: a million faces in seconds)."""
        total = len(centroid)
        order = np.arange(total, dtype=np.int64)
        first, end = np.zeros(1, dtype=np.int64), np.full(1, total, dtype=np.int64)
        los, his, starts, sizes, lefts, rights = [], [], [], [], [], []
        count = 0
        while len(first):
            if total:
                los.append(np.minimum.reduceat(self.tri_lo[order], first, axis=0))
                his.append(np.maximum.reduceat(self.tri_hi[order], first, axis=0))
            else:
                los.append(np.zeros((1, 3)))
                his.append(np.zeros((1, 3)))
            split = end - first > LEAF
            ids = count + len(first) + 2 * (np.cumsum(split) - 1)  # the children, after this level
            starts.append(first)
            sizes.append(np.where(split, 0, end - first))
            lefts.append(np.where(split, ids, -1))
            rights.append(np.where(split, ids + 1, -1))
            count += len(first)
            first, end = first[split], end[split]
            if len(first):
                order = _sorted_within(order, centroid, first, end)
            middle = first + (end - first) // 2
            first, end = np.stack([first, middle], axis=1).ravel(), np.stack([middle, end], axis=1).ravel()
        self.order = order
        self.lo = np.ascontiguousarray(np.concatenate(los))
        self.hi = np.ascontiguousarray(np.concatenate(his))
        self.start, self.size = np.concatenate(starts), np.concatenate(sizes)
        self.left, self.right = np.concatenate(lefts), np.concatenate(rights)


def _sorted_within(order: np.ndarray, centroid: np.ndarray, first: np.ndarray, end: np.ndarray) -> np.ndarray:
    """``order`` with each range [first, end) sorted along the longest side of its centroids' box
    (stable; slots outside the ranges stay)."""
    lengths = end - first
    owner = np.repeat(np.arange(len(first)), lengths)
    slots = np.repeat(first - (np.cumsum(lengths) - lengths), lengths) + np.arange(len(owner))
    c = centroid[order[slots]]
    bounds = np.cumsum(lengths) - lengths
    extent = np.maximum.reduceat(c, bounds, axis=0) - np.minimum.reduceat(c, bounds, axis=0)
    axis = np.argmax(extent, axis=1)
    low = np.minimum.reduceat(c, bounds, axis=0)[np.arange(len(first)), axis]
    width = np.maximum(extent[np.arange(len(first)), axis], np.finfo(float).tiny)
    # One sort: the range's number plus the position along its axis scaled into [0, 0.5].
    key = owner + 0.5 * (c[np.arange(len(slots)), axis[owner]] - low[owner]) / width[owner]
    out = order.copy()
    out[slots] = order[slots[np.argsort(key, kind="stable")]]
    return out


# --- one pair -------------------------------------------------------------------------------------


@kernel
def closest_on_segment(px, py, pz, ax, ay, az, bx, by, bz):
    """The closest point of segment ab to p (a when the segment has no length)."""
    ex, ey, ez = bx - ax, by - ay, bz - az
    length = ex * ex + ey * ey + ez * ez
    t = 0.0
    if length > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / length
        t = t if t > 0.0 else 0.0
        t = t if t < 1.0 else 1.0
    return ax + t * ex, ay + t * ey, az + t * ez


@kernel
def squared(px, py, pz, cx, cy, cz):
    dx, dy, dz = px - cx, py - cy, pz - cz
    return dx * dx + dy * dy + dz * dz


@kernel
def closest_on_edges(px, py, pz, t):
    """The closest point of the triangle's three edges (ab, bc, ca; ties: the first)."""
    bx, by, bz = closest_on_segment(px, py, pz, t[0], t[1], t[2], t[3], t[4], t[5])
    best = squared(px, py, pz, bx, by, bz)
    cx, cy, cz = closest_on_segment(px, py, pz, t[3], t[4], t[5], t[6], t[7], t[8])
    s = squared(px, py, pz, cx, cy, cz)
    if s < best:
        bx, by, bz, best = cx, cy, cz, s
    cx, cy, cz = closest_on_segment(px, py, pz, t[6], t[7], t[8], t[0], t[1], t[2])
    s = squared(px, py, pz, cx, cy, cz)
    if s < best:
        bx, by, bz = cx, cy, cz
    return bx, by, bz


def triangle_rows(corners: np.ndarray) -> np.ndarray:
    """What ``closest_on_triangle`` needs of each face (T, 3, 3), in one row: the corners a, b, c,
    the edges ab, ac, bc, the products ab·ab, ab·ac, ac·ac and the unit normal (0 where
    degenerate: the plane test of ``listed_nearest`` then rejects nothing)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac, bc = b - a, c - a, c - b
    cross = np.cross(ab, ac)
    length = np.sqrt(_dot(cross, cross))
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = np.where((length > 0)[:, None], cross / length[:, None], 0.0)
    return np.ascontiguousarray(np.concatenate(
        [a, b, c, ab, ac, bc, _dot(ab, ab)[:, None], _dot(ab, ac)[:, None], _dot(ac, ac)[:, None], normal],
        axis=1))


@kernel
def closest_on_triangle(px, py, pz, t, degenerate):
    """The closest point of a face (its row t of ``triangle_rows``) to p: Ericson's Voronoi
    regions (vertex a, b, edge ab, vertex c, edge ac, edge bc, the face; the products with bp
    and cp from those with ap), or the edges' closest for a degenerate face and where a
    region's denominator is not positive (rounding)."""
    if degenerate:
        return closest_on_edges(px, py, pz, t)
    apx, apy, apz = px - t[0], py - t[1], pz - t[2]
    d1 = t[9] * apx + t[10] * apy + t[11] * apz
    d2 = t[12] * apx + t[13] * apy + t[14] * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return t[0], t[1], t[2]
    d3, d4 = d1 - t[18], d2 - t[19]
    if d3 >= 0.0 and d4 <= d3:
        return t[3], t[4], t[5]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        den = d1 - d3
        if not den > 0.0:
            return closest_on_edges(px, py, pz, t)
        s = d1 / den
        return t[0] + s * t[9], t[1] + s * t[10], t[2] + s * t[11]
    d5, d6 = d1 - t[19], d2 - t[20]
    if d6 >= 0.0 and d5 <= d6:
        return t[6], t[7], t[8]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        den = d2 - d6
        if not den > 0.0:
            return closest_on_edges(px, py, pz, t)
        s = d2 / den
        return t[0] + s * t[12], t[1] + s * t[13], t[2] + s * t[14]
    va = d3 * d6 - d5 * d4
    e43, e56 = d4 - d3, d5 - d6
    if va <= 0.0 and e43 >= 0.0 and e56 >= 0.0:
        den = e43 + e56
        if not den > 0.0:
            return closest_on_edges(px, py, pz, t)
        s = e43 / den
        return t[3] + s * t[15], t[4] + s * t[16], t[5] + s * t[17]
    den = va + vb + vc
    if not den > 0.0:
        return closest_on_edges(px, py, pz, t)
    v, w = vb / den, vc / den
    return t[0] + t[9] * v + t[12] * w, t[1] + t[10] * v + t[13] * w, t[2] + t[11] * v + t[14] * w


# --- every point: the compiled walk ------------------------------------------------------------------


@kernel
def _gap(x, lo, hi):
    """How far x lies outside [lo, hi] (0 inside)."""
    g = lo - x
    if g < 0.0:
        g = x - hi
        if g < 0.0:
            g = 0.0
    return g


@kernel
def box_squared(px, py, pz, lo, hi, node):
    """Squared distance from p to the node's box (0 inside)."""
    gx = _gap(px, lo[node, 0], hi[node, 0])
    gy = _gap(py, lo[node, 1], hi[node, 1])
    gz = _gap(pz, lo[node, 2], hi[node, 2])
    total = gx * gx + gy * gy + gz * gz
    return total


@kernel
def _reach(best, slack):
    """A box farther (squared) than this cannot hold a face as near as ``best``."""
    r = math.sqrt(best) + slack
    return r * r


@kernel
def nearest(px, py, pz, face, corners, degenerate, lo, hi, start, size, left, right, order, slack, stack):
    """The nearest face of p by the walk (from ``face``, or none: -1), its squared distance
    and closest point."""
    best = np.inf
    bx, by, bz = np.nan, np.nan, np.nan
    if face >= 0:  # a tight first bound
        bx, by, bz = closest_on_triangle(px, py, pz, corners[face], degenerate[face])
        best = squared(px, py, pz, bx, by, bz)
    reach = _reach(best, slack)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if box_squared(px, py, pz, lo, hi, node) > reach:
            continue
        count = size[node]
        if count == 0:
            first, far = left[node], right[node]
            dl = box_squared(px, py, pz, lo, hi, first)
            dr = box_squared(px, py, pz, lo, hi, far)
            if dl <= dr:  # the nearer child is walked first
                if dr <= reach:
                    stack[top] = far
                    top += 1
                if dl <= reach:
                    stack[top] = first
                    top += 1
            else:
                if dl <= reach:
                    stack[top] = first
                    top += 1
                if dr <= reach:
                    stack[top] = far
                    top += 1
            continue
        for k in range(start[node], start[node] + count):
            f = order[k]
            cx, cy, cz = closest_on_triangle(px, py, pz, corners[f], degenerate[f])
            s = squared(px, py, pz, cx, cy, cz)
            if s < best or (s == best and f < face):
                best, face = s, f
                bx, by, bz = cx, cy, cz
                reach = _reach(best, slack)
    return best, face, bx, by, bz


@kernel
def box_box_squared(blo, bhi, lo, hi, node):
    """Squared distance between box (blo, bhi) and the node's box (0 where they meet)."""
    total = 0.0
    for k in range(3):
        g = lo[node, k] - bhi[k]
        if g < 0.0:
            g = blo[k] - hi[node, k]
            if g < 0.0:
                g = 0.0
        total += g * g
    return total


@kernel
def gather(blo, bhi, reach, lo, hi, start, size, left, right, order, tri_lo, tri_hi, stack, out, most):
    """The faces whose boxes lie within ``reach`` (squared) of box (blo, bhi), into ``out``;
    their count (or, as soon as it passes ``most``, that count)."""
    found = 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if box_box_squared(blo, bhi, lo, hi, node) > reach:
            continue
        count = size[node]
        if count == 0:
            stack[top] = right[node]
            stack[top + 1] = left[node]
            top += 2
            continue
        for k in range(start[node], start[node] + count):
            f = order[k]
            if box_box_squared(blo, bhi, tri_lo, tri_hi, f) <= reach:
                out[found] = f
                found += 1
                if found > most:
                    return found
    return found


@kernel
def run_box(p, first, end, blo, bhi):
    """The box of points first..end-1 into (blo, bhi); its centre and half-diagonal."""
    for k in range(3):
        blo[k], bhi[k] = p[first, k], p[first, k]
    for i in range(first + 1, end):
        for k in range(3):
            blo[k] = min(blo[k], p[i, k])
            bhi[k] = max(bhi[k], p[i, k])
    ex, ey, ez = bhi[0] - blo[0], bhi[1] - blo[1], bhi[2] - blo[2]
    r = 0.5 * math.sqrt(ex * ex + ey * ey + ez * ez)
    return 0.5 * (blo[0] + bhi[0]), 0.5 * (blo[1] + bhi[1]), 0.5 * (blo[2] + bhi[2]), r


@kernel
def listed_nearest(px, py, pz, face, corners, degenerate, listed, lower, rows, count, slack):
    """The nearest of the listed faces to p, from ``face``: squared distance, face, closest point.
    ``lower``: each listed face's box's squared distance from the run's box (which holds p),
    ascending; ``rows``: each one's box and plane (``nearest_first``). Once that bound exceeds the
    best distance (+ slack) no later face can be nearer."""
    first = face
    bx, by, bz = closest_on_triangle(px, py, pz, corners[face], degenerate[face])
    best = squared(px, py, pz, bx, by, bz)
    radius = math.sqrt(best) + slack
    reach = radius * radius
    for j in range(count):
        if lower[j] > reach:
            break
        b = rows[j]
        gx, gy, gz = _gap(px, b[0], b[3]), _gap(py, b[1], b[4]), _gap(pz, b[2], b[5])
        if gx * gx + gy * gy + gz * gz > reach:  # the face's own box is farther
            continue
        h = (px - b[6]) * b[9] + (py - b[7]) * b[10] + (pz - b[8]) * b[11]
        if h * h > reach:  # the face's plane is farther (a unit normal: exact to rounding)
            continue
        f = listed[j]
        if f == first:  # measured already
            continue
        qx, qy, qz = closest_on_triangle(px, py, pz, corners[f], degenerate[f])
        s = squared(px, py, pz, qx, qy, qz)
        if s < best or (s == best and f < face):
            best, face = s, f
            bx, by, bz = qx, qy, qz
            radius = math.sqrt(best) + slack
            reach = radius * radius
    return best, face, bx, by, bz


@kernel
def nearest_first(blo, bhi, corners, tri_lo, tri_hi, listed, count, lower, rows):
    """The listed faces sorted (stably) by their boxes' squared distance from the run's box
    (blo, bhi), those into ``lower``, and into ``rows`` each one's box and plane (a corner and the
    unit normal), side by side for the points' scans."""
    for j in range(count):
        lower[j] = box_box_squared(blo, bhi, tri_lo, tri_hi, listed[j])
    order = np.argsort(lower[:count], kind="mergesort")
    faces = listed[:count].copy()
    bounds = lower[:count].copy()
    for j in range(count):
        f = faces[order[j]]
        listed[j], lower[j] = f, bounds[order[j]]
        for k in range(3):
            rows[j, k], rows[j, 3 + k] = tri_lo[f, k], tri_hi[f, k]
            rows[j, 6 + k], rows[j, 9 + k] = corners[f, k], corners[f, 21 + k]


@kernel
def closest_points(p, corners, degenerate, lo, hi, start, size, left, right, order, tri_lo, tri_hi, slack,
                   group, most, out_sq, out_face, out_closest):
    """Each point's nearest face (smallest squared distance, then lowest index), its squared
    distance and closest point. Points go in runs of ``group``: a run's box, with its centre's
    distance d and half-diagonal r, can only have nearest faces among those whose boxes lie
    within d + r (+ slack) of it; each point of the run takes the nearest of that list (sorted
    by distance from the run's box), from the previous point's face. A run with more than
    ``most`` such faces (far from the triangles), or wider than ``SPREAD`` times its first
    point's distance (scattered points: its centre could be far from everything), walks the
    tree per point."""
    stack = np.empty(256, dtype=np.int64)
    listed = np.empty(len(order), dtype=np.int64)
    lower = np.empty(most + 1)
    rows = np.empty((most + 1, 12))
    blo, bhi = np.empty(3), np.empty(3)
    face = -1
    n = p.shape[0]
    for first in range(0, n, group):
        end = min(first + group, n)
        cx, cy, cz, r = run_box(p, first, end, blo, bhi)
        best, face, bx, by, bz = nearest(p[first, 0], p[first, 1], p[first, 2], face, corners, degenerate,
                                         lo, hi, start, size, left, right, order, slack, stack)
        out_sq[first], out_face[first] = best, face
        out_closest[first, 0], out_closest[first, 1], out_closest[first, 2] = bx, by, bz
        count = most + 1
        if r <= SPREAD * math.sqrt(best):  # a run of neighbours: one list for all its points
            best, face, _, _, _ = nearest(cx, cy, cz, face, corners, degenerate, lo, hi, start, size, left,
                                          right, order, slack, stack)
            bound = math.sqrt(best) + r + 2.0 * slack
            count = gather(blo, bhi, bound * bound, lo, hi, start, size, left, right, order, tri_lo, tri_hi,
                           stack, listed, most)
            if count <= most:
                nearest_first(blo, bhi, corners, tri_lo, tri_hi, listed, count, lower, rows)
        face = out_face[first]
        for i in range(first + 1, end):
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            if count > most:
                best, face, bx, by, bz = nearest(px, py, pz, face, corners, degenerate, lo, hi, start, size,
                                                 left, right, order, slack, stack)
            else:
                best, face, bx, by, bz = listed_nearest(px, py, pz, face, corners, degenerate, listed, lower, rows,
                                                        count, slack)
            out_sq[i] = best
            out_face[i] = face
            out_closest[i, 0], out_closest[i, 1], out_closest[i, 2] = bx, by, bz


def closest(tree: Tree, p: np.ndarray, compiled: bool, upper=None):
    """Squared distance, nearest face and closest point of each point (float64 rows); ``upper``
    (the numpy path's bound, optional): points → an upper bound on their squared distances."""
    p = np.ascontiguousarray(p, dtype=np.float64)
    if not compiled or not len(tree.corners):
        return closest_points_numpy(tree, p, upper)
    sq, face, near = np.empty(len(p)), np.empty(len(p), dtype=np.int64), np.empty((len(p), 3))
    closest_points(p, tree.corners, tree.degenerate, tree.lo, tree.hi, tree.start, tree.size, tree.left,
                   tree.right, tree.order, tree.tri_lo, tree.tri_hi, tree.slack, GROUP, MOST, sq, face, near)
    return sq, face, near


# --- every point: the numpy reference ----------------------------------------------------------------


def _segment_numpy(p, a, b):
    e = b - a
    length = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2]
    d = p - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (d[:, 0] * e[:, 0] + d[:, 1] * e[:, 1] + d[:, 2] * e[:, 2]) / length
    t = np.where(t > 0.0, t, 0.0)
    t = np.where(t < 1.0, t, 1.0)
    t = np.where(length > 0.0, t, 0.0)
    return a + t[:, None] * e


def _squared_numpy(p, c):
    d = p - c
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]


def _edges_numpy(p, a, b, c):
    """``closest_on_edges`` for rows of (point, triangle) pairs."""
    best = _segment_numpy(p, a, b)
    best_sq = _squared_numpy(p, best)
    for u, v in ((b, c), (c, a)):
        near = _segment_numpy(p, u, v)
        s = _squared_numpy(p, near)
        better = s < best_sq
        best = np.where(better[:, None], near, best)
        best_sq = np.where(better, s, best_sq)
    return best


def _dot(u, v):
    return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]


def closest_on_triangle_numpy(p: np.ndarray, t: np.ndarray, degenerate: np.ndarray) -> np.ndarray:
    """``closest_on_triangle`` for rows of (point, face) pairs: p (M, 3), t (M, 21)."""
    a, b, c, ab, ac, bc = (t[:, k:k + 3] for k in range(0, 18, 3))
    ap = p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4, d5, d6 = d1 - t[:, 18], d2 - t[:, 19], d1 - t[:, 19], d2 - t[:, 20]
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    e43, e56 = d4 - d3, d5 - d6
    with np.errstate(divide="ignore", invalid="ignore"):
        den_ab, den_ac, den_bc, den = d1 - d3, d2 - d6, e43 + e56, va + vb + vc
        on_ab = a + (d1 / den_ab)[:, None] * ab
        on_ac = a + (d2 / den_ac)[:, None] * ac
        on_bc = b + (e43 / den_bc)[:, None] * bc
        face = a + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]
    edges = _edges_numpy(p, a, b, c)
    # The regions in the compiled test's order: the first that holds decides.
    regions = [
        (degenerate.astype(bool), edges),
        ((d1 <= 0.0) & (d2 <= 0.0), a),
        ((d3 >= 0.0) & (d4 <= d3), b),
        ((vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0), np.where((den_ab > 0.0)[:, None], on_ab, edges)),
        ((d6 >= 0.0) & (d5 <= d6), c),
        ((vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0), np.where((den_ac > 0.0)[:, None], on_ac, edges)),
        ((va <= 0.0) & (e43 >= 0.0) & (e56 >= 0.0), np.where((den_bc > 0.0)[:, None], on_bc, edges)),
    ]
    result = np.where((den > 0.0)[:, None], face, edges)
    for mask, point in reversed(regions):
        result = np.where(mask[:, None], point, result)
    return result


def _box_squared_numpy(p, lo, hi):
    """Squared distance from each point (M, 3) to its box (M, 3), as ``box_squared``."""
    g = np.where(lo - p < 0.0, np.maximum(p - hi, 0.0), lo - p)
    return _dot(g, g)


def _descend_numpy(tree: Tree, q: np.ndarray) -> np.ndarray:
    """Each point's squared distance to a face of the leaf reached by always taking the child
    with the nearer box: an upper bound on its nearest squared distance."""
    node = np.zeros(len(q), dtype=np.int64)
    inner = np.flatnonzero(tree.size[node] == 0)
    while len(inner):
        at = node[inner]
        left, right = tree.left[at], tree.right[at]
        dl = _box_squared_numpy(q[inner], tree.lo[left], tree.hi[left])
        dr = _box_squared_numpy(q[inner], tree.lo[right], tree.hi[right])
        node[inner] = np.where(dl <= dr, left, right)
        inner = inner[tree.size[node[inner]] == 0]
    faces = tree.order[tree.start[node]]
    return _squared_numpy(q, closest_on_triangle_numpy(q, tree.corners[faces], tree.degenerate[faces]))


def _candidates_numpy(tree: Tree, q: np.ndarray, reach: np.ndarray):
    """(point, face) pairs of every face in a leaf whose box lies within ``reach`` (squared) of
    the point, walking the tree one level at a time for all points at once."""
    rows, node = np.arange(len(q)), np.zeros(len(q), dtype=np.int64)
    found_rows, found_faces = [], []
    while len(rows):
        near = _box_squared_numpy(q[rows], tree.lo[node], tree.hi[node]) <= reach[rows]
        rows, node = rows[near], node[near]
        leaf = tree.size[node] > 0
        counts = tree.size[node[leaf]]
        offset = tree.start[node[leaf]] - (np.cumsum(counts) - counts)
        slots = np.repeat(offset, counts) + np.arange(counts.sum())
        found_rows.append(np.repeat(rows[leaf], counts))
        found_faces.append(tree.order[slots])
        rows, node = rows[~leaf], node[~leaf]
        rows, node = np.repeat(rows, 2), np.stack([tree.left[node], tree.right[node]], axis=1).ravel()
    return np.concatenate(found_rows), np.concatenate(found_faces)


def closest_points_numpy(tree: Tree, p: np.ndarray, upper=None):
    """``closest_points`` in numpy: per chunk of points, a bound on the squared nearest distance
    (``upper(points)``, say another search's answer, or the face reached by a greedy descent);
    every face in a leaf whose box lies within it (+ slack) is measured, and the smallest
    squared distance, then the lowest face index, wins."""
    n = len(p)
    sq, face, near = np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.full((n, 3), np.nan)
    if not len(tree.corners):
        return sq, face, near
    for first in range(0, n, CHUNK):
        q = p[first:first + CHUNK]
        bound = _descend_numpy(tree, q) if upper is None else upper(q)
        reach = (np.sqrt(bound) + 2 * tree.slack) ** 2
        rows, faces = _candidates_numpy(tree, q, reach)
        points = q[rows]
        c = closest_on_triangle_numpy(points, tree.corners[faces], tree.degenerate[faces])
        s = _squared_numpy(points, c)
        best = np.full(len(q), np.inf)
        np.minimum.at(best, rows, s)
        tie = s == best[rows]
        pick = np.full(len(q), np.iinfo(np.int64).max)
        np.minimum.at(pick, rows[tie], faces[tie])
        chosen = np.flatnonzero(tie & (faces == pick[rows]))  # one pair per point (faces differ)
        sq[first + rows[chosen]] = s[chosen]
        face[first + rows[chosen]] = faces[chosen]
        near[first + rows[chosen]] = c[chosen]
    return sq, face, near


# --- the sign of a closed mesh ------------------------------------------------------------------------


@kernel
def pseudonormal_sides(p, d, face, closest, rows, normals, edge_normals, edge_ok, vertex_normals, vertex_ok,
                       faces, on_surface, tol, result, ok):
    """``_Accel.inside``'s pseudonormal test per point, its operations in its order: whether the
    point is behind its closest feature (face, edge or vertex) into ``result`` (w ≥ 1) and
    whether that may be trusted into ``ok`` (the rest go to the winding number)."""
    for i in range(p.shape[0]):
        g = face[i]
        r0, r1, r2 = closest[i, 0] - rows[g, 3], closest[i, 1] - rows[g, 4], closest[i, 2] - rows[g, 5]
        v = r0 * rows[g, 6] + r1 * rows[g, 7] + r2 * rows[g, 8]
        w = r0 * rows[g, 9] + r1 * rows[g, 10] + r2 * rows[g, 11]
        u = 1.0 - v - w
        o0, o1, o2 = p[i, 0] - closest[i, 0], p[i, 1] - closest[i, 1], p[i, 2] - closest[i, 2]
        good = rows[g, 13] > 0
        if u > tol and v > tol and w > tol:
            side = o0 * rows[g, 0] + o1 * rows[g, 1] + o2 * rows[g, 2]
        else:
            on_u, on_v, on_w = u <= tol, v <= tol, w <= tol
            zeros = int(on_u) + int(on_v) + int(on_w)
            n0, n1, n2 = normals[g, 0], normals[g, 1], normals[g, 2]
            good = good and math.isfinite(u) and math.isfinite(v) and math.isfinite(w)
            if zeros == 1:
                k = 0 if on_u else (1 if on_v else 2)
                n0, n1, n2 = edge_normals[g, k, 0], edge_normals[g, k, 1], edge_normals[g, k, 2]
                good = good and edge_ok[g, k]
            elif zeros >= 2:
                k = 0 if not on_u else (1 if not on_v else (2 if not on_w else 0))
                corner = faces[g, k]
                n0, n1, n2 = vertex_normals[corner, 0], vertex_normals[corner, 1], vertex_normals[corner, 2]
                good = good and vertex_ok[corner]
            side = o0 * n0 + o1 * n1 + o2 * n2
        result[i] = rows[g, 12] + (1.0 if side < 0 else 0.0) > 0
        ok[i] = good and (side != 0 or d[i] <= on_surface)
