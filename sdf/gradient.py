"""Field gradients: analytic where cheap, central differences otherwise (for vertex normals)."""

from __future__ import annotations

import numpy as np

from sdf import nodes as n
from sdf.evaluate import evaluate

_OFFSETS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


CHUNK = 1 << 16  # points per batch of probes (6 probes each): bounded memory for any mesh


def central_difference(node: n.Node, points: np.ndarray, eps: float) -> np.ndarray:
    """∇f by central differences with step ``eps`` (six evaluations a point)."""
    p = np.asarray(points, dtype=np.float64)
    out = np.empty_like(p)
    for start in range(0, len(p), CHUNK):
        chunk = p[start : start + CHUNK]
        probes = (chunk[:, None, :] + eps * _OFFSETS[None, :, :]).reshape(-1, 3)
        v = evaluate(node, probes).reshape(-1, 3, 2)
        out[start : start + CHUNK] = (v[:, :, 0] - v[:, :, 1]) / (2.0 * eps)
    return out


def gradient(node: n.Node, points: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """∇f at ``points`` (N, 3) → (N, 3); exact for spheres and planes."""
    p = np.asarray(points, dtype=np.float64)
    if isinstance(node, n.Sphere):
        d = p - np.asarray(node.center)
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    if isinstance(node, n.Plane):
        return np.broadcast_to(np.asarray(node.normal), p.shape).copy()
    return central_difference(node, p, eps)


def normals(node: n.Node, points: np.ndarray, eps: float) -> np.ndarray:
    """Unit outward normals from the field gradient (zero gradients fall back to +z)."""
    g = gradient(node, points, eps)
    length = np.linalg.norm(g, axis=1, keepdims=True)
    fallback = np.array([0.0, 0.0, 1.0])
    return np.where(length > 0, g / np.where(length > 0, length, 1.0), fallback)
