"""A triangle mesh as a field (SPEC 6.1): the signed Euclidean distance to its triangles.

The value is the distance to the nearest triangle, negative where the generalized winding number
of the triangles is above 1/2 (``sdf.eval.triangles`` computes it). The node holds the triangles
and the facts about them that are fixed at build: whether the mesh is closed, its area and its
bounds, and ``key``, the cache key of its acceleration structures in each process.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from sdf.nodes.base import Node


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def weld_exact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same triangles with equal vertices merged (an STL is a triangle soup), the vertices in
    first-use order; nothing moves, so the field is unchanged. (−0.0 becomes 0.0 first, so equal
    coordinates have equal bits; NaN is refused before, by ``check_triangles``.)

    >>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 0], [0, 0, 1]])
    >>> w, f = weld_exact(v, np.array([[0, 1, 2], [3, 4, 5]]))
    >>> w.tolist(), f.tolist()
    ([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [[0, 1, 2], [1, 0, 3]])
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64) + 0.0
    if not len(v):
        return v, faces
    bits = v.view(np.uint64)  # (V, 3): a stable integer sort groups equal rows, first use first
    order = np.lexsort((bits[:, 2], bits[:, 1], bits[:, 0]))
    rows = bits[order]
    new = np.empty(len(order), dtype=bool)
    new[0] = True
    np.any(rows[1:] != rows[:-1], axis=1, out=new[1:])
    first = order[new]  # each group's first occurrence (lexsort is stable)
    rank = np.empty(len(first), dtype=np.int64)
    by_use = np.argsort(first, kind="stable")
    rank[by_use] = np.arange(len(first))
    inverse = np.empty(len(v), dtype=np.int64)
    inverse[order] = rank[np.cumsum(new) - 1]
    return v[first[by_use]], inverse[faces]


def is_closed(faces: np.ndarray) -> bool:
    """Every edge shared by exactly two faces that run it in opposite directions."""
    tail = faces.reshape(-1)
    head = faces[:, [1, 2, 0]].reshape(-1)
    if np.any(tail == head):
        return False  # a face with a repeated vertex
    n = int(faces.max()) + 1 if len(faces) else 0
    forward = np.sort(tail * n + head)  # directed edge (a, b) as one integer
    if np.any(forward[1:] == forward[:-1]):
        return False  # a directed edge used twice: a non-manifold edge or a flipped neighbour
    return bool(np.array_equal(forward, np.sort(head * n + tail)))


def triangles_key(vertices: np.ndarray, faces: np.ndarray) -> str:
    """"sha256:" of the triangles' corner coordinates (float64, little-endian): the same key for
    the same triangles however their vertices are numbered."""
    corners = np.ascontiguousarray(vertices[faces], dtype="<f8")
    return "sha256:" + hashlib.sha256(corners.tobytes()).hexdigest()


OF_CACHE_MESHES = 8  # nodes that TriangleMesh.of keeps by the bytes of its input (least recent go)
OF_CACHE_BYTES = 512 << 20  # and at most this many bytes of their vertices and faces


@dataclass(frozen=True, eq=False)
class TriangleMesh(Node):
    """Triangles as a field: signed distance, negative where the winding number is above 1/2.

    Build it with :meth:`of`, which validates nothing (``sdf.io.readers.check_triangles`` does)
    but welds bitwise-equal vertices and fixes the derived facts.

    >>> import numpy as np
    >>> tet = TriangleMesh.of([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
    ...                       [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> tet.closed, len(tet.faces), tet.key[:7]
    (True, 4, 'sha256:')
    """

    vertices: np.ndarray = field(repr=False)  # (V, 3) float64, read-only
    faces: np.ndarray = field(repr=False)  # (F, 3) int64, read-only, into vertices
    key: str = ""  # "sha256:" of the triangles: the per-process cache key of the accelerations
    closed: bool = False  # every edge shared by two faces with opposite winding
    area: float = 0.0  # total area of the triangles
    lo: tuple[float, float, float] = (0.0, 0.0, 0.0)  # bounds of the vertices
    hi: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def of(cls, vertices, faces) -> TriangleMesh:
        """The node of these triangles, welded, with its facts. The same input (bit for bit) gives
        the same node, from a bounded LRU keyed by the sha256 of the input's bytes
        (``OF_CACHE_MESHES`` nodes, ``OF_CACHE_BYTES`` of arrays): a scene naming an asset is
        built per request, and the weld and the closedness check cost far more than the hash."""
        v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
        digest = hashlib.sha256(np.array([len(v), len(f)], dtype="<i8").tobytes())
        digest.update(memoryview(v).cast("B"))
        digest.update(memoryview(f).cast("B"))
        digest = digest.digest()
        with _BUILT_LOCK:
            found = _BUILT.get(digest)
            if found is not None:
                _BUILT.move_to_end(digest)
                return found
        made = cls._welded(v, f)  # outside the lock: a second thread may build it too, harmlessly
        size = made.vertices.nbytes + made.faces.nbytes
        if size <= OF_CACHE_BYTES:
            with _BUILT_LOCK:
                _BUILT[digest] = made
                while len(_BUILT) > OF_CACHE_MESHES or sum(
                        m.vertices.nbytes + m.faces.nbytes for m in _BUILT.values()) > OF_CACHE_BYTES:
                    _BUILT.popitem(last=False)
        return made

    @classmethod
    def _welded(cls, v: np.ndarray, f: np.ndarray) -> TriangleMesh:
        v, f = weld_exact(v, f)
        corners = v[f]
        area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                    axis=1).sum()
        used = np.zeros(len(v), dtype=bool)
        used[f.reshape(-1)] = True
        used = v[used]
        return cls(vertices=_frozen(v), faces=_frozen(f), key=triangles_key(v, f), closed=is_closed(f),
                   area=float(area), lo=tuple(map(float, used.min(axis=0))),
                   hi=tuple(map(float, used.max(axis=0))))

    def __repr__(self) -> str:
        return (f"TriangleMesh(triangles={len(self.faces)}, closed={self.closed}, "
                f"key={self.key[:15]}…)")


_BUILT: OrderedDict[bytes, TriangleMesh] = OrderedDict()
_BUILT_LOCK = threading.Lock()
