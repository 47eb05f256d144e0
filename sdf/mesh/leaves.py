"""The leaves of one top block, sampled: each sample evaluated once, the pad as the dense grid
has it, and the table that finds a leaf's neighbours and gives every vertex one slot.

A leaf is a block of LEAF_CELLS cells a side with its (LEAF_CELLS + 1)³ samples. It evaluates the
LEAF_CELLS³ samples it owns with its group's pruned tree; the samples of its far faces are owned
by the leaves above it, and are copied from them (evaluated by the leaf itself only where no
such leaf exists). Pruned trees give the full tree's values inside their boxes, bit for bit, so
it does not matter which leaf's tree produced a shared sample.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sdf import nodes as n
from sdf.eval.batch import masked_union_values
from sdf.eval.point import LATTICE_KINDS, TAU, evaluate, lattice_trig
from sdf.eval.prune import primitive_count
from sdf.jit import ENABLED
from sdf.mesh import leaves_kernels as kernels
from sdf.mesh.extract import ZERO_BAND, nudge_zeros
from sdf.mesh.grid import Grid
from sdf.nodes.lattices import LATTICE_GRADIENT

if TYPE_CHECKING:
    from sdf.mesh.sparse import SparseStats

LEAF_CELLS = 4  # cells per leaf block edge: smaller prunes more, larger costs less per block
                # (256³, 2 cores: S1 0.27 s with 2, 0.19 with 4, 0.20 with 8; S4 1.15, 0.80,
                # 0.87)


_UPPER = [d for d in np.ndindex(2, 2, 2) if any(d)]  # the neighbours that own a leaf's far faces


def _far_face(d: tuple) -> np.ndarray:
    """Flat indices, in a leaf's (b + 1)³ samples, of those that upper neighbour d owns: index
    b on d's axes, 0 … b − 1 on the others (each far sample belongs to exactly one d)."""
    b = LEAF_CELLS
    ranges = [[b] if d[a] else range(b) for a in range(3)]
    local = np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.ravel_multi_index(local.T, (b + 1,) * 3)


_FAR = {d: _far_face(d) for d in _UPPER}
_SHIFT = {d: int(np.ravel_multi_index(tuple(LEAF_CELLS * np.asarray(d)), (LEAF_CELLS + 1,) * 3))
          for d in _UPPER}  # far sample − _SHIFT[d]: the same sample in the neighbour's own part
_LOCAL = np.stack(np.unravel_index(np.arange((LEAF_CELLS + 1) ** 3), (LEAF_CELLS + 1,) * 3), axis=1)


def _points(index: np.ndarray, axes_ext: list[np.ndarray]) -> np.ndarray:
    """World positions (N, 3) of padded sample indices (N, 3)."""
    return np.stack([axes_ext[a][index[:, a]] for a in range(3)], axis=1)


def _own_points(starts: np.ndarray, axes_ext: list[np.ndarray]) -> np.ndarray:
    """World positions of each leaf's own b³ samples, (L·b³, 3) in C order of (leaf, i, j, k)."""
    b = LEAF_CELLS
    points = np.empty((len(starts), b, b, b, 3), dtype=np.float64)
    for a in range(3):
        coordinate = axes_ext[a][starts[:, a, None] + np.arange(b)]  # (L, b)
        shape = [len(starts), 1, 1, 1]
        shape[a + 1] = b
        points[..., a] = coordinate.reshape(shape)
    return points.reshape(-1, 3)


_OFFSETS = [tuple(int(x) - 1 for x in d) for d in np.ndindex(3, 3, 3)]  # all neighbour offsets
# _FAR, _SHIFT and the upper neighbours' columns of LeafTable.near, packed for the kernels
_UPPER_AT = np.array([_OFFSETS.index(d) for d in _UPPER], dtype=np.int64)
_FAR_ALL = np.concatenate([_FAR[d] for d in _UPPER]).astype(np.int64)
_FAR_START = np.cumsum([0] + [len(_FAR[d]) for d in _UPPER]).astype(np.int64)
_SHIFT_ALL = np.array([_SHIFT[d] for d in _UPPER], dtype=np.int64)


class LeafTable:
    """The leaves of one top block and, for each, the index of the leaf at every neighbour
    offset in {−1, 0, 1}³ (−1: no leaf there, or outside the block), from a dense table of the
    block's leaves with a margin of one leaf on every side."""

    def __init__(self, starts: np.ndarray, origin: np.ndarray, size: int):
        self.starts = starts
        if ENABLED:
            self.near = kernels.near_table(np.asarray(starts, dtype=np.int64), np.asarray(origin, dtype=np.int64),
                                           size // LEAF_CELLS, LEAF_CELLS, np.asarray(_OFFSETS, dtype=np.int64))
            return
        table = np.full((size // LEAF_CELLS + 2,) * 3, -1, dtype=np.int64)
        cell = (starts - origin) // LEAF_CELLS + 1
        table[tuple(cell.T)] = np.arange(len(starts))
        steps = np.array([table.shape[1] * table.shape[2], table.shape[2], 1])
        flat = cell @ steps
        self.near = table.reshape(-1)[flat[:, None] + (np.asarray(_OFFSETS) @ steps)[None, :]]

    def neighbours(self) -> dict[tuple, np.ndarray]:
        """For each upper neighbour offset d, the leaf at starts + d·LEAF_CELLS (or −1)."""
        return {d: self.near[:, _OFFSETS.index(d)] for d in _UPPER}

    def canonical(self, slots: np.ndarray) -> np.ndarray:
        """``extract_blocks``' slots made canonical: a vertex on an edge shared by up to four
        leaves goes to the first of them that exists, in one fixed order (``_SHARED_EDGES``), so
        every leaf that holds it names the same slot."""
        m3 = (LEAF_CELLS + 1) ** 3
        if ENABLED:
            edges = _SHARED_EDGES
            return kernels.canonical(slots, self.near, edges.offset, edges.slot, edges.count, m3)
        leaf, local = np.divmod(slots, 4 * m3)
        shared = np.flatnonzero(_SHARED_EDGES.count[local] > 0)  # the rest are the leaf's own
        if not len(shared):
            return slots
        leaf, local = leaf[shared], local[shared]
        choice = np.full(len(shared), -1, dtype=np.int64)
        chosen = np.empty(len(shared), dtype=np.int64)
        for k in range(4):
            offset = _SHARED_EDGES.offset[local, k]
            found = np.where(offset >= 0, self.near[leaf, np.maximum(offset, 0)], -1)
            take = (choice < 0) & (found >= 0)
            choice[take], chosen[take] = found[take], _SHARED_EDGES.slot[local[take], k]
        out = slots.copy()
        out[shared] = choice * 4 * m3 + chosen
        return out


class _SharedEdges:
    """For each slot of a leaf (4 × local sample + axis) whose edge lies on a face that the leaf
    shares with the leaves above it: the leaves that hold the same edge, as neighbour offsets
    (indices into _OFFSETS), with the edge's slot in each, in the canonical order: the leaf
    that owns the edge's lower sample first, then the ones below it on the edge's other axes.
    ``count`` is 0 for the slots that are always the leaf's own (a leaf always holds those
    first in that order)."""

    def __init__(self, b: int):
        m = b + 1
        self.offset = np.full((4 * m**3, 4), -1, dtype=np.int64)
        self.slot = np.zeros((4 * m**3, 4), dtype=np.int64)
        self.count = np.zeros(4 * m**3, dtype=np.int64)
        for p in np.ndindex(m, m, m):
            for axis in range(3):
                if p[axis] == b or not any(p[o] == b for o in range(3) if o != axis):
                    continue  # no such edge, or the leaf owns it
                options = []  # per other axis: (offset, local) primary then secondary
                for o in range(3):
                    if o == axis:
                        options.append([(0, p[o])])
                    elif p[o] == b:
                        options.append([(1, 0), (0, b)])
                    elif p[o] == 0:
                        options.append([(0, 0), (-1, b)])
                    else:
                        options.append([(0, p[o])])
                local = 4 * np.ravel_multi_index(p, (m, m, m)) + axis
                picks = [(i, j, k) for i in range(len(options[0])) for j in range(len(options[1]))
                         for k in range(len(options[2]))]
                for rank, pick in enumerate(sorted(picks)):
                    d = tuple(options[a][pick[a]][0] for a in range(3))
                    q = tuple(options[a][pick[a]][1] for a in range(3))
                    self.offset[local, rank] = _OFFSETS.index(d)
                    self.slot[local, rank] = 4 * np.ravel_multi_index(q, (m, m, m)) + axis
                self.count[local] = len(picks)


_SHARED_EDGES = _SharedEdges(LEAF_CELLS)


def sample_leaves(groups: list, grid: Grid, axes, dtype, stats: SparseStats, origin: np.ndarray,
                  size: int, fused=None):
    """Every sample of every leaf of one top block, (L, b + 1, b + 1, b + 1) for b = LEAF_CELLS,
    each evaluated once: a leaf evaluates its own b³ samples with its group's tree and copies its
    far faces from the neighbour leaves that own them (evaluating those itself only where the
    neighbour is not a leaf). Then the pad, exactly as the dense grid gets it (``_pad_leaves``).

    Returns the values, the leaves' LeafTable and each leaf's group index."""
    b = LEAF_CELLS
    sizes = [len(leaf_starts) for _, leaf_starts in groups]
    starts = np.concatenate([leaf_starts for _, leaf_starts in groups])
    group_of = np.repeat(np.arange(len(groups)), sizes)
    first = np.cumsum([0] + sizes)
    # past the grid's last sample the axes go on: such samples belong to no extracted cell
    axes_ext = [np.concatenate([ax, ax[-1] + grid.step * np.arange(1, b + 1)]) for ax in axes]
    values = np.empty((len(starts), b + 1, b + 1, b + 1), dtype=dtype)
    leaves = LeafTable(starts, origin, size)
    if ENABLED:
        _sample_compiled(groups, grid, dtype, stats, leaves, first, axes_ext, values.reshape(-1), fused)
    else:
        _sample_numpy(groups, grid, dtype, stats, leaves, first, axes_ext, values, fused)
    _pad_leaves(values, starts, grid)
    return values, leaves, group_of


def _sample_compiled(groups, grid, dtype, stats, leaves, first, axes_ext, flat, fused=None) -> None:
    """``_sample_numpy`` with its points, stores and copies in kernels (the same values).

    ``fused`` = (root, start, members): ``root`` is a union of spheres or capsules and leaf l
    keeps its children members[start[l] … start[l + 1] − 1]; then every leaf is sampled in one
    masked call, each point in its own leaf's pruned union (the same values as a restricted
    tree's, without a call per group)."""
    near, b = leaves.near, LEAF_CELLS
    if fused is not None:
        _sample_fused(groups, grid, dtype, stats, leaves, first, axes_ext, flat, *fused)
        kernels.copy_far(flat, near, _UPPER_AT, _FAR_ALL, _FAR_START, _SHIFT_ALL, (b + 1) ** 3)
        return
    for g, (tree, _) in enumerate(groups):
        if _lattice_alone(tree, dtype):  # its values straight from the leaves' axis indices
            result, target = _lattice_group(tree, leaves, first[g], first[g + 1], axes_ext)
            stats.samples += len(result)
            stats.primitive_evaluations += len(result)
        else:
            points, target = kernels.group_points(leaves.starts, first[g], first[g + 1], near, _UPPER_AT,
                                                  _FAR_ALL, _FAR_START, *axes_ext, b)
            stats.samples += len(points)
            stats.primitive_evaluations += len(points) * primitive_count(tree)
            result = np.ascontiguousarray(evaluate(tree, points, dtype=dtype))  # one kernel signature
        band = result.dtype.type(ZERO_BAND * grid.step)  # nudge_zeros' band, in the result's dtype
        kernels.store(flat, result, first[g], first[g + 1], target, b, band)
    kernels.copy_far(flat, near, _UPPER_AT, _FAR_ALL, _FAR_START, _SHIFT_ALL, (b + 1) ** 3)


def _lattice_alone(tree, dtype) -> bool:
    """A group whose tree is one uniform lattice, sampled in float64 (``_lattice_group``)."""
    return type(tree) in LATTICE_KINDS and not tree.graded and np.dtype(dtype) == np.float64


def _lattice_group(tree, leaves, lo: int, hi: int, axes_ext):
    """A lattice group's values in ``group_points``' order, bit for bit ``evaluate``'s: each
    sample's coordinates are axis values, whose sines and cosines are taken once per axis value
    (as ``sdf.eval.point._lattice_on_axes`` takes them), so the kernel indexes them directly."""
    w = TAU / tree.period
    sheet = tree.thickness > 0
    tables = []
    for axis in axes_ext:
        sin, cos = lattice_trig(w * np.ascontiguousarray(axis, dtype=np.float64), not isinstance(tree, n.SchwarzP))
        tables += [cos if sin is None else sin, cos]
    return kernels.lattice_group(LATTICE_KINDS[type(tree)], leaves.starts, lo, hi, leaves.near, _UPPER_AT, _FAR_ALL,
                                 _FAR_START, *tables, float(tree.offset), LATTICE_GRADIENT[type(tree)] * w,
                                 tree.thickness * 0.5 if sheet else 0.0, sheet, LEAF_CELLS)


def _sample_fused(groups, grid, dtype, stats, leaves, first, axes_ext, flat, root, start, members) -> None:
    """Every leaf's own and lonely far samples in one masked-union pass (see ``_sample_compiled``)."""
    b = LEAF_CELLS
    points, target = kernels.group_points(leaves.starts, first[0], first[-1], leaves.near, _UPPER_AT,
                                          _FAR_ALL, _FAR_START, *axes_ext, b)
    point_leaf = np.concatenate([np.repeat(np.arange(len(leaves.starts)), b**3), target // (b + 1) ** 3])
    result = _masked_values(root, points, point_leaf, start, members, dtype, stats)
    band = result.dtype.type(ZERO_BAND * grid.step)
    kernels.store(flat, result, first[0], first[-1], target, b, band)


def _masked_values(root, points, point_leaf, start, members, dtype, stats) -> np.ndarray:
    """The points' values, each in its leaf's children of the union ``root`` (counted in stats)."""
    counts = np.diff(start)
    stats.samples += len(points)
    stats.primitive_evaluations += int(np.dot(np.bincount(point_leaf, minlength=len(counts)), counts))
    return masked_union_values(root, points.astype(dtype, copy=False), point_leaf, start, members)


def _sample_numpy(groups, grid, dtype, stats, leaves, first, axes_ext, values, fused=None) -> None:
    """Each leaf's own and lonely far samples evaluated by its group (or, with ``fused``, each in
    its leaf's children: ``_sample_compiled``), then the far faces that a neighbour owns copied
    from it (the reference of ``_sample_compiled``)."""
    b, starts = LEAF_CELLS, leaves.starts
    flat, m3 = values.reshape(-1), (b + 1) ** 3
    neighbours = leaves.neighbours()
    lonely = {d: np.flatnonzero(neighbour < 0) for d, neighbour in neighbours.items()}
    far_leaf = np.concatenate([np.repeat(rows, len(_FAR[d])) for d, rows in lonely.items()])
    far_local = np.concatenate([np.tile(_FAR[d], len(rows)) for d, rows in lonely.items()])
    order = np.argsort(far_leaf, kind="stable")  # by leaf, so by group
    far_leaf, far_local = far_leaf[order], far_local[order]
    cut = np.searchsorted(far_leaf, first)
    for g, (tree, leaf_starts) in enumerate(groups):  # one call a group: own and lonely far samples
        leaf, local = far_leaf[cut[g] : cut[g + 1]], far_local[cut[g] : cut[g + 1]]
        points = _own_points(leaf_starts, axes_ext)
        if len(leaf):
            points = np.concatenate([points, _points(starts[leaf] + _LOCAL[local], axes_ext)])
        if fused is not None:  # (one group: every leaf)
            root, start, members = fused
            point_leaf = np.concatenate([np.repeat(np.arange(len(leaf_starts)), b**3), leaf])
            result = nudge_zeros(_masked_values(root, points, point_leaf, start, members, dtype, stats), grid)
        else:
            stats.samples += len(points)
            stats.primitive_evaluations += len(points) * primitive_count(tree)
            result = nudge_zeros(evaluate(tree, points, dtype=dtype), grid)
        own = len(leaf_starts) * b**3
        values[first[g] : first[g + 1], :b, :b, :b] = result[:own].reshape(-1, b, b, b)
        flat[leaf * m3 + local] = result[own:]
    for d, neighbour in neighbours.items():  # the far faces that a neighbour owns
        have = np.flatnonzero(neighbour >= 0)
        source = (neighbour[have] * m3)[:, None] + (_FAR[d] - _SHIFT[d])
        flat[(have * m3)[:, None] + _FAR[d]] = flat[source]


def _pad_leaves(values: np.ndarray, starts: np.ndarray, grid: Grid) -> None:
    """The dense grid's pad treatment on the leaves that reach the pad, in place: pad samples
    (and those past the grid) set to ``pad_value``, then each pad face mirrored as
    ``mirror_pad`` does it (low then high face, axis by axis, so that the pad's edges and
    corners come out as in the dense grid). The inner samples are already nudged."""
    last = np.asarray(grid.padded_shape) - 1
    touching = np.flatnonzero(np.any((starts == 0) | (starts + LEAF_CELLS >= last), axis=1))
    if not len(touching):
        return
    part, part_starts = values[touching], starts[touching]
    local = np.arange(LEAF_CELLS + 1)
    for a in range(3):
        index = part_starts[:, a, None] + local
        leaf, layer = np.nonzero((index == 0) | (index >= last[a]))
        np.moveaxis(part, a + 1, 1)[leaf, layer] = grid.pad_value
    for a in range(3):
        along = np.moveaxis(part, a + 1, 1)  # a view: writes land in ``part``
        low = np.flatnonzero(part_starts[:, a] == 0)
        along[low, 0] = np.maximum(grid.pad_value, -along[low, 1])
        layer = last[a] - part_starts[:, a]
        high = np.flatnonzero((layer >= 1) & (layer <= LEAF_CELLS))
        along[high, layer[high]] = np.maximum(grid.pad_value, -along[high, layer[high] - 1])
    values[touching] = part
