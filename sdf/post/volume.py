"""Vertex normals of a mesh, and the step that gives a moved surface back its volume.

Decimation and smoothing move vertices; both then offset every vertex along its normal by one
common distance δ = ΔV / area (a few Newton steps), so the volume ends where it started without
changing the connectivity: the mesh stays exactly as closed and manifold as it was.
"""

from __future__ import annotations

import numpy as np

RESTORE_STEPS = 6  # Newton steps on δ; two or three usually reach 1e-12
RESTORE_RTOL = 1e-10  # relative volume error at which restoring stops
MAX_OFFSET_EDGES = 0.5  # never offset further than this many mean edge lengths in total


def volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume by the divergence theorem (as ``Mesh.volume``)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals, outward for outward-wound faces (+z where undefined)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    face_n = np.cross(b - a, c - a)  # length = 2 × area: area weighting for free
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], face_n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(length > 0, out / np.where(length > 0, length, 1.0), np.array([0.0, 0.0, 1.0]))


def restore_volume(vertices: np.ndarray, faces: np.ndarray, target: float) -> np.ndarray:
    """``vertices`` offset along their normals so that the volume equals ``target``.

    The offset is capped at ``MAX_OFFSET_EDGES`` mean edge lengths, so a mesh that lost far more
    volume than a thin layer can hold is not inflated into itself; it then keeps what is left.
    """
    v = np.array(vertices, dtype=np.float64)
    edges = v[faces[:, [1, 2, 0]]] - v[faces]
    budget = MAX_OFFSET_EDGES * float(np.linalg.norm(edges, axis=2).mean())
    moved = 0.0
    for _ in range(RESTORE_STEPS):
        current = volume(v, faces)
        if abs(current - target) <= RESTORE_RTOL * abs(target):
            break
        a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
        area = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())
        delta = float(np.clip((target - current) / area, -budget - moved, budget - moved))
        if delta == 0.0:
            break
        v += delta * vertex_normals(v, faces)
        moved += delta
    return v
