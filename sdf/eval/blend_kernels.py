"""A blend of short skeletons summed in one compiled pass (sdf.jit): no per-child numpy calls.

A blob tree of many small skeletons (points, segments, short polylines) spends its time in
numpy calls on each child; here one kernel walks every child's segments per point and adds the
potentials. It performs ``sdf.eval.point.potential``'s operations in the same order and dtype —
every Python-float constant rounded to the points' dtype first, as numpy does when a Python
float meets an array — so the sum equals the numpy one to the last bit
(tests/test_blend_kernels.py). Blinn's kernel is left to numpy: its ``exp`` is numpy's own
SIMD code, which libm's need not match to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sdf import nodes as n
from sdf.eval.kernels import surface_level
from sdf.eval.segment_kernels import segment_value
from sdf.eval.segments import INDEX_MIN_SEGMENTS, _rows
from sdf.jit import kernel

KERNEL_CODES = {"wyvill": 0, "soft_object": 1, "metaball": 2}
# the kernels' Python-float constants, rounded to the points' dtype as numpy rounds them
CONSTANTS = (0.0, 1.0, 1.0 / 3.0, 3.0, 1.5, -22.0 / 9.0, 17.0 / 9.0, 4.0, 9.0, np.inf)


@dataclass(frozen=True)
class PackedBlend:
    rows: np.ndarray  # (S, 9) every child's segment rows, child after child
    start: np.ndarray  # (C,) each child's first row
    count: np.ndarray  # (C,) its rows
    constant: np.ndarray  # (C,) 1 where its radius is constant (min of squared distances)
    radius: np.ndarray  # (C,) that radius, in dtype
    falloff: np.ndarray  # (C,) in dtype
    code: np.ndarray  # (C,) KERNEL_CODES
    weight: np.ndarray  # (C,) weight × level, in dtype
    constants: np.ndarray  # CONSTANTS in dtype
    support: np.ndarray  # (C, 2) falloff × the largest and the smallest radius (float64)


@lru_cache(maxsize=4096)
def fusible(node: n.Blend) -> bool:
    """Whether every child is a short skeleton with a kernel this module computes exactly
    (cached by node: every block's pruned blend asks for its values and its normals)."""
    return len(node.children) > 1 and all(
        isinstance(c, n.Skeleton) and c.kernel in KERNEL_CODES and len(c.polyline) - 1 < INDEX_MIN_SEGMENTS
        for c in node.children)


@lru_cache(maxsize=65536)
def _child(child: n.Skeleton, iso: float, dtype) -> tuple:
    """One child's rows and constants (cached: a pruned blend shares its children's)."""
    level = surface_level(child.kernel, 1.0 / child.falloff, iso)
    return (_rows(child, dtype), float(child.radii.min()) == float(child.radii.max()), child.radii[0],
            child.falloff, KERNEL_CODES[child.kernel], child.weight * level,
            (child.falloff * float(child.radii.max()), child.falloff * float(child.radii.min())))


@lru_cache(maxsize=1024)
def packed(node: n.Blend, dtype) -> PackedBlend:
    """The blend's children as flat tables in ``dtype`` (built once per blend and dtype)."""
    dtype = np.dtype(dtype)
    parts = [_child(c, node.iso, dtype) for c in node.children]
    count = np.array([len(part[0]) for part in parts], np.int64)
    column = list(zip(*parts))
    return PackedBlend(np.ascontiguousarray(np.concatenate(column[0])), np.cumsum(count) - count, count,
                       np.array(column[1], np.int64), np.array(column[2], dtype),
                       np.array(column[3], dtype), np.array(column[4], np.int64),
                       np.array(column[5], dtype), np.array(CONSTANTS, dtype),
                       np.array(column[6], dtype=np.float64).reshape(-1, 2))


def potentials(node: n.Blend, p: np.ndarray) -> np.ndarray:
    """Σ of the children's potentials at p (N, 3), in p's dtype: ``_blend``'s ``total``."""
    b = packed(node, p.dtype)
    total = np.zeros(len(p), p.dtype)
    summed(b.rows, b.start, b.count, b.constant, b.radius, b.falloff, b.code, b.weight, b.constants,
           np.ascontiguousarray(p), total)
    return total


def potentials_gradient(node: n.Blend, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The blend's field at float64 points p (N, 3), bit for bit ``sdf.evaluate``'s, and its
    analytic gradient (sdf.eval.gradient's rule for blends, in one pass)."""
    b = packed(node, np.float64)
    p = np.ascontiguousarray(p, dtype=np.float64)
    total, grad = np.zeros(len(p)), np.zeros((len(p), 3))
    summed_gradient(b.rows, b.start, b.count, b.constant, b.radius, b.falloff, b.code, b.weight, b.constants,
                    p, total, grad)
    return (node.iso - total) * node.scale, grad * -node.scale


def assess(node: n.Blend, center: np.ndarray, half: np.ndarray):
    """``sdf.eval.prune.assess`` of a fusible blend over boxes, compiled: the field's bounds and
    the (children, boxes) mask of children whose potential may be nonzero there — the numpy
    ``potential_interval`` sums, in the same order and arithmetic (float64)."""
    b = packed(node, np.float64)
    center = np.ascontiguousarray(center, dtype=np.float64)
    reach = np.sqrt(np.einsum("ij,ij->i", half, half))
    total_lo, total_hi = np.zeros(len(center)), np.zeros(len(center))
    mask = np.empty((len(node.children), len(center)), dtype=bool)
    bounded(b.rows, b.start, b.count, b.support, b.code, b.weight, b.constants, center, reach, total_lo,
            total_hi, mask)
    return (node.iso - total_hi) * node.scale, (node.iso - total_lo) * node.scale, mask


@kernel
def _profile(code, u, k):
    """kernel_value(name, u) for u ≥ 0 (k: CONSTANTS in u's dtype)."""
    zero, one = k[0], k[1]
    if u >= one:
        return zero
    if code == 0:  # wyvill
        s = one - u * u
        return s * s * s
    if code == 1:  # soft_object: 1 + u²(−22/9 + u²(17/9 − u²·4/9))
        u2 = u * u
        return one + u2 * (k[5] + u2 * (k[6] - u2 * k[7] / k[8]))
    if u < k[2]:  # metaball
        return one - k[3] * u * u
    w = one - u
    return k[4] * (w * w)


@kernel
def summed(rows, start, count, constant, radius, falloff, code, weight, k, p, total):
    """total[i] += every child's potential at point i, child after child."""
    zero, one = k[0], k[1]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        acc = total[i]
        for c in range(start.shape[0]):
            first = start[c]
            best = k[9]  # +inf in the points' dtype
            measure = 0 if constant[c] else 2
            for s in range(first, first + count[c]):
                v = segment_value(rows, s, x, y, z, measure, zero, one)
                if v < best:
                    best = v
            ratio = math.sqrt(best) / radius[c] if constant[c] else best
            acc += weight[c] * _profile(code[c], ratio / falloff[c], k)
        total[i] = acc


@kernel
def _slope(code, u, k):
    """kernel_slope(name, u) for u ≥ 0: k'(u), 0 from u = 1 on."""
    if u >= k[1] or u <= k[0]:
        return 0.0
    if code == 0:  # wyvill: −6u(1 − u²)²
        s = 1.0 - u * u
        return -6.0 * u * (s * s)
    if code == 1:  # soft_object
        u2 = u * u
        return u * (-44.0 / 9.0 + u2 * (68.0 / 9.0 - u2 * 24.0 / 9.0))
    if u < k[2]:  # metaball
        return -6.0 * u
    return -3.0 * (1.0 - u)


@kernel
def summed_gradient(rows, start, count, constant, radius, falloff, code, weight, k, p, total, grad):
    """``summed`` (the same operations for total) and Σ of the potentials' gradients into grad:
    weight·k'(u)/falloff·∇ratio, ∇ratio from the segment attaining the minimum — (p − c)/|p − c|
    over the radius, less ratio·∇r/r where the radius varies along the segment."""
    zero, one = k[0], k[1]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        acc, gx, gy, gz = total[i], grad[i, 0], grad[i, 1], grad[i, 2]
        for c in range(start.shape[0]):
            first = start[c]
            best = k[9]
            seg = first
            measure = 0 if constant[c] else 2
            for s in range(first, first + count[c]):
                v = segment_value(rows, s, x, y, z, measure, zero, one)
                if v < best:
                    best, seg = v, s
            ratio = math.sqrt(best) / radius[c] if constant[c] else best
            u = ratio / falloff[c]
            acc += weight[c] * _profile(code[c], u, k)
            slope = weight[c] * _slope(code[c], u, k) / falloff[c]
            if slope == 0.0:
                continue
            pax, pay, paz = x - rows[seg, 0], y - rows[seg, 1], z - rows[seg, 2]
            bax, bay, baz, length2 = rows[seg, 3], rows[seg, 4], rows[seg, 5], rows[seg, 6]
            h = min(max((pax * bax + pay * bay + paz * baz) / length2, 0.0), 1.0)
            dx, dy, dz = pax - h * bax, pay - h * bay, paz - h * baz
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            if length > 0:
                dx, dy, dz = dx / length, dy / length, dz / length
            r = rows[seg, 7] + rows[seg, 8] * h
            if 0.0 < h < 1.0:
                change = ratio * rows[seg, 8] / length2
                dx, dy, dz = dx - change * bax, dy - change * bay, dz - change * baz
            scale = slope / r
            gx += scale * dx
            gy += scale * dy
            gz += scale * dz
        total[i], grad[i, 0], grad[i, 1], grad[i, 2] = acc, gx, gy, gz


@kernel
def bounded(rows, start, count, support, code, weight, k, centre, reach, total_lo, total_hi, mask):
    """Per box: Σ of each child's potential range (its distance at the centre ± the half
    diagonal, through the kernel, which decreases) into total_lo/total_hi, and mask[c, b]
    where child c's range is not exactly 0."""
    zero, one = k[0], k[1]
    for b in range(centre.shape[0]):
        x, y, z, r = centre[b, 0], centre[b, 1], centre[b, 2], reach[b]
        acc_lo, acc_hi = total_lo[b], total_hi[b]
        for c in range(start.shape[0]):
            best = k[9]
            for s in range(start[c], start[c] + count[c]):
                v = segment_value(rows, s, x, y, z, 0, zero, one)
                if v < best:
                    best = v
            distance = math.sqrt(best)
            d_lo = distance - r
            d_lo = d_lo if (d_lo > zero or d_lo != d_lo) else zero  # np.maximum(·, 0.0)
            d_hi = distance + r
            lo = weight[c] * _profile(code[c], d_hi / support[c, 1], k)
            hi = weight[c] * _profile(code[c], d_lo / support[c, 0], k)
            lo, hi = (lo if (lo < hi or lo != lo) else hi), (lo if (lo > hi or lo != lo) else hi)
            acc_lo += lo
            acc_hi += hi
            mask[c, b] = lo != 0 or hi != 0
        total_lo[b], total_hi[b] = acc_lo, acc_hi
