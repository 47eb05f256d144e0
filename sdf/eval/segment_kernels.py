"""Compiled skeleton minima (sdf.jit): ``sdf.eval.segments``' per-point loops over segments.

``segment_value`` performs ``segments.segment_values``' operations for one (point, segment)
pair, in the same order and the points' dtype (``unit`` = [0, 1] in that dtype), so a minimum
taken here equals the numpy one to the last bit (tests/test_segment_kernels.py). Ties keep the
lowest segment index, as the numpy loops do.
"""

from __future__ import annotations

import math

from sdf.jit import kernel

MEASURES = {"squared": 0, "field": 1, "ratio": 2}


@kernel
def segment_value(q, s, x, y, z, measure, zero, one):
    pax = x - q[s, 0]
    pay = y - q[s, 1]
    paz = z - q[s, 2]
    bax, bay, baz = q[s, 3], q[s, 4], q[s, 5]
    h = (pax * bax + pay * bay + paz * baz) / q[s, 6]
    h = h if h > zero else zero  # np.maximum(·, 0.0)
    h = h if h < one else one  # np.minimum(·, 1.0)
    dx = pax - h * bax
    dy = pay - h * bay
    dz = paz - h * baz
    squared = dx * dx + dy * dy + dz * dz
    if measure == 0:
        return squared
    radius = q[s, 7] + q[s, 8] * h
    if measure == 1:
        return math.sqrt(squared) - radius
    return math.sqrt(squared) / radius


@kernel
def listed_minimum(q, p, lists, list_start, list_length, candidates, measure, unit, best, argmin):
    """For each point i with a list (lists[i] ≥ 0): the minimum over its candidate segments into
    best[i] (which holds +inf) and the first segment attaining it into argmin[i]."""
    zero, one = unit[0], unit[1]
    for i in range(p.shape[0]):
        cell = lists[i]
        if cell < 0:
            continue
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        acc, got = best[i], argmin[i]
        start = list_start[cell]
        for k in range(list_length[cell]):
            s = candidates[start + k]
            v = segment_value(q, s, x, y, z, measure, zero, one)
            if v < acc:
                acc, got = v, s
        best[i], argmin[i] = acc, got


@kernel
def full_minimum(q, p, measure, unit, best, argmin):
    """For every point: the minimum over all segments (best holds +inf) and its first segment."""
    zero, one = unit[0], unit[1]
    for i in range(p.shape[0]):
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        acc, got = best[i], argmin[i]
        for s in range(q.shape[0]):
            v = segment_value(q, s, x, y, z, measure, zero, one)
            if v < acc:
                acc, got = v, s
        best[i], argmin[i] = acc, got
