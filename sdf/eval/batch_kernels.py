"""Compiled batches of spheres and capsules (sdf.jit), the same arithmetic as sdf.eval.batch.

Each kernel performs, per child and point, exactly the operations of the numpy reference in
``sdf.eval.batch``, in the same order and the same dtype (the parameters ``q`` and the constants
``unit`` = [0, 1] come in the points' dtype), so their values agree to the last bit
(tests/test_batch_kernels.py). ``*_min2`` kernels fuse the union's reduction: the smallest and
second-smallest value per point by the same running pass as ``sdf.eval.point.reduce_min``,
without the (C, N) array.
"""

from __future__ import annotations

import math

from sdf.jit import kernel


@kernel
def _sphere(q, c, x, y, z):
    dx = x - q[c, 0]
    dy = y - q[c, 1]
    dz = z - q[c, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) - q[c, 3]


@kernel
def _capsule(q, c, x, y, z, zero, one):
    px = x - q[c, 0]
    py = y - q[c, 1]
    pz = z - q[c, 2]
    bx, by, bz = q[c, 3], q[c, 4], q[c, 5]
    h = (px * bx + py * by + pz * bz) * q[c, 6]
    if h < zero:
        h = zero
    elif h > one:
        h = one
    dx = px - h * bx
    dy = py - h * by
    dz = pz - h * bz
    return math.sqrt(dx * dx + dy * dy + dz * dz) - q[c, 7]


@kernel
def _value(q, c, x, y, z, zero, one, capsule):
    if capsule:
        return _capsule(q, c, x, y, z, zero, one)
    return _sphere(q, c, x, y, z)


@kernel
def rows(q, p, unit, capsule, out):
    """out[c, i]: child c's value at point i."""
    zero, one = unit[0], unit[1]
    for c in range(q.shape[0]):
        for i in range(p.shape[0]):
            out[c, i] = _value(q, c, p[i, 0], p[i, 1], p[i, 2], zero, one, capsule)


@kernel
def min2(q, p, unit, capsule, low, second):
    """low[i], second[i]: the smallest and second-smallest child value at point i (both start
    at +inf), by reduce_min's running pass over the children in order."""
    zero, one = unit[0], unit[1]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        lo, se = low[i], second[i]
        for c in range(q.shape[0]):
            v = _value(q, c, x, y, z, zero, one, capsule)
            hi = lo if lo > v else v  # np.maximum(low, row)
            se = se if se < hi else hi  # np.minimum(second, …)
            lo = lo if lo < v else v  # np.minimum(low, row)
        low[i], second[i] = lo, se


@kernel
def argmin2(q, p, unit, capsule, first, second, low, second_value):
    """Per point i: the children with the smallest and second-smallest value (the first one on
    ties, as np.argmin of the rows and of the rows with the first masked), and those values."""
    zero, one = unit[0], unit[1]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        lo = _value(q, 0, x, y, z, zero, one, capsule)
        se = _value(q, 1, x, y, z, zero, one, capsule)
        a, b = 0, 1
        if se < lo:
            lo, se, a, b = se, lo, 1, 0
        for c in range(2, q.shape[0]):
            v = _value(q, c, x, y, z, zero, one, capsule)
            if v < lo:
                se, b = lo, a
                lo, a = v, c
            elif v < se:
                se, b = v, c
        first[i], second[i], low[i], second_value[i] = a, b, lo, se
