"""Every evaluator's rule for ``TriangleMesh`` (SPEC 6.1), in one module.

The field is the exact Euclidean distance d to the nearest triangle (libigl's AABB tree,
``igl.AABB.squared_distance``), negative where the generalized winding number w of the triangles
is above 1/2. Acceleration structures are built once per mesh and process, cached by the node's
``key`` (a bounded LRU, ``CACHE_MESHES``).

The sign, by the kind of mesh:

- Closed (every edge shared by two faces with opposite winding): w is an integer, constant on each
  component of space minus the triangles, and it grows by exactly 1 across a face against its
  normal. So each face has an integer w on its front side, ``front`` (measured once, by libigl's
  fast winding number just in front of and behind its centroid), and a point's w is its closest
  face's ``front``, plus 1 if the point is behind the surface there by the angle-weighted
  pseudonormal test of its closest feature (face, edge or vertex; Bærentzen and Aanæs 2005).
  That is exact wherever the closest feature's faces agree on ``front`` and no triangle crosses
  them; faces that another triangle pierces (found once by casting every edge against the tree)
  or that fail the front/back check send their points to the fast winding number instead.
- Open: w is not an integer; every point's w comes from the fast winding number
  (``igl.fast_winding_number``, Barill et al. 2018), whose error on our meshes is far below
  ``WINDING_ERROR`` (measured: 4e-3 on an 82k-triangle sphere, away from the triangles).

Each point's value depends on that point and the mesh only (the tree's query, the fast winding
number and the numpy here are per point), so a point gets the same bits in any batch: sparse
meshing equals dense meshing.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np

from sdf.eval import triangle_kernels
from sdf.eval.bounds import bounds
from sdf.eval.gradient import _vg
from sdf.eval.interval import _interval
from sdf.eval.point import field
from sdf.eval.slope import lipschitz
from sdf.jit import ENABLED as JIT
from sdf.nodes.triangles import TriangleMesh

CACHE_MESHES = 8  # meshes whose acceleration structures a process keeps (least recently used go)
WINDING_ERROR = 0.02  # bound assumed on |fast winding number − w| at one point (see above)
BARY_TOL = 1e-9  # a closest point this close (in barycentric coordinates) to an edge is on it
FRONT_STEP = 1e-4  # the front/back probes of a face: this fraction of its shortest edge away
ROUNDING = 1e-12  # relative slack of the interval rule for the rounding of d(c) and |half|
SURFACE_TOL = 1e-12  # a point this close (a fraction of the bounds' diagonal) is on the triangles


class _Accel:
    """What one mesh's queries need, built once: the tree and, for a closed mesh, the tables of
    the pseudonormal sign (face, edge and vertex normals, each face's front winding number)."""

    def __init__(self, node: TriangleMesh):
        import igl  # imported on first use: only mesh nodes need it

        self.igl = igl
        self.v = np.ascontiguousarray(node.vertices, dtype=np.float64)
        self.f = np.ascontiguousarray(node.faces, dtype=np.int64)
        self.tree = igl.AABB()
        self.tree.init(self.v, self.f)
        corners = self.v[self.f]
        cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        length = np.linalg.norm(cross, axis=1)
        self.degenerate = ~(length > 0)
        self.normals = cross / np.where(self.degenerate, 1.0, length)[:, None]
        self.search = triangle_kernels.Tree(self.v, self.f, self.degenerate)
        diagonal = float(np.linalg.norm(np.subtract(node.hi, node.lo)))
        self.on_surface = SURFACE_TOL * diagonal  # closer than this is on the triangles (rounding)
        self.sides = node.closed
        if self.sides:
            self._side_tables(corners)

    def winding(self, points: np.ndarray) -> np.ndarray:
        """Fast winding number at each point (per point: the same value in any batch)."""
        if not len(points):
            return np.zeros(0)
        return self.igl.fast_winding_number(self.v, self.f, np.ascontiguousarray(points))

    def _side_tables(self, corners: np.ndarray) -> None:
        f, nf, nv = self.f, len(self.f), len(self.v)
        # Edge pseudonormals: the sum of the two faces' normals, per (face, local edge k).
        directed = np.stack([f[:, [1, 2]], f[:, [2, 0]], f[:, [0, 1]]], axis=1).reshape(-1, 2)
        undirected = np.sort(directed, axis=1)
        order = np.argsort(undirected[:, 0] * nv + undirected[:, 1], kind="stable")  # closed: each edge twice
        a, b = order[0::2], order[1::2]
        face_a, face_b = a // 3, b // 3
        self.front, ok = self._fronts(corners, face_a, face_b, undirected[a])
        edge_normals = np.empty((3 * nf, 3))
        edge_normals[a] = edge_normals[b] = self.normals[face_a] + self.normals[face_b]
        self.edge_normals = edge_normals.reshape(nf, 3, 3)
        edge_ok = np.empty(3 * nf, dtype=bool)
        edge_ok[a] = edge_ok[b] = ok[face_a] & ok[face_b] & (self.front[face_a] == self.front[face_b])
        self.edge_ok = edge_ok.reshape(nf, 3)
        # Vertex pseudonormals: incident face normals weighted by the face's angle there.
        vertex_normals = np.zeros((nv, 3))
        for k in range(3):
            u, w2 = corners[:, (k + 1) % 3] - corners[:, k], corners[:, (k + 2) % 3] - corners[:, k]
            cos = np.einsum("ij,ij->i", u, w2) / np.maximum(
                np.linalg.norm(u, axis=1) * np.linalg.norm(w2, axis=1), np.finfo(float).tiny)
            np.add.at(vertex_normals, f[:, k], np.arccos(np.clip(cos, -1.0, 1.0))[:, None] * self.normals)
        self.vertex_normals = vertex_normals
        low = np.full(nv, np.iinfo(np.int64).max)
        high = np.full(nv, np.iinfo(np.int64).min)
        good = np.ones(nv, dtype=bool)
        for k in range(3):
            np.minimum.at(low, f[:, k], self.front)
            np.maximum.at(high, f[:, k], self.front)
            np.logical_and.at(good, f[:, k], ok)
        self.vertex_ok = good & (low == high)
        self.face_ok = ok
        alpha, beta = _barycentric_rows(corners)
        self.rows = np.ascontiguousarray(np.concatenate(
            [self.normals, corners[:, 0], alpha, beta, self.front[:, None], ok[:, None]], axis=1,
            dtype=np.float64))  # what ``inside`` needs of each face, in one row

    def _fronts(self, corners: np.ndarray, face_a: np.ndarray, face_b: np.ndarray, edges: np.ndarray):
        """Each face's front winding number and whether it may be trusted (``ok``).

        Off the triangles w is constant on each component of space, so two faces that share an
        edge, neither degenerate nor crossed by another triangle, face the same component and
        have the same front w. Such faces form pieces; w is measured (fast winding number just
        in front of and behind the centroid, w_back = w_front + 1 checked) at a few faces of
        each piece, and the piece takes it where they agree. The faces of the pieces where they
        do not, and the crossed and degenerate faces, are measured one by one; they are ok when
        their own check holds (crossed and degenerate faces: never)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        nf = len(self.f)
        bad = self.degenerate | self._pierced(edges)
        joined = ~bad[face_a] & ~bad[face_b]
        graph = coo_matrix((np.ones(int(joined.sum()), dtype=np.int8), (face_a[joined], face_b[joined])),
                           shape=(nf, nf))
        count, piece = connected_components(graph, directed=False)
        by_piece = np.argsort(piece, kind="stable")
        starts = np.searchsorted(piece[by_piece], np.arange(count))
        sizes = np.diff(np.append(starts, nf))
        picks = np.unique(np.concatenate([by_piece[starts], by_piece[starts + (sizes - 1) // 2],
                                          by_piece[starts + sizes - 1]]))  # first, middle, last
        picks = picks[~bad[picks]]
        front_p, ok_p = self._measured(corners, picks)
        agree = np.ones(count, dtype=bool)
        value = np.zeros(count, dtype=np.int64)
        value[piece[picks]] = front_p
        np.logical_and.at(agree, piece[picks], ok_p & (front_p == value[piece[picks]]))
        front = value[piece]
        ok = agree[piece] & ~bad
        alone = np.flatnonzero(~ok)  # measured one by one
        if len(alone):
            front[alone], ok[alone] = self._measured(corners, alone)
            ok[alone] &= ~bad[alone]
        return front, ok

    def _measured(self, corners: np.ndarray, faces: np.ndarray):
        """Front winding numbers of the faces, by the fast winding number just in front of and
        behind each centroid, and whether both sides agree with w_back = w_front + 1."""
        tri = corners[faces]
        edges = np.stack([tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2], tri[:, 1] - tri[:, 0]], axis=1)
        shortest = np.linalg.norm(edges, axis=2).min(axis=1)
        centroid = tri.mean(axis=1)
        step = (FRONT_STEP * shortest)[:, None] * self.normals[faces]
        w = self.winding(np.concatenate([centroid + step, centroid - step]))
        front, back = w[:len(faces)], w[len(faces):]
        rounded = np.rint(front).astype(np.int64)
        return rounded, (np.abs(front - rounded) < 0.25) & (np.abs(back - rounded - 1) < 0.25)

    def _pierced(self, undirected: np.ndarray) -> np.ndarray:
        """Faces that cross another triangle: pierced by an edge, or owning a piercing edge.

        Two non-coplanar triangles that cross meet along a segment whose ends lie on edges of
        one or the other, so casting every edge (as a ray from one end, hits with 0 < t < 1)
        finds every crossing pair. ``undirected``: the mesh's edges (a < b), each once, sorted."""
        f, n = self.f, len(self.v)
        origin = np.ascontiguousarray(self.v[undirected[:, 0]])
        direction = np.ascontiguousarray(self.v[undirected[:, 1]] - origin)
        # The first hit before t = 1 of each edge (the tree stops at t = 1: cheap), then every hit
        # of the few edges that have one (on a clean mesh: none).
        first, _, _ = self.tree.intersect_ray_first(self.v, f, origin, direction, 1.0)
        some = np.flatnonzero(first >= 0)
        hits = self.tree.intersect_ray(self.v, f, origin[some], direction[some]) if len(some) else []
        pierced = np.zeros(len(f), dtype=bool)
        bad_edges = []
        for e, edge_hits in zip(some.tolist(), hits):
            for face, t, *_ in edge_hits:
                if 0.0 < t < 1.0 and not np.isin(undirected[e], f[face]).any():
                    pierced[face] = True
                    bad_edges.append(e)
        if bad_edges:  # and the faces that own a piercing edge
            bad = undirected[bad_edges, 0] * n + undirected[bad_edges, 1]
            for pair in ([0, 1], [1, 2], [2, 0]):
                ends = np.sort(f[:, pair], axis=1)
                pierced |= np.isin(ends[:, 0] * n + ends[:, 1], bad)
        return pierced

    def query(self, p: np.ndarray):
        """Distance, closest face and closest point of each point (float64): the compiled
        search of ``triangle_kernels`` (nogil: the mesher's threads query side by side), or its
        numpy reference bounded by libigl's tree (the same bits, far slower)."""
        squared, face, closest = triangle_kernels.closest(self.search, p, JIT, self._upper)
        return np.sqrt(squared), face, closest

    def _upper(self, p: np.ndarray) -> np.ndarray:
        """libigl's squared distances: a bound for the numpy search (its face's exact distance)."""
        return self.tree.squared_distance(self.v, self.f, np.ascontiguousarray(p))[0]

    def inside(self, p: np.ndarray, d: np.ndarray, face: np.ndarray, closest: np.ndarray) -> np.ndarray:
        """w > 1/2 at each point, from its closest point (closed meshes) or the winding number."""
        if not self.sides:
            return self.winding(p) > 0.5
        if JIT:
            result, ok = np.empty(len(p), dtype=bool), np.empty(len(p), dtype=bool)
            triangle_kernels.pseudonormal_sides(
                p, d, face, closest, self.rows, self.normals, self.edge_normals, self.edge_ok,
                self.vertex_normals, self.vertex_ok, self.f, self.on_surface, BARY_TOL, result, ok)
        else:
            result, ok = self._sides(p, d, face, closest)
        rest = np.flatnonzero(~ok)
        if len(rest):
            result[rest] = self.winding(p[rest]) > 0.5
        return result

    def _sides(self, p: np.ndarray, d: np.ndarray, face: np.ndarray, closest: np.ndarray):
        """``inside``'s pseudonormal test in numpy (the reference of ``pseudonormal_sides``):
        behind the closest feature, and whether that may be trusted."""
        row = np.take(self.rows, face, axis=0)  # one gather: normal, corner, bary, front, ok
        r0, r1, r2 = (closest[:, k] - row[:, 3 + k] for k in range(3))
        v = r0 * row[:, 6] + r1 * row[:, 7] + r2 * row[:, 8]
        w = r0 * row[:, 9] + r1 * row[:, 10] + r2 * row[:, 11]
        u = 1.0 - v - w
        offset = p - closest
        side = offset[:, 0] * row[:, 0] + offset[:, 1] * row[:, 1] + offset[:, 2] * row[:, 2]
        ok = row[:, 13] > 0
        # Closest points on an edge or a vertex (or of a degenerate face: nan) take the edge's or
        # the vertex's pseudonormal and flag; the rest (most) are inside their face.
        rows = np.flatnonzero(~((u > BARY_TOL) & (v > BARY_TOL) & (w > BARY_TOL)))
        if len(rows):
            bary = np.stack([u[rows], v[rows], w[rows]], axis=1)
            on = bary <= BARY_TOL  # the closest point is on the edge opposite each such vertex
            zeros = on.sum(axis=1)
            at = face[rows]
            normal = self.normals[at]
            good = ok[rows] & np.isfinite(bary).all(axis=1)
            edge = np.flatnonzero(zeros == 1)
            if len(edge):
                k = np.argmax(on[edge], axis=1)
                normal[edge] = self.edge_normals[at[edge], k]
                good[edge] &= self.edge_ok[at[edge], k]
            vertex = np.flatnonzero(zeros >= 2)
            if len(vertex):
                corner = self.f[at[vertex], np.argmin(on[vertex], axis=1)]
                normal[vertex] = self.vertex_normals[corner]
                good[vertex] &= self.vertex_ok[corner]
            o = offset[rows]
            side[rows] = o[:, 0] * normal[:, 0] + o[:, 1] * normal[:, 1] + o[:, 2] * normal[:, 2]
            ok[rows] = good
        result = row[:, 12] + (side < 0) > 0  # w = front + 1 behind: w > 1/2 is w ≥ 1
        ok &= (side != 0) | (d <= self.on_surface)  # on the surface either sign will do
        return result, ok


def _barycentric_rows(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per face, the vectors α, β with barycentric (1 − v − w, v, w), v = (q − a)·α and
    w = (q − a)·β of a point q in its plane (a: the first corner); nan for a degenerate face."""
    a = corners[:, 0]
    e0, e1 = corners[:, 1] - a, corners[:, 2] - a
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    denom = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(denom > 0, 1.0 / denom, np.nan)[:, None]
    return (d11[:, None] * e0 - d01[:, None] * e1) * scale, (d00[:, None] * e1 - d01[:, None] * e0) * scale


_CACHE: OrderedDict[str, _Accel] = OrderedDict()
_BUILDING: dict[str, threading.Lock] = {}  # per key, held by the thread building it
_LOCK = threading.Lock()


def accel(node: TriangleMesh) -> _Accel:
    """The mesh's acceleration structures, built on first use in this process (LRU by key); a
    thread that asks while another builds them waits for that build (the mesher's threads all
    ask at once)."""
    with _LOCK:
        found = _CACHE.get(node.key)
        if found is not None:
            _CACHE.move_to_end(node.key)
            return found
        building = _BUILDING.setdefault(node.key, threading.Lock())
    with building:
        with _LOCK:
            found = _CACHE.get(node.key)
            if found is not None:
                _CACHE.move_to_end(node.key)
                return found
        try:
            built = _Accel(node)
            with _LOCK:
                _CACHE[node.key] = built
                _CACHE.move_to_end(node.key)
                while len(_CACHE) > CACHE_MESHES:
                    _CACHE.popitem(last=False)
        finally:
            with _LOCK:
                _BUILDING.pop(node.key, None)
    return built


_LAST = threading.local()  # per thread and kind of question: the last one's mesh, arrays and answer


def remembered(kind: str, key: str, arrays: tuple, compute):
    """``compute()``, or this thread's last answer to the same kind of question about the same
    mesh at equal arrays (compared by content: kept as copies, so an array changed in place
    since is asked again)."""
    last = getattr(_LAST, kind, None)
    if last is not None and last[0] == key and all(
            a.shape == b.shape and np.array_equal(a, b) for a, b in zip(last[1], arrays)):
        return last[2]
    answer = compute()
    setattr(_LAST, kind, (key, tuple(np.array(a, copy=True) for a in arrays), answer))
    return answer


def signed(node: TriangleMesh, p: np.ndarray):
    """Signed distance, closest face, closest point and the unsigned distance at points p.

    A scene often names one scan several times (a bone's shell, the bone that bounds its infill,
    the infill's graded thickness), and its nodes see the same points, as one array or as
    equal ones (a field pass and a gradient pass); the last answer of this thread is kept with
    its points, so the same mesh at equal points is answered once (femur_infill at 256³: 2.7 M
    queried points for 0.65 M samples before the first memo, 69 k of the rest in the normals)."""
    acc = accel(node)
    q = np.ascontiguousarray(p, dtype=np.float64)

    def answer():
        d, face, closest = acc.query(q)
        inside = acc.inside(q, d, face, closest)
        return np.where(inside, -d, d), face, closest, d, acc

    return remembered("signed", node.key, (q,), answer)


@field.register
def _field(node: TriangleMesh, p):
    if not len(p):
        return np.zeros(0, dtype=p.dtype)
    return signed(node, p)[0].astype(p.dtype, copy=False)


@_vg.register
def _value_gradient(node: TriangleMesh, p, eps):
    value, face, closest, d, acc = signed(node, p)
    off = d > acc.on_surface  # on the surface (within rounding) the gradient is the face's normal
    safe = np.where(off, d, 1.0)
    g = np.where(off[:, None], (p - closest) / safe[:, None] * np.where(value < 0, -1.0, 1.0)[:, None],
                 acc.normals[face])
    return value, g


def winding_drift(area: float, distance: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Bound on |w(p) − w(c)| for |p − c| ≤ reach < distance = dist(c, triangles).

    The solid angle of a triangle T seen from q is ∫_T n·(y − q)/|y − q|³ dA; its gradient in q
    has the integrand (−n + 3 (n·u) u)/|y − q|³ with u the unit vector to y, of length
    √(1 + 3 (n·u)²) ≤ 2. So |∇w(q)| ≤ (1/4π) ∫ 2/|y − q|³ dA ≤ A/(2π ρ³), ρ = dist(q,
    triangles) ≥ distance − |q − c| along the segment from c to p, and integrating,
    |w(p) − w(c)| ≤ ∫₀^reach A/(2π (distance − s)³) ds = A/(4π) ((distance − reach)⁻² − distance⁻²).
    """
    near = np.maximum(distance - reach, np.finfo(float).tiny)
    return area / (4.0 * math.pi) * (1.0 / (near * near) - 1.0 / (distance * distance))


@_interval.register
def _interval_rule(node: TriangleMesh, center, half):
    """d over the box is within d(c) ± |half| (a distance is 1-Lipschitz). The sign is fixed
    over a box that misses the triangles when: the mesh is closed (w is constant there), or the
    winding number at the centre is farther from 1/2 than it can move over the box
    (``winding_drift``) plus twice ``WINDING_ERROR``. Otherwise the box gets ±(d + |half|).

    The scan named several times in a scene is bounded at the same boxes by each of its nodes:
    the last boxes' bounds are kept (``remembered``), and each node gets copies of them."""
    if not len(center):
        return np.zeros(0), np.zeros(0)
    lo, hi = remembered("interval", node.key, (center, half), lambda: _box_bounds(node, center, half))
    return lo.copy(), hi.copy()


def _box_bounds(node: TriangleMesh, center, half):
    """``_interval_rule``'s bounds, computed."""
    acc = accel(node)
    c = np.ascontiguousarray(center, dtype=np.float64)
    d, face, closest = acc.query(c)
    reach = np.sqrt(np.einsum("ij,ij->i", half, half))
    reach = reach + ROUNDING * (d + reach)  # d(c) and |half| are rounded: a few ulps of slack
    lo, hi = -(d + reach), d + reach
    clear = np.flatnonzero(d > reach)  # the box misses every triangle
    if len(clear):
        dc, rc = d[clear], reach[clear]
        if acc.sides:
            inside = acc.inside(c[clear], dc, face[clear], closest[clear])
            sure = np.ones(len(clear), dtype=bool)
        else:
            w = acc.winding(c[clear])
            margin = winding_drift(node.area, dc, rc) + 2.0 * WINDING_ERROR
            inside = w - margin > 0.5
            sure = inside | (w + margin < 0.5)
        rows = clear[sure]
        inside = inside[sure]
        dr, rr = d[rows], reach[rows]
        lo[rows] = np.where(inside, -(dr + rr), dr - rr)
        hi[rows] = np.where(inside, -(dr - rr), dr + rr)
    return lo, hi


def inside_reach(node: TriangleMesh) -> float:
    """How far past the vertices' box a point can be inside (computed w > 1/2).

    Closed: nowhere (w is 0 outside the hull of the vertices). Open: |w(q)| ≤ A/(4π ρ²) at
    distance ρ from every triangle (each triangle's solid angle is at most its area over ρ²), so
    the computed w stays below 1/2 once A/(4π ρ²) + WINDING_ERROR < 1/2."""
    if node.closed:
        return 0.0
    return math.sqrt(node.area / (4.0 * math.pi * (0.5 - WINDING_ERROR))) * (1 + 1e-9)


@bounds.register
def _bounds(node: TriangleMesh, pad: float = 0.0):
    grow = max(pad, inside_reach(node), 0.0)
    return np.asarray(node.lo) - grow, np.asarray(node.hi) + grow


@lipschitz.register
def _slope(node: TriangleMesh):
    """1 for a closed mesh (a true signed distance: the sign changes only on the triangles). An
    open mesh's field jumps from +d to −d across the w = 1/2 sheet that spans a hole, away from
    the triangles: no slope bound holds there, so inf (what ``lipschitz`` promises its users —
    the blend's scale, and any bound built on a child's slope — when none is known; the mesher
    and pruning rely on the interval rule above, which covers the jump)."""
    return 1.0 if node.closed else math.inf
