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
from sdf.jit import ENABLED

if ENABLED:
    from sdf.eval import batch_kernels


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


def _compiled_rows(children: tuple, p: np.ndarray, capsule: bool) -> np.ndarray:
    out = np.empty((len(children), len(p)), dtype=p.dtype)
    q = _parameters(children).astype(p.dtype, copy=False)
    batch_kernels.rows(q, np.ascontiguousarray(p), np.array([0, 1], dtype=p.dtype), capsule, out)
    return out


def spheres(children: tuple[n.Sphere, ...], p: np.ndarray) -> np.ndarray:
    """(C, N) distances of the points to each sphere."""
    if ENABLED:
        return _compiled_rows(children, p, False)
    return spheres_numpy(children, p)


def capsules(children: tuple[n.Capsule, ...], p: np.ndarray) -> np.ndarray:
    """(C, N) distances of the points to each capsule."""
    if ENABLED:
        return _compiled_rows(children, p, True)
    return capsules_numpy(children, p)


def spheres_numpy(children: tuple[n.Sphere, ...], p: np.ndarray) -> np.ndarray:
    """The reference of ``spheres``."""
    q = _parameters(children).astype(p.dtype, copy=False)
    dx = p[:, 0][None, :] - q[:, 0:1]
    dy = p[:, 1][None, :] - q[:, 1:2]
    dz = p[:, 2][None, :] - q[:, 2:3]
    return np.sqrt(dx * dx + dy * dy + dz * dz) - q[:, 3:4]


def capsules_numpy(children: tuple[n.Capsule, ...], p: np.ndarray) -> np.ndarray:
    """The reference of ``capsules``."""
    q = _parameters(children).astype(p.dtype, copy=False)
    ax, ay, az, bx, by, bz, inv_len2, r = (q[:, i : i + 1] for i in range(8))
    px = p[:, 0][None, :] - ax
    py = p[:, 1][None, :] - ay
    pz = p[:, 2][None, :] - az
    h = np.clip((px * bx + py * by + pz * bz) * inv_len2, 0.0, 1.0)
    dx, dy, dz = px - h * bx, py - h * by, pz - h * bz
    return np.sqrt(dx * dx + dy * dy + dz * dz) - r


BATCH_EVALUATORS = {n.Sphere: spheres, n.Capsule: capsules}


def homogeneous(children: tuple[n.Node, ...]) -> type | None:
    """The batchable type of children that are all of it (two or more; compiled kernels only)."""
    if not ENABLED or len(children) < 2:
        return None
    kind = type(children[0])
    if kind not in BATCH_EVALUATORS or any(type(c) is not kind for c in children):
        return None
    return kind


def union_values(children: tuple[n.Node, ...], p: np.ndarray, k: float) -> np.ndarray | None:
    """A union's values (smooth radius k) for children all spheres or all capsules, in one
    compiled pass: ``reduce_min`` of ``batched_values`` bit for bit; None otherwise."""
    kind = homogeneous(children)
    if kind is None:
        return None
    q = _parameters(children).astype(p.dtype, copy=False)
    out = np.empty(len(p), dtype=p.dtype)
    smooth = np.array([k, k * 0.25] if k > 0 else [], dtype=p.dtype)
    batch_kernels.union(q, np.ascontiguousarray(p), np.array([0, 1, np.inf], dtype=p.dtype), kind is n.Capsule,
                        smooth, out)
    return out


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


def smallest_two_indexed(children: tuple[n.Node, ...], p: np.ndarray):
    """The two smallest child values per point and the children that give them: (first, second,
    low, second_value), first and second as np.argmin picks them (the first on ties), for
    children all spheres or all capsules (None otherwise): the gradient's compiled path."""
    kind = homogeneous(children)
    if kind is None:
        return None
    q = _parameters(children).astype(p.dtype, copy=False)
    first, second = np.empty(len(p), dtype=np.int64), np.empty(len(p), dtype=np.int64)
    low, second_value = np.empty(len(p), dtype=p.dtype), np.empty(len(p), dtype=p.dtype)
    batch_kernels.argmin2(q, np.ascontiguousarray(p), np.array([0, 1], dtype=p.dtype), kind is n.Capsule,
                          first, second, low, second_value)
    return first, second, low, second_value


def union_gradient(children: tuple[n.Node, ...], p: np.ndarray, first, second, low, second_value, k: float,
                   out: np.ndarray) -> None:
    """The gradient (float64) of a union of all spheres or all capsules into ``out``, from
    ``smallest_two_indexed``'s answer: the compiled form of the boolean gradient rule."""
    q = _parameters(children)
    batch_kernels.union_gradient(q, np.ascontiguousarray(p, dtype=np.float64), first, second, low,
                                 second_value, float(k), type(children[0]) is n.Capsule, out)


def union_assess(children: tuple[n.Node, ...], center: np.ndarray, half: np.ndarray, k: float, margin: float,
                 among: np.ndarray | None = None, grow: float = 0.0):
    """``prune.assess`` of a union of all spheres or all capsules, compiled: (low, high, mask)
    over the boxes; None where the children are not all of one batchable type. ``among``
    (children, boxes) limits each box to the children a box around it kept; ``grow`` widens
    the boxes by that much on every side for the mask alone."""
    kind = homogeneous(children)
    if kind is None:
        return None
    center = np.ascontiguousarray(center, dtype=np.float64)
    reach = np.sqrt(np.einsum("ij,ij->i", half, half))
    low, high = np.empty(len(center)), np.empty(len(center))
    mask = np.empty((len(children), len(center)), dtype=bool)
    among = np.zeros((0, 0), dtype=bool) if among is None else np.ascontiguousarray(among)
    wide = np.sqrt(np.einsum("ij,ij->i", half + grow, half + grow)) if grow > 0 else np.zeros(0)
    batch_kernels.union_assess(_parameters(children), center, reach, kind is n.Capsule, float(k), float(margin),
                               among, wide, low, high, mask)
    return low, high, mask


def masked_union_values(root: n.Union, p: np.ndarray, group: np.ndarray, start: np.ndarray,
                        members: np.ndarray) -> np.ndarray:
    """Each point's value in its own pruned form of the union ``root`` of spheres or capsules:
    point i keeps the children members[start[g] … start[g + 1] − 1] for g = group[i]. One
    compiled pass, bit for bit each restricted tree's own evaluation."""
    q = _parameters(root.children).astype(p.dtype, copy=False)
    k = root.smooth
    out = np.empty(len(p), dtype=p.dtype)
    smooth = np.array([k, k * 0.25] if k > 0 else [], dtype=p.dtype)
    batch_kernels.masked_union(q, np.ascontiguousarray(p), group, start, members, np.array([0, 1, np.inf], dtype=p.dtype),
                               type(root.children[0]) is n.Capsule, smooth, out)
    return out


def masked_union_gradient(root: n.Union, p: np.ndarray, group: np.ndarray, start: np.ndarray,
                          members: np.ndarray) -> np.ndarray:
    """Each point's gradient (float64) in its own pruned tree of the fused union ``root``."""
    out = np.empty((len(p), 3))
    batch_kernels.masked_union_gradient(_parameters(root.children), np.ascontiguousarray(p, dtype=np.float64),
                                        group, start, members, float(root.smooth),
                                        type(root.children[0]) is n.Capsule, out)
    return out
