"""Many primitives of one type evaluated in one pass: (C children) × (N points) arrays.

Scenes with hundreds of spheres or capsules under one boolean spend their time in per-child
numpy calls on small arrays; stacking the children's parameters turns those into a few calls on
(C, N) arrays. The formulas are elementwise, so a child's values do not depend on which other
children share the batch — pruning a batch leaves every remaining value bit-identical. Single
spheres and capsules are evaluated through the same formulas for the same reason.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sdf import nodes as n


@lru_cache(maxsize=65536)
def _row(node: n.Sphere | n.Capsule) -> tuple[float, ...]:
    """One child's parameters: centre and radius, or a, b − a, 1/|b − a|² and radius."""
    if isinstance(node, n.Sphere):
        return (*node.center, node.radius)
    a, b = np.asarray(node.a, dtype=np.float64), np.asarray(node.b, dtype=np.float64)
    ba = b - a
    length2 = float(ba @ ba)
    return (*a, *ba, 1.0 / length2 if length2 > 0 else 0.0, node.radius)


@lru_cache(maxsize=4096)
def _parameters(children: tuple[n.Node, ...]) -> np.ndarray:
    return np.array([_row(c) for c in children], dtype=np.float64)


def spheres(children: tuple[n.Sphere, ...], p: np.ndarray) -> np.ndarray:
    """(C, N) distances of the points to each sphere."""
    q = _parameters(children).astype(p.dtype, copy=False)
    dx = p[:, 0][None, :] - q[:, 0:1]
    dy = p[:, 1][None, :] - q[:, 1:2]
    dz = p[:, 2][None, :] - q[:, 2:3]
    return np.sqrt(dx * dx + dy * dy + dz * dz) - q[:, 3:4]


def capsules(children: tuple[n.Capsule, ...], p: np.ndarray) -> np.ndarray:
    """(C, N) distances of the points to each capsule."""
    q = _parameters(children).astype(p.dtype, copy=False)
    ax, ay, az, bx, by, bz, inv_len2, r = (q[:, i : i + 1] for i in range(8))
    px = p[:, 0][None, :] - ax
    py = p[:, 1][None, :] - ay
    pz = p[:, 2][None, :] - az
    h = np.clip((px * bx + py * by + pz * bz) * inv_len2, 0.0, 1.0)
    dx, dy, dz = px - h * bx, py - h * by, pz - h * bz
    return np.sqrt(dx * dx + dy * dy + dz * dz) - r


BATCH_EVALUATORS = {n.Sphere: spheres, n.Capsule: capsules}


def batched_values(children: tuple[n.Node, ...], p: np.ndarray, single) -> np.ndarray:
    """(C, N) field values of every child; batchable types in one pass, others by ``single``."""
    out = np.empty((len(children), len(p)), dtype=p.dtype)
    by_type: dict[type, list[int]] = {}
    for i, c in enumerate(children):
        by_type.setdefault(type(c) if type(c) in BATCH_EVALUATORS else None, []).append(i)
    for kind, rows in by_type.items():
        if kind is None:
            for i in rows:
                out[i] = single(children[i], p)
        else:
            out[rows] = BATCH_EVALUATORS[kind](tuple(children[i] for i in rows), p)
    return out
