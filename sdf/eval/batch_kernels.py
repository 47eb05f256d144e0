"""Compiled batches of spheres and capsules (sdf.jit), the same arithmetic as sdf.eval.batch.

Each kernel performs, per child and point, exactly the operations of the numpy reference in
``sdf.eval.batch``, in the same order and the same dtype (the parameters ``q`` and the constants
``unit`` = [0, 1] come in the points' dtype), so their values agree to the last bit
(tests/test_batch_kernels.py). ``union`` and ``argmin2`` fuse a union's reduction (the smallest
and second-smallest value per point, by ``sdf.eval.point.reduce_min``'s running pass) without
the (C, N) array.
"""

from __future__ import annotations

import math

import numpy as np

from sdf.jit import kernel


@kernel(inline="always")  # no call (nor reference counts) in the loops that use it
def _sphere(q, c, x, y, z):
    dx = x - q[c, 0]
    dy = y - q[c, 1]
    dz = z - q[c, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) - q[c, 3]


@kernel(inline="always")  # no call (nor reference counts) in the loops that use it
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


@kernel(inline="always")  # no call (nor reference counts) in the loops that use it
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
def union(q, p, unit, capsule, smooth, out):
    """out[i]: the union's value at point i — the smallest child value, or with smooth = [k,
    k/4] in the points' dtype (k > 0) ``smooth_min`` of the two smallest, found by
    ``reduce_min``'s running pass over the children in order (unit: [0, 1, inf] in that dtype)."""
    zero, one, inf = unit[0], unit[1], unit[2]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        lo, se = inf, inf
        for c in range(q.shape[0]):
            v = _value(q, c, x, y, z, zero, one, capsule)
            hi = lo if lo > v else v
            se = se if se < hi else hi
            lo = lo if lo < v else v
        if smooth.shape[0]:
            h = smooth[0] - (se - lo)
            h = (h if (h > zero or h != h) else zero) / smooth[0]  # np.maximum(·, 0.0) / k
            lo = lo - smooth[1] * (h * h)
        out[i] = lo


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


@kernel(inline="always")
def _unit_vector(q, c, x, y, z, capsule):
    """``_batched_gradient`` of child c at one point (float64): its unit vector from the centre
    or the closest point of the segment (0 on it)."""
    dx, dy, dz = x - q[c, 0], y - q[c, 1], z - q[c, 2]
    if capsule:
        h = (dx * q[c, 3] + dy * q[c, 4] + dz * q[c, 5]) * q[c, 6]
        h = h if (h > 0.0 or h != h) else 0.0  # np.clip(·, 0, 1): numpy's maximum, then minimum
        h = h if (h < 1.0 or h != h) else 1.0
        dx, dy, dz = dx - h * q[c, 3], dy - h * q[c, 4], dz - h * q[c, 5]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length > 0:
        return dx / length, dy / length, dz / length
    return 0.0, 0.0, 0.0


@kernel(inline="always")  # no call (nor reference counts) in the loops that use it
def _unit_gradient(q, c, x, y, z, capsule, out, i, weight, add):
    """``_unit_vector`` times ``weight``, written (or added) to out[i]."""
    ux, uy, uz = _unit_vector(q, c, x, y, z, capsule)
    if add:
        out[i, 0] += weight * ux
        out[i, 1] += weight * uy
        out[i, 2] += weight * uz
    else:
        out[i, 0], out[i, 1], out[i, 2] = ux, uy, uz


@kernel
def union_gradient(q, p, first, second, low, second_value, k, capsule, out):
    """The gradient of a union of spheres or of capsules (float64), as
    ``_boolean_value_gradient`` forms it: the smallest child's, blended with the second's by the
    smooth minimum's h where h > 0 (k > 0)."""
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        _unit_gradient(q, first[i], x, y, z, capsule, out, i, 1.0, False)
        if k > 0:
            h = k - (second_value[i] - low[i])
            h = (h if (h > 0.0 or h != h) else 0.0) / k
            if h > 0:
                half = 0.5 * h
                keep = 1.0 - half
                out[i, 0], out[i, 1], out[i, 2] = keep * out[i, 0], keep * out[i, 1], keep * out[i, 2]
                _unit_gradient(q, second[i], x, y, z, capsule, out, i, half, True)


@kernel
def union_assess(q, centre, reach, capsule, k, margin, among, wide, low, high, mask):
    """``sdf.eval.prune.assess`` of a union of spheres or of capsules over boxes (float64):
    each child's range is its value at the box centre ± the box's half diagonal; low and high
    bound the (smooth) minimum as ``min_interval`` does, and mask[c, b] marks the children
    whose range starts within k (+ margin) of the smallest upper bound.

    ``wide`` (per box, where it has entries) is the half diagonal of a larger box about the same
    centre for the mask alone: the mesher bounds a block's samples but prunes for its normals'
    probes too. ``among`` (C, M), where it has rows, limits each box to the children it marks
    (those a box around it kept): the others start more than k above its smallest upper bound,
    so they change neither bound (their smooth-minimum weight clips to 0) and stay unmarked."""
    count = q.shape[0]
    lo, wide_lo = np.empty(count), np.empty(count)
    every, same = among.shape[0] == 0, wide.shape[0] == 0
    for b in range(centre.shape[0]):
        x, y, z, r = centre[b, 0], centre[b, 1], centre[b, 2], reach[b]
        w = r if same else wide[b]
        lowest, highest, widest = np.inf, np.inf, np.inf
        for c in range(count):
            if not (every or among[c, b]):
                lo[c] = wide_lo[c] = np.inf
                continue
            v = _value(q, c, x, y, z, 0.0, 1.0, capsule)
            lo[c], wide_lo[c] = v - r, v - w
            hi = v + r
            lowest = lo[c] if lo[c] < lowest else lowest
            highest = hi if hi < highest else highest
            widest = v + w if v + w < widest else widest
        if k > 0:
            total = 0.0
            for c in range(count):
                if lo[c] == np.inf:
                    continue
                bound = (k - (lo[c] - highest)) / k
                bound = bound if bound > 0.0 else 0.0
                bound = bound if bound < 1.0 else 1.0
                total += bound * bound
            sink = 0.25 * k * (total - 1.0 if total > 1.0 else 0.0)
            lowest = lowest - (sink if sink < 0.25 * k else 0.25 * k)
        for c in range(count):
            mask[c, b] = wide_lo[c] <= widest + k + margin
        low[b], high[b] = lowest, highest


@kernel
def gradients(q, p, rows, capsule, out):
    """out[i]: ``_batched_gradient``'s unit vector of child rows[i] at point i (float64)."""
    for i in range(p.shape[0]):
        _unit_gradient(q, rows[i], p[i, 0], p[i, 1], p[i, 2], capsule, out, i, 1.0, False)


MASKED_RUN = 256  # points of one group taken child by child (the inner loop runs over points)


@kernel
def masked_union(q, p, group, start, members, unit, capsule, smooth, out):
    """``union`` with each point's own children: point i takes the union of children
    members[start[g] … start[g + 1] − 1] (ascending) for g = group[i], so the leaf groups of a
    pruned union are evaluated in one pass, each bit for bit as its own restricted union (one
    child alone comes out as that child: h = 0 where the second is inf).

    Consecutive points of one group (a leaf's samples) go in runs of up to MASKED_RUN, child by
    child over the run: each point still meets its children in ascending order, and the loop
    over points is longer than the loop over a leaf's few children (S3: 30 % faster)."""
    zero, inf = unit[0], unit[2]
    one = unit[1]
    lo, se = np.empty(MASKED_RUN, dtype=p.dtype), np.empty(MASKED_RUN, dtype=p.dtype)
    first, count = 0, p.shape[0]
    while first < count:
        g = group[first]
        end = first + 1
        while end < count and end - first < MASKED_RUN and group[end] == g:
            end += 1
        m = end - first
        for j in range(m):
            lo[j], se[j] = inf, inf
        for s in range(start[g], start[g + 1]):
            c = members[s]
            for j in range(m):
                i = first + j
                v = _value(q, c, p[i, 0], p[i, 1], p[i, 2], zero, one, capsule)
                hi = lo[j] if lo[j] > v else v
                se[j] = se[j] if se[j] < hi else hi
                lo[j] = lo[j] if lo[j] < v else v
        if smooth.shape[0] and start[g + 1] - start[g] > 1:
            for j in range(m):
                h = smooth[0] - (se[j] - lo[j])
                h = (h if (h > zero or h != h) else zero) / smooth[0]
                out[first + j] = lo[j] - smooth[1] * (h * h)
        else:
            for j in range(m):
                out[first + j] = lo[j]
        first = end


@kernel
def masked_union_gradient(q, p, group, start, members, k, capsule, out):
    """``argmin2`` and ``union_gradient`` with each point's own children (as ``masked_union``):
    the gradient of its group's restricted union, or of its one child (float64)."""
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        g = group[i]
        s0, s1 = start[g], start[g + 1]
        a = members[s0]
        if s1 - s0 == 1:
            _unit_gradient(q, a, x, y, z, capsule, out, i, 1.0, False)
            continue
        b = members[s0 + 1]
        lo = _value(q, a, x, y, z, 0.0, 1.0, capsule)
        se = _value(q, b, x, y, z, 0.0, 1.0, capsule)
        if se < lo:
            lo, se, a, b = se, lo, b, a
        for s in range(s0 + 2, s1):
            c = members[s]
            v = _value(q, c, x, y, z, 0.0, 1.0, capsule)
            if v < lo:
                se, b = lo, a
                lo, a = v, c
            elif v < se:
                se, b = v, c
        _unit_gradient(q, a, x, y, z, capsule, out, i, 1.0, False)
        if k > 0:
            h = k - (se - lo)
            h = (h if (h > 0.0 or h != h) else 0.0) / k
            if h > 0:
                half = 0.5 * h
                keep = 1.0 - half
                out[i, 0], out[i, 1], out[i, 2] = keep * out[i, 0], keep * out[i, 1], keep * out[i, 2]
                _unit_gradient(q, b, x, y, z, capsule, out, i, half, True)
