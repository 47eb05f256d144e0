"""A triangle mesh as a field (SPEC 6.1): the signed Euclidean distance to its triangles.

The value is the distance to the nearest triangle, negative where the generalized winding number
of the triangles is above 1/2 (``sdf.eval.triangles`` computes it). The node holds the triangles
and the facts about them that are fixed at build: whether the mesh is closed, its area and its
bounds, and ``key``, the cache key of its acceleration structures in each process.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from sdf.nodes.base import Node


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def weld_exact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same triangles with bitwise-equal vertices merged (an STL is a triangle soup), the
    vertices in first-use order; nothing moves, so the field is unchanged."""
    unique, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # keep the file's order of the vertices kept
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces]


def is_closed(faces: np.ndarray) -> bool:
    """Every edge shared by exactly two faces that run it in opposite directions."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if np.any(directed[:, 0] == directed[:, 1]):
        return False  # a face with a repeated vertex
    forward = np.unique(directed, axis=0)
    if len(forward) != len(directed):
        return False  # a directed edge used twice: a non-manifold edge or a flipped neighbour
    backward = np.unique(directed[:, ::-1], axis=0)
    return bool(np.array_equal(forward, backward))


def triangles_key(vertices: np.ndarray, faces: np.ndarray) -> str:
    """"sha256:" of the triangles' corner coordinates (float64, little-endian): the same key for
    the same triangles however their vertices are numbered."""
    corners = np.ascontiguousarray(vertices[faces], dtype="<f8")
    return "sha256:" + hashlib.sha256(corners.tobytes()).hexdigest()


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
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        v, f = weld_exact(v, f)
        corners = v[f]
        area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                    axis=1).sum()
        used = v[np.unique(f)]
        return cls(vertices=_frozen(v), faces=_frozen(f), key=triangles_key(v, f), closed=is_closed(f),
                   area=float(area), lo=tuple(map(float, used.min(axis=0))),
                   hi=tuple(map(float, used.max(axis=0))))

    def __repr__(self) -> str:
        return (f"TriangleMesh(triangles={len(self.faces)}, closed={self.closed}, "
                f"key={self.key[:15]}…)")
