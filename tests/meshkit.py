"""Test meshes built without the rest of sdf: marching cubes of analytic fields.

Fields are negative inside. The grid is padded with an outside value so the
surface closes, and exact zeros are nudged so no vertex is duplicated.
"""

from __future__ import annotations

import numpy as np
import trimesh
from skimage.measure import marching_cubes

from sdf.mesh.indexed import Mesh


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _sphere_field(p, radius, center):
    return np.linalg.norm(p - center, axis=-1) - radius


def _sphere_normals(p, radius, center):
    return _unit(p - center)


def _torus_field(p, major, minor, center):
    q = p - center
    ring = np.hypot(q[..., 0], q[..., 1]) - major
    return np.hypot(ring, q[..., 2]) - minor


def _torus_normals(p, major, minor, center):
    q = p - center
    rho = np.hypot(q[:, 0], q[:, 1])
    ring = np.stack([q[:, 0] / rho * major, q[:, 1] / rho * major, np.zeros(len(q))], axis=1)
    return _unit(q - ring)


def _march(field, normals, lo, hi, n: int) -> Mesh:
    """Mesh the zero set of ``field`` on an n-cell grid over [lo, hi] (longest side)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    h = float((hi - lo).max()) / n
    shape = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = field(grid).astype(np.float32)
    values[values == 0] = 1e-7
    values = np.pad(values, 1, constant_values=1.0)
    verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(h, h, h))
    verts = verts + (lo - h)  # undo the pad, move to the grid origin
    return Mesh(verts, faces.astype(np.int64), normals(verts))


def sphere(radius: float = 1.0, center=(0.0, 0.0, 0.0), n: int = 32) -> Mesh:
    """A marching-cubes sphere on an n-cell grid."""
    c = np.asarray(center, float)
    m = 1.2 * radius
    return _march(lambda p: _sphere_field(p, radius, c),
                  lambda p: _sphere_normals(p, radius, c), c - m, c + m, n)


def torus(major: float = 1.0, minor: float = 0.35, n: int = 48) -> Mesh:
    """A marching-cubes torus in the xy-plane, centred at the origin."""
    c = np.zeros(3)
    r = major + minor + 0.1
    lo, hi = (-r, -r, -minor - 0.1), (r, r, minor + 0.1)
    return _march(lambda p: _torus_field(p, major, minor, c),
                  lambda p: _torus_normals(p, major, minor, c), lo, hi, n)


def icosphere(subdivisions: int = 3, radius: float = 1.0) -> Mesh:
    """trimesh's icosphere as a Mesh (exact vertex normals)."""
    t = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v = np.asarray(t.vertices, float)
    return Mesh(v, np.asarray(t.faces, np.int64), _unit(v))


def big_sphere() -> Mesh:
    """A sphere with more than 65,535 vertices (the 32-bit glTF index path)."""
    mesh = sphere(n=150)
    assert len(mesh.vertices) > 65535
    return mesh


def union(*meshes: Mesh) -> Mesh:
    """Disjoint union: concatenate vertices and offset face indices."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.vstack([m.vertices for m in meshes]),
        np.vstack([m.faces + o for m, o in zip(meshes, offsets)]),
        np.vstack([m.normals for m in meshes]),
    )
