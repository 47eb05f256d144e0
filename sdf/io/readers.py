"""Mesh readers: ``read_mesh(data, fmt)`` → (vertices (V, 3) float64, faces (F, 3) int64).

The inverse of ``sdf.io.export`` for the formats a ``mesh`` node takes (SPEC 6.1): stl (binary
and ascii), obj, ply, off and glb, parsed by trimesh (``process=False``: the file's vertices and
faces as they are, nothing merged or dropped). A glb is read as our writer writes it: glTF
(x, y, z) is scene (x, −z, y), with each glTF node's transform applied first, so an exported GLB
read back lands where it was.

Every problem is a ``ValueError`` whose message says what to fix.

>>> import numpy as np
>>> from sdf.io.export import export
>>> from sdf.mesh.indexed import Mesh
>>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
>>> vertices, faces = read_mesh(export(Mesh(v, f, v), "off"), "off")
>>> bool(np.array_equal(vertices, v)), bool(np.array_equal(faces, f))
(True, True)
>>> read_mesh(b"solid nothing", "ply")
Traceback (most recent call last):
  ...
ValueError: not a ply mesh: ...
"""

from __future__ import annotations

import io

import numpy as np

from sdf.io.export import MEDIA_TYPES

FORMATS = ("stl", "obj", "ply", "off", "glb")
MEDIA_FORMATS: dict[str, str] = {MEDIA_TYPES[fmt]: fmt for fmt in FORMATS}  # media type → format

__all__ = ["FORMATS", "MEDIA_FORMATS", "check_triangles", "read_mesh"]


def check_triangles(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validated copies: vertices (V, 3) float64 all finite, faces (F, 3) int64 in range, F ≥ 1.

    Every source of a ``mesh`` node (inline arrays, files, assets) goes through this check.

    >>> check_triangles([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]])
    Traceback (most recent call last):
      ...
    ValueError: face 0 has vertex index 3, but there are only 3 vertices (indices are 0-based)
    """
    try:
        v = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("vertices must be a list of [x, y, z] numbers") from None
    try:
        f = np.array(faces)
    except (TypeError, ValueError):
        raise ValueError("faces must be a list of [i, j, k] vertex indices") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be a list of [x, y, z], got shape {v.shape}")
    if f.size == 0:
        raise ValueError("the mesh has no triangles")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be triangles [i, j, k], got shape {f.shape}")
    if not (np.issubdtype(f.dtype, np.integer) or (np.issubdtype(f.dtype, np.floating)
                                                    and np.all(np.isfinite(f)) and np.all(f == np.round(f)))):
        raise ValueError("face indices must be integers")
    f = f.astype(np.int64)
    bad = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if len(bad):
        raise ValueError(f"vertex {int(bad[0])} has a NaN or infinite coordinate "
                         f"({len(bad)} such vertices)")
    out = np.flatnonzero(np.any((f < 0) | (f >= len(v)), axis=1))
    if len(out):
        i = int(out[0])
        index = int(f[i][(f[i] < 0) | (f[i] >= len(v))][0])
        raise ValueError(f"face {i} has vertex index {index}, but there are only {len(v)} vertices "
                         "(indices are 0-based)")
    return v, f


def _gltf_to_scene(v: np.ndarray) -> np.ndarray:
    """glTF (x, y, z) → scene (x, −z, y): the inverse of the writer's (x, z, −y)."""
    return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])


def _a(fmt: str) -> str:
    return ("an " if fmt in ("obj", "off") else "a ") + fmt


def read_mesh(data: bytes, fmt: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a mesh file's bytes in format ``fmt``.

    Raises ``ValueError`` if the format is not one of ``FORMATS``, the bytes are not a mesh of
    that format, or the mesh has no triangles, indices out of range, or NaN or infinite
    coordinates (``check_triangles``).
    """
    import trimesh  # imported here: the readers are the only users, and it takes 0.3 s to import

    fmt = str(fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"unknown mesh format {fmt!r}; use one of {', '.join(FORMATS)}")
    if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) == 0:
        raise ValueError(f"not {_a(fmt)} mesh: the file is empty")
    try:
        loaded = trimesh.load(io.BytesIO(bytes(data)), file_type=fmt, process=False, force="mesh")
    except Exception as exc:  # trimesh raises whatever its parser meets: report it, not crash
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"not {_a(fmt)} mesh: {reason[:200]}") from None
    if isinstance(loaded, list):  # several meshes: their triangles together
        loaded = trimesh.util.concatenate(loaded) if loaded else None
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"not {_a(fmt)} mesh: the file holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces)
    if faces.size == 0:
        raise ValueError(f"not {_a(fmt)} mesh: the file holds no triangles")
    if fmt == "glb" and len(vertices):
        vertices = _gltf_to_scene(vertices)
    return check_triangles(vertices, faces)
