"""Compiled skeleton minima (sdf.jit): ``sdf.eval.segments``' per-point loops over segments.

``segment_value`` performs ``segments.segment_values``' operations for one (point, segment)
pair, in the same order and the points' dtype (``unit`` = [0, 1] in that dtype), so a minimum
taken here equals the numpy one to the last bit (tests/test_segment_kernels.py). Ties keep the
lowest segment index, as the numpy loops do.
"""

from __future__ import annotations

import math

import numpy as np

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
def listed_minimum(q, p, lists, list_start, list_length, candidates, lower, slack, early, measure, unit, best,
                   argmin):
    """For each point i with a list (lists[i] ≥ 0): the minimum over its candidate segments into
    best[i] (which holds +inf) and the lowest segment attaining it into argmin[i].

    Each list runs in ascending ``lower`` (a float64 bound, over the list's cell, of the
    distance, the field or the ratio; squared here for the squared measure). With ``early``, a
    point stops at the first candidate whose bound exceeds its minimum so far by more than
    ``1e-9 · (|minimum| + slack)`` — far above the rounding of both, so every candidate left
    out computes above the minimum: the same value and segment as the whole list."""
    zero, one = unit[0], unit[1]
    for i in range(p.shape[0]):
        cell = lists[i]
        if cell < 0:
            continue
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        acc, got = best[i], argmin[i]
        limit = math.inf
        start = list_start[cell]
        for k in range(list_length[cell]):
            if early:
                bound = lower[start + k] * lower[start + k] if measure == 0 else lower[start + k]
                if bound > limit:
                    break
            s = candidates[start + k]
            v = segment_value(q, s, x, y, z, measure, zero, one)
            if v < acc or (v == acc and s < got):
                acc, got = v, s
                limit = float(acc) + 1e-9 * (abs(float(acc)) + slack)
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


# --- building the index (sdf.eval.segments.SegmentIndex._refine) ---------------------------------


@kernel
def refine_level(cells, seg, length, origin, side, big_r, a, ba, length2, r_min, r_max, reach, measure,
                 target, min_cell, last_level):
    """One level of ``SegmentIndex._refine`` for cells (M, 3) holding ``length`` candidates each
    (``seg``, cell after cell): the candidates each keeps (its distance bound not above the
    cell's smallest upper bound), their counts, whether each cell splits and the kept
    candidates' lower bounds of the measure over the cell — the numpy reference's float64
    operations in its order, so the same candidates and bounds."""
    kept = np.empty(len(seg), dtype=seg.dtype)
    kept_low = np.empty(len(seg))
    kept_length = np.empty(len(cells), dtype=np.int64)
    split = np.zeros(len(cells), dtype=np.bool_)
    low = np.empty(len(seg))  # max(d − R, 0) per pair: the keep test and the reach test both start from it
    first, out = 0, 0
    for c in range(len(cells)):
        cx = origin[0] + (cells[c, 0] + 0.5) * side
        cy = origin[1] + (cells[c, 1] + 0.5) * side
        cz = origin[2] + (cells[c, 2] + 0.5) * side
        min_hi = math.inf
        for k in range(first, first + length[c]):
            s = seg[k]
            pax, pay, paz = cx - a[s, 0], cy - a[s, 1], cz - a[s, 2]
            h = (pax * ba[s, 0] + pay * ba[s, 1] + paz * ba[s, 2]) / length2[s]
            h = min(max(h, 0.0), 1.0)
            dx, dy, dz = pax - h * ba[s, 0], pay - h * ba[s, 1], paz - h * ba[s, 2]
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            low[k], hi_d = max(dist - big_r, 0.0), dist + big_r
            if measure == 0:  # distance
                hi = hi_d
            elif measure == 1:  # field
                hi = hi_d - r_min[s]
            else:  # ratio
                hi = hi_d / r_min[s]
            if hi < min_hi:
                min_hi = hi
        bound = min_hi + 1e-6 + 1e-5 * abs(min_hi)
        count, nearest, thin = 0, math.inf, math.inf
        for k in range(first, first + length[c]):
            s = seg[k]
            if measure == 0:
                lo = low[k]
            elif measure == 1:
                lo = low[k] - r_max[s]
            else:
                lo = low[k] / r_max[s]
            if lo <= bound:
                kept[out + count] = s
                kept_low[out + count] = lo
                count += 1
                nearest = min(nearest, low[k] - reach[s])
                thin = min(thin, r_min[s])
        kept_length[c] = count
        split[c] = count > target and nearest <= 0 and side / 2 >= min_cell * thin and not last_level
        first += length[c]
        out += count
    return kept[:out], kept_length, split, kept_low[:out]


@kernel
def sort_lists(candidates, lower, list_start, list_length):
    """Each list's candidates in ascending ``lower``, ties in their order (a stable insertion
    sort: lists are short), both arrays in place."""
    for c in range(len(list_start)):
        first = list_start[c]
        for j in range(first + 1, first + list_length[c]):
            s, b = candidates[j], lower[j]
            k = j
            while k > first and lower[k - 1] > b:
                candidates[k], lower[k] = candidates[k - 1], lower[k - 1]
                k -= 1
            candidates[k], lower[k] = s, b


@kernel
def children(cells, seg, length, parents):
    """The eight children of each cell in ``parents`` (ascending), each with its parent's
    candidates: their cells, candidates and counts, child after child."""
    first = np.empty(len(cells) + 1, dtype=np.int64)
    first[0] = 0
    for c in range(len(cells)):
        first[c + 1] = first[c] + length[c]
    total = 0
    for p in parents:
        total += 8 * length[p]
    kid_cells = np.empty((8 * len(parents), 3), dtype=cells.dtype)
    kid_seg = np.empty(total, dtype=seg.dtype)
    kid_length = np.empty(8 * len(parents), dtype=np.int64)
    n, out = 0, 0
    for p in parents:
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    kid_cells[n, 0] = cells[p, 0] * 2 + i
                    kid_cells[n, 1] = cells[p, 1] * 2 + j
                    kid_cells[n, 2] = cells[p, 2] * 2 + k
                    kid_length[n] = length[p]
                    for q in range(first[p], first[p + 1]):
                        kid_seg[out] = seg[q]
                        out += 1
                    n += 1
    return kid_cells, kid_seg, kid_length
