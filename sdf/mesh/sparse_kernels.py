"""Compiled block bookkeeping of ``sdf.mesh.sparse`` (``sdf.jit``): block boxes, sub-blocks and
the grouping of a block's vertices by tree, to the bits of the numpy code (the reference)."""

from __future__ import annotations

import numpy as np

from sdf.jit import kernel


@kernel
def box_of(starts, size, origin, step, samples, grow):
    """``sparse._box_of``: centre, half-extent and whether each block touches the pad."""
    count = starts.shape[0]
    center = np.empty((count, 3), dtype=np.float64)
    half = np.empty((count, 3), dtype=np.float64)
    pad = np.zeros(count, dtype=np.bool_)
    for b in range(count):
        for a in range(3):
            s = starts[b, a]
            last = min(s + size, samples[a] + 1)
            lo = origin[a] + step * np.float64(s - 1) - grow
            hi = origin[a] + step * np.float64(last - 1) + grow
            center[b, a] = (lo + hi) / 2
            half[b, a] = (hi - lo) / 2
            if s == 0 or s + size >= samples[a] + 1:
                pad[b] = True
    return center, half, pad


@kernel
def children(starts, size, limit):
    """``sparse._children``: the eight sub-blocks of each block, those inside ``limit``."""
    kids = np.empty((8 * starts.shape[0], 3), dtype=np.int64)
    n = 0
    for b in range(starts.shape[0]):
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    x, y, z = starts[b, 0] + i * size, starts[b, 1] + j * size, starts[b, 2] + k * size
                    if x < limit[0] and y < limit[1] and z < limit[2]:
                        kids[n, 0], kids[n, 1], kids[n, 2] = x, y, z
                        n += 1
    return kids[:n]


@kernel
def by_group(group, groups):
    """The indices of ``group``'s entries grouped, ascending within each group (a stable
    counting sort), and where each group starts (``groups`` + 1 entries)."""
    cut = np.zeros(groups + 1, dtype=np.int64)
    for g in group:
        cut[g + 1] += 1
    for g in range(groups):
        cut[g + 1] += cut[g]
    fill = cut[:-1].copy()
    order = np.empty(len(group), dtype=np.int64)
    for v in range(len(group)):
        order[fill[group[v]]] = v
        fill[group[v]] += 1
    return order, cut
