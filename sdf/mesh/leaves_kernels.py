"""Compiled plumbing of ``sdf.mesh.leaves`` (``sdf.jit``): sample points, far-face copies and
canonical slots, in the numpy code's order and to its bits (it stays the reference).

A leaf's samples are (b + 1)³ for b = LEAF_CELLS, C-ordered; ``far`` lists, per upper neighbour
d (``leaves._UPPER``'s order), the local samples that d owns (``far_start`` delimits them), and
``shift`` the offset of the same sample in d's own part.
"""

from __future__ import annotations

import numpy as np

from sdf.eval.lattice_kernels import _field
from sdf.jit import kernel


@kernel
def _lonely_count(lo, hi, near, upper, far_start):
    """How many far samples of leaves lo … hi − 1 no neighbour leaf owns (a group evaluates them)."""
    lonely = 0
    for leaf in range(lo, hi):
        for u in range(len(upper)):
            if near[leaf, upper[u]] < 0:
                lonely += far_start[u + 1] - far_start[u]
    return lonely


@kernel
def group_points(starts, lo, hi, near, upper, far, far_start, ax0, ax1, ax2, b):
    """The points one group evaluates: its leaves' (rows lo … hi − 1 of ``starts``) own b³
    samples in C order of (leaf, i, j, k), then the far samples that no neighbour leaf owns, by
    leaf, then neighbour, then sample (``sample_leaves``' order). Also those far samples' flat
    indices in the values of all leaves."""
    m = b + 1
    lonely = _lonely_count(lo, hi, near, upper, far_start)
    own = (hi - lo) * b * b * b
    points = np.empty((own + lonely, 3), dtype=np.float64)
    target = np.empty(lonely, dtype=np.int64)
    p = 0
    for leaf in range(lo, hi):
        x, y, z = starts[leaf, 0], starts[leaf, 1], starts[leaf, 2]
        for i in range(b):
            for j in range(b):
                for k in range(b):
                    points[p, 0], points[p, 1], points[p, 2] = ax0[x + i], ax1[y + j], ax2[z + k]
                    p += 1
    t = 0
    for leaf in range(lo, hi):
        x, y, z = starts[leaf, 0], starts[leaf, 1], starts[leaf, 2]
        for u in range(len(upper)):
            if near[leaf, upper[u]] >= 0:
                continue
            for f in range(far_start[u], far_start[u + 1]):
                local = far[f]
                i, j, k = local // (m * m), (local // m) % m, local % m
                points[p, 0], points[p, 1], points[p, 2] = ax0[x + i], ax1[y + j], ax2[z + k]
                target[t] = leaf * m * m * m + local
                p += 1
                t += 1
    return points, target


@kernel
def lattice_group(kind, starts, lo, hi, near, upper, far, far_start, sx, cx, sy, cy, sz, cz, offset, denom,
                  half_thickness, sheet, b):
    """``group_points`` for a group whose tree is a uniform lattice, with each point's value in
    its place: the lattice's field (``lattice_kernels.on_axes``' formula) from the sines and
    cosines of the extended axes' values (tables indexed like them), so no point array is made
    and no coordinate looked up. Also the lonely far samples' flat indices (``target``)."""
    m = b + 1
    lonely = _lonely_count(lo, hi, near, upper, far_start)
    own = (hi - lo) * b * b * b
    values = np.empty(own + lonely, dtype=np.float64)
    target = np.empty(lonely, dtype=np.int64)
    p = 0
    for leaf in range(lo, hi):
        x, y, z = starts[leaf, 0], starts[leaf, 1], starts[leaf, 2]
        for i in range(b):
            for j in range(b):
                for k in range(b):
                    values[p] = _field(kind, x + i, y + j, z + k, sx, cx, sy, cy, sz, cz, offset, denom,
                                       half_thickness, sheet)
                    p += 1
    t = 0
    for leaf in range(lo, hi):
        x, y, z = starts[leaf, 0], starts[leaf, 1], starts[leaf, 2]
        for u in range(len(upper)):
            if near[leaf, upper[u]] >= 0:
                continue
            for f in range(far_start[u], far_start[u + 1]):
                local = far[f]
                i, j, k = local // (m * m), (local // m) % m, local % m
                values[p] = _field(kind, x + i, y + j, z + k, sx, cx, sy, cy, sz, cz, offset, denom,
                                   half_thickness, sheet)
                target[t] = leaf * m * m * m + local
                p += 1
                t += 1
    return values, target


@kernel
def store(flat, result, lo, hi, target, b, band):
    """A group's values, nudged as ``nudge_zeros`` nudges them (|v| < band → band, in the
    values' dtype), into its leaves' own samples and the lonely far samples ``target``."""
    m = b + 1
    p = 0
    for leaf in range(lo, hi):
        for i in range(b):
            for j in range(b):
                row = leaf * m * m * m + i * m * m + j * m
                for k in range(b):
                    value = result[p]
                    flat[row + k] = band if abs(value) < band else value
                    p += 1
    for t in range(len(target)):
        value = result[p + t]
        flat[target[t]] = band if abs(value) < band else value


@kernel
def copy_far(flat, near, upper, far, far_start, shift, m3):
    """Every far sample that a neighbour leaf owns, copied from that neighbour's own part."""
    for leaf in range(near.shape[0]):
        for u in range(len(upper)):
            source = near[leaf, upper[u]]
            if source < 0:
                continue
            for f in range(far_start[u], far_start[u + 1]):
                flat[leaf * m3 + far[f]] = flat[source * m3 + far[f] - shift[u]]


@kernel
def canonical(slots, near, offset, slot, count, m3):
    """``LeafTable.canonical``: each shared edge's slot in the first leaf, in the fixed order,
    that holds the edge."""
    out = np.empty_like(slots)
    width = 4 * m3
    for s in range(len(slots)):
        leaf = slots[s] // width
        local = slots[s] - leaf * width
        out[s] = slots[s]
        if count[local] == 0:
            continue
        for k in range(4):
            d = offset[local, k]
            if d >= 0 and near[leaf, d] >= 0:
                out[s] = near[leaf, d] * width + slot[local, k]
                break
    return out


@kernel
def near_table(starts, origin, side, b, offsets):
    """``LeafTable.near``: per leaf, the leaf at each neighbour offset (−1: none), from a dense
    table of ``side`` + 2 leaves a side."""
    n = side + 2
    table = np.full(n * n * n, -1, dtype=np.int64)
    cell = np.empty(len(starts), dtype=np.int64)
    for leaf in range(len(starts)):
        i = (starts[leaf, 0] - origin[0]) // b + 1
        j = (starts[leaf, 1] - origin[1]) // b + 1
        k = (starts[leaf, 2] - origin[2]) // b + 1
        cell[leaf] = (i * n + j) * n + k
        table[cell[leaf]] = leaf
    near = np.empty((len(starts), len(offsets)), dtype=np.int64)
    for leaf in range(len(starts)):
        for o in range(len(offsets)):
            near[leaf, o] = table[cell[leaf] + (offsets[o, 0] * n + offsets[o, 1]) * n + offsets[o, 2]]
    return near


@kernel
def shared_masks(mask, parent, parents):
    """``sparse._shared_masks``: each leaf's column of ``mask`` (children × leaves) OR-ed over
    the leaves of its parent block."""
    union = np.zeros((parents, mask.shape[0]), dtype=np.bool_)
    for leaf in range(mask.shape[1]):
        for c in range(mask.shape[0]):
            if mask[c, leaf]:
                union[parent[leaf], c] = True
    out = np.empty(mask.shape, dtype=np.bool_)
    for c in range(mask.shape[0]):
        for leaf in range(mask.shape[1]):
            out[c, leaf] = union[parent[leaf], c]
    return out
