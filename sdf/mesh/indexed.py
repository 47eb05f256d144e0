"""The indexed triangle mesh that meshing returns, and its measures.

A :class:`Mesh` holds scene coordinates (Z-up), faces wound counter-clockwise
seen from outside, and unit outward vertex normals taken from the field
gradient. Measures are computed lazily and cached.

Examples
--------
>>> import numpy as np
>>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
>>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
>>> tet = Mesh(v, f, v - v.mean(axis=0))
>>> round(tet.volume * 6, 12), tet.euler_characteristic, tet.is_closed()
(1.0, 2, True)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sdf.eval.color import srgb_to_linear
from sdf.jit import ENABLED as JIT
from sdf.mesh import measure_kernels

__all__ = ["Mesh"]


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh.

    Parameters
    ----------
    vertices : numpy.ndarray
        (V, 3) float64 positions in scene coordinates (Z-up).
    faces : numpy.ndarray
        (F, 3) int64 vertex indices, counter-clockwise seen from outside.
    normals : numpy.ndarray
        (V, 3) float64 unit outward normals (from the field gradient).
    colors : numpy.ndarray, optional
        (V, 3) float64 sRGB vertex colours in 0..1 (SPEC §6.3), or None when the scene has none.
    """

    vertices: np.ndarray  # (V, 3) float64, scene coordinates
    faces: np.ndarray  # (F, 3) int64, CCW seen from outside
    normals: np.ndarray  # (V, 3) float64, unit outward
    colors: np.ndarray | None = None  # (V, 3) float64 sRGB in 0..1, or None

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        normals = np.ascontiguousarray(self.normals, dtype=np.float64).reshape(-1, 3)
        if normals.shape != vertices.shape:
            raise ValueError(
                f"normals must match vertices: got {normals.shape} for {vertices.shape}"
            )
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"face indices must lie in [0, {len(vertices)})")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "normals", normals)
        if self.colors is not None:
            colors = np.ascontiguousarray(self.colors, dtype=np.float64).reshape(-1, 3)
            if colors.shape != vertices.shape:
                raise ValueError(f"colors must match vertices: got {colors.shape} for {vertices.shape}")
            object.__setattr__(self, "colors", colors)

    @staticmethod
    def empty() -> Mesh:
        """A mesh with no vertices and no faces."""
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3)))

    def __repr__(self) -> str:
        return f"Mesh(vertices={len(self.vertices)}, triangles={len(self.faces)})"

    def export(self, fmt: str, compression: str = "none") -> bytes:
        """Serialise to bytes in ``fmt``; the same as :func:`sdf.io.export.export`.

        Parameters
        ----------
        fmt : str
            One of ``glb``, ``gltf``, ``obj``, ``stl``, ``ply``, ``off``, ``3mf`` (case-insensitive;
            the keys of :data:`sdf.io.export.EXPORTERS`).
        compression : str
            glb and gltf only: ``none``, ``quantize``, ``meshopt`` or ``draco`` (SPEC §6.5).

        Returns
        -------
        bytes
            The file's contents. glTF and GLB are Y-up (scene z becomes glTF y); the other
            formats keep the scene's axes.

        Raises
        ------
        ValueError
            If ``fmt`` is not a known format.

        Examples
        --------
        >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
        >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> tet = Mesh(v, f, v - v.mean(axis=0))
        >>> print(tet.export("off").decode(), end="")
        OFF
        4 4 0
        0 0 0
        1 0 0
        0 1 0
        0 0 1
        3 0 2 1
        3 0 1 3
        3 0 3 2
        3 1 2 3
        >>> tet.export("GLB")[:4], len(tet.export("stl"))
        (b'glTF', 284)
        >>> tet.export("dxf")
        Traceback (most recent call last):
          ...
        ValueError: unknown mesh format 'dxf': choose one of glb, gltf, obj, stl, ply, off, 3mf
        """
        from sdf.io.export import export

        return export(self, fmt, compression)

    @cached_property
    def linear_colors(self) -> np.ndarray | None:
        """The vertex colours in linear light (glTF's ``COLOR_0``), float32, or None."""
        return None if self.colors is None else srgb_to_linear(self.colors).astype(np.float32)

    # -- measures ---------------------------------------------------------

    @cached_property
    def _corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = self.vertices
        return v[self.faces[:, 0]], v[self.faces[:, 1]], v[self.faces[:, 2]]

    @cached_property
    def _face_measures(self) -> tuple[np.ndarray, np.ndarray]:
        """Per face (a, b, c): its area and a · (b × c), six times the signed volume of its
        tetrahedron with the origin (one compiled pass where sdf.jit is on, the same bits)."""
        if JIT and self.vertices.dtype == np.float64 and len(self.faces):
            areas, triples = np.empty(len(self.faces)), np.empty(len(self.faces))
            measure_kernels.face_measures(np.ascontiguousarray(self.vertices),
                                          np.ascontiguousarray(self.faces, dtype=np.int64), areas, triples)
            return areas, triples
        a, b, c = self._corners
        n = np.cross(b - a, c - a)
        areas = 0.5 * np.sqrt((n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1]) + n[:, 2] * n[:, 2])
        t = np.cross(b, c)
        return areas, a[:, 0] * t[:, 0] + a[:, 1] * t[:, 1] + a[:, 2] * t[:, 2]

    @cached_property
    def _face_areas(self) -> np.ndarray:
        return self._face_measures[0]

    @cached_property
    def _edge_lengths(self) -> np.ndarray:
        a, b, c = self._corners
        return np.linalg.norm(np.stack([b - a, c - b, a - c]), axis=2).ravel()

    @cached_property
    def _undirected_edges(self) -> np.ndarray:
        e = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        return np.unique(np.sort(e, axis=1), axis=0)

    @cached_property
    def volume(self) -> float:
        """Signed volume by the divergence theorem (positive when outward)."""
        return float(self._face_measures[1].sum() / 6.0)

    @cached_property
    def area(self) -> float:
        """Total surface area."""
        return float(self._face_areas.sum())

    @cached_property
    def edges(self) -> int:
        """Number of unique undirected edges."""
        return len(self._undirected_edges)

    @cached_property
    def euler_characteristic(self) -> int:
        """V - E + F, counting unique undirected edges."""
        return len(self.vertices) - self.edges + len(self.faces)

    @cached_property
    def components(self) -> int:
        """Connected components over shared vertices (isolated vertices excluded)."""
        if len(self.faces) == 0:
            return 0
        e = self._undirected_edges
        n = len(self.vertices)
        graph = coo_matrix((np.ones(len(e), np.int8), (e[:, 0], e[:, 1])), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        return len(np.unique(labels[self.faces[:, 0]]))

    @cached_property
    def genus(self) -> int:
        """Total genus, components - euler/2 (meaningful for closed orientable meshes)."""
        return self.components - self.euler_characteristic // 2

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the axis-aligned bounding box; NaN when empty."""
        if len(self.vertices) == 0:
            return np.full(3, np.nan), np.full(3, np.nan)
        v = self.vertices  # per column: a strided axis-0 reduction is far slower
        lo = np.array([v[:, k].min() for k in range(3)])
        return lo, np.array([v[:, k].max() for k in range(3)])

    def is_closed(self) -> bool:
        """True when each directed edge occurs exactly once and so does its reverse.

        That is: watertight, consistently oriented and edge-manifold.
        """
        if len(self.faces) == 0:
            return False
        e = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        n = np.int64(len(self.vertices))
        fwd = e[:, 0] * n + e[:, 1]
        rev = e[:, 1] * n + e[:, 0]
        fwd_sorted = np.sort(fwd)
        if np.any(fwd_sorted[1:] == fwd_sorted[:-1]):
            return False  # a directed edge used twice
        pos = np.searchsorted(fwd_sorted, rev)
        pos = np.minimum(pos, len(fwd_sorted) - 1)
        return bool(np.all(fwd_sorted[pos] == rev))

    def degenerate_faces(self) -> int:
        """Faces with a repeated index or (near) zero area.

        Zero area is ``area <= 1e-14 * mean_edge_length**2``.
        """
        if len(self.faces) == 0:
            return 0
        f = self.faces
        repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
        tiny = 1e-14 * float(self._edge_lengths.mean()) ** 2
        return int(np.count_nonzero(repeated | (self._face_areas <= tiny)))

    def to_manifold(self):
        """The same mesh as a ``manifold3d.Manifold`` (float32 positions)."""
        import manifold3d

        mesh = manifold3d.Mesh(
            vert_properties=np.ascontiguousarray(self.vertices, dtype=np.float32),
            tri_verts=np.ascontiguousarray(self.faces, dtype=np.uint32),
        )
        return manifold3d.Manifold(mesh)

    def check_manifold3d(self) -> None:
        """Raise ``ValueError`` unless manifold3d accepts the mesh without error."""
        import manifold3d

        status = self.to_manifold().status()
        if status != manifold3d.Error.NoError:
            raise ValueError(f"manifold3d rejected the mesh: {status.name}")

    def report(self) -> dict:
        """Counts and measures as a JSON-ready dict.

        Returns
        -------
        dict
            ``vertices``, ``triangles``, ``volume``, ``area``, ``euler_characteristic``,
            ``genus``, ``components``, ``bounds`` (``{"min": [x, y, z], "max": [x, y, z]}``, or
            None when the mesh is empty), ``min_edge_length`` and ``max_edge_length`` (0 when
            empty), ``closed`` (:meth:`is_closed`) and ``manifold`` (manifold3d accepts it).
            Every value is a plain Python number, bool, list, dict or None.

        Examples
        --------
        >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
        >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> r = Mesh(v, f, v - v.mean(axis=0)).report()
        >>> r["vertices"], r["triangles"], r["euler_characteristic"], r["genus"], r["components"]
        (4, 4, 2, 0, 1)
        >>> round(r["volume"] * 6, 12), r["bounds"], r["closed"], r["manifold"]
        (1.0, {'min': [0.0, 0.0, 0.0], 'max': [1.0, 1.0, 1.0]}, True, True)
        >>> empty = Mesh.empty().report()
        >>> empty["triangles"], empty["bounds"], empty["closed"], empty["manifold"]
        (0, None, False, False)
        """
        lo, hi = self.bounds
        lengths = self._edge_lengths
        return {
            "vertices": len(self.vertices),
            "triangles": len(self.faces),
            "volume": self.volume,
            "area": self.area,
            "euler_characteristic": self.euler_characteristic,
            "genus": self.genus,
            "components": self.components,
            "bounds": {"min": lo.tolist(), "max": hi.tolist()} if len(self.vertices) else None,
            "min_edge_length": float(lengths.min()) if lengths.size else 0.0,
            "max_edge_length": float(lengths.max()) if lengths.size else 0.0,
            "closed": self.is_closed(),
            "manifold": self._manifold3d_accepts(),
        }

    def _manifold3d_accepts(self) -> bool:
        if len(self.faces) == 0:
            return False
        try:
            self.check_manifold3d()
        except ValueError:
            return False
        return True
