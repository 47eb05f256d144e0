"""Sparse meshing: interval-pruned blocks, evaluated and extracted only where surface may be.

The padded grid is cut into a few top blocks, one executor task each. Inside a task, blocks are
refined coarse to fine: a block whose interval bounds show that every sample has the same sign
(after the zero nudge) holds no triangle and is dropped. Each surviving leaf (LEAF_CELLS cells a
side) gets the tree pruned to the children that can matter there. A task then samples all its
leaves at once, each sample once (a leaf evaluates the samples it owns and copies its face
samples from the neighbour that owns them), extracts every leaf in one vectorized
marching-cubes call (``sdf.mesh.cubes``), welds them by exact edge keys and takes normals from
each leaf's pruned tree; the parent joins the tasks at their faces' vertices. The mesh —
vertices, faces and normals — equals the dense one bit for bit.

The knobs are the module constants: LEAF_CELLS (pruning granularity), TOP_MIN_CELLS (task size)
and SHARE_SIBLING_TREES (fewer evaluation groups for a few more children per sample).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import threading
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import zip_longest

import numpy as np

from sdf import nodes as n
from sdf.evaluate import evaluate
from sdf.gradient import normals as field_normals
from sdf.mesh.extract import ZERO_BAND, extract_blocks, join, nudge_zeros, on_faces
from sdf.mesh.grid import Grid
from sdf.prune import MARGIN, assess, flatten, primitive_count, prune_masks, restrict

LEAF_CELLS = 4  # cells per leaf block edge: smaller prunes more, larger costs less per block
                # (4 against 8 at 256³: S2 0.63 → 0.55 s, S4 1.39 → 1.23, S5 1.62 → 1.40,
                # S3 0.99 → 1.13; at 64³ S5 0.61 → 0.25)


@dataclass
class SparseStats:
    """What the pruning bought: counts of blocks and of primitive evaluations."""

    interval_boxes: int = 0  # boxes bounded by interval arithmetic, all levels
    leaves: int = 0  # leaf blocks sampled
    samples: int = 0  # grid samples evaluated
    primitive_evaluations: int = 0  # Σ samples × primitives in the pruned tree
    dense_primitive_evaluations: int = 0  # what the dense method would cost
    levels: list = field(default_factory=list)  # boxes kept per level


def _box_of(starts: np.ndarray, size: int, grid: Grid, axes=None,
            probes: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World centre and half-extent of each block, and whether it holds pad samples.

    The box spans the block's whole index range and, with ``probes``, the normals' probe step
    beyond it, so the tree pruned for it also gives the dense mesher's values at every normal
    probe of its vertices; whether a block holds surface needs only its samples. (Sample k of an
    axis lies at origin + step·(k − 1), as ``Grid.axes`` places it.)"""
    n_real = np.asarray(grid.samples)
    last = np.minimum(starts + size, n_real + 1)
    origin = np.asarray(grid.origin)
    grow = grid.normal_eps if probes else 0.0
    lo = origin + grid.step * (starts - 1) - grow
    hi = origin + grid.step * (last - 1) + grow
    touches_pad = np.any((starts == 0) | (starts + size >= n_real + 1), axis=1)
    return (lo + hi) / 2, (hi - lo) / 2, touches_pad


def _may_cross(lo: np.ndarray, hi: np.ndarray, touches_pad: np.ndarray, band: float) -> np.ndarray:
    """Could the nudged samples of the box change sign? (Errs towards yes by MARGIN.)"""
    some_negative = lo <= MARGIN  # nudged samples are negative only where f ≤ −band < 0
    some_positive = (hi >= -2 * band - MARGIN) | touches_pad
    return some_negative & some_positive


def _children(starts: np.ndarray, size: int, limit: np.ndarray) -> np.ndarray:
    """The eight sub-blocks of ``size`` cells of each block of twice that size."""
    offsets = np.array([[i, j, k] for i in (0, size) for j in (0, size) for k in (0, size)])
    kids = (starts[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    return kids[np.all(kids < limit, axis=1)]


SHARE_SIBLING_TREES = True  # leaves share the union of their siblings' pruned children: a few
                            # more children per sample, up to 8× fewer (per-call costly) groups


def _sibling_union(mask: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Each leaf's child mask OR-ed over the leaves with the same parent block."""
    block = starts // (2 * LEAF_CELLS)
    key = (block[:, 0] * (block[:, 1].max() + 1) + block[:, 1]) * (block[:, 2].max() + 1) + block[:, 2]
    _, parent = np.unique(key, return_inverse=True)
    parent = parent.reshape(-1)
    union = np.zeros((parent.max() + 1, mask.shape[0]), dtype=bool)
    np.logical_or.at(union, parent, mask.T)
    return union[parent].T


NARY = (n.Union, n.Intersection, n.Difference, n.Blend)


TOP_MIN_CELLS = 64  # top blocks (tasks) span at least this many cells a side


def top_blocks(grid: Grid) -> tuple[np.ndarray, int]:
    """Starts and size of the coarsest blocks: two to four per axis, a power-of-two multiple
    of LEAF_CELLS and at least TOP_MIN_CELLS."""
    limit = np.asarray(grid.padded_shape) - 1  # a block must start before the last sample
    levels = max(0, math.ceil(math.log2(max(limit.max() / LEAF_CELLS, 1))) - 2)
    size = max(LEAF_CELLS << levels, TOP_MIN_CELLS)
    ranges = [np.arange(0, limit[i], size) for i in range(3)]
    return np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3), size


def _prune_leaves(tree: n.Node, starts: np.ndarray, mask: np.ndarray, grid: Grid, axes,
                  stats: SparseStats) -> list:
    """Leaves grouped by the tree pruned for each: [(tree, starts)] (see ``find_leaves``).

    Pruning happens at the leaf level only: coarser blocks just drop the boxes without surface,
    with the whole tree (finer trees at every level multiplied the groups, and a group's
    numpy calls cost the same for 6 boxes as for 600). A tree that collapses to one n-ary child
    is pruned again inside that child, on the same leaves."""
    if SHARE_SIBLING_TREES:
        mask = _sibling_union(mask, starts)
    groups = []
    for keep, idx in prune_masks(tree, mask):
        variant, boxes = restrict(tree, keep), starts[idx]
        if isinstance(variant, NARY) and any(variant is child for child in tree.children):  # collapsed
            center, half, _ = _box_of(boxes, LEAF_CELLS, grid, axes)
            stats.interval_boxes += len(boxes)
            _, _, inner = assess(variant, center, half)
            groups.extend(_prune_leaves(variant, boxes, inner, grid, axes, stats))
        else:
            groups.append((variant, boxes))
    return groups


def find_leaves(node: n.Node, grid: Grid, stats: SparseStats, starts: np.ndarray | None = None,
                size: int | None = None) -> list[tuple[n.Node, np.ndarray]]:
    """Leaf blocks that may hold surface, grouped by their pruned tree: [(tree, starts)],
    refined from the given blocks of ``size`` cells (by default every top block)."""
    axes = grid.axes()
    limit = np.asarray(grid.padded_shape) - 1
    if starts is None:
        starts, size = top_blocks(grid)
    band = ZERO_BAND * grid.step
    while True:
        center, half, pad = _box_of(starts, size, grid, axes, probes=False)
        stats.interval_boxes += len(starts)
        lo, hi, mask = assess(node, center, half)
        crossing = _may_cross(lo, hi, pad, band)
        starts = starts[crossing]
        stats.levels.append(len(starts))
        if not len(starts):
            return []
        if size == LEAF_CELLS:
            if mask is None:
                return [(node, starts)]
            # the pruned trees must also hold at the normal probes past the leaves' samples
            center, half, _ = _box_of(starts, size, grid, axes)
            stats.interval_boxes += len(starts)
            _, _, mask = assess(node, center, half)
            return _prune_leaves(node, starts, mask, grid, axes, stats)
        size //= 2
        starts = _children(starts, size, limit)


_OWN = np.stack(np.meshgrid(*[np.arange(LEAF_CELLS)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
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


def _own_points(starts: np.ndarray, axes_ext: list[np.ndarray], dtype) -> np.ndarray:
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


class LeafTable:
    """The leaves of one top block and, for each, the index of the leaf at every neighbour
    offset in {−1, 0, 1}³ (−1: no leaf there, or outside the block), from a dense table of the
    block's leaves with a margin of one leaf on every side."""

    def __init__(self, starts: np.ndarray, origin: np.ndarray, size: int):
        self.starts = starts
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
                  size: int):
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

    def run(tree, points):
        stats.samples += len(points)
        stats.primitive_evaluations += len(points) * primitive_count(tree)
        return nudge_zeros(evaluate(tree, points, dtype=dtype), grid)

    for g, (tree, leaf_starts) in enumerate(groups):
        own = run(tree, _own_points(leaf_starts, axes_ext, dtype))
        values[first[g] : first[g + 1], :b, :b, :b] = own.reshape(-1, b, b, b)
    flat, m3 = values.reshape(-1), (b + 1) ** 3
    far_leaf, far_local = [], []
    leaves = LeafTable(starts, origin, size)
    for d, neighbour in leaves.neighbours().items():
        have = np.flatnonzero(neighbour >= 0)
        flat[(have * m3)[:, None] + _FAR[d]] = flat[(neighbour[have] * m3)[:, None] + (_FAR[d] - _SHIFT[d])]
        lonely = np.flatnonzero(neighbour < 0)
        far_leaf.append(np.repeat(lonely, len(_FAR[d])))
        far_local.append(np.tile(_FAR[d], len(lonely)))
    far_leaf, far_local = np.concatenate(far_leaf), np.concatenate(far_local)
    order = np.argsort(far_leaf, kind="stable")  # by leaf, so by group
    far_leaf, far_local = far_leaf[order], far_local[order]
    cut = np.searchsorted(far_leaf, first)
    for g, (tree, _) in enumerate(groups):
        leaf, local = far_leaf[cut[g] : cut[g + 1]], far_local[cut[g] : cut[g + 1]]
        if len(leaf):
            flat[leaf * m3 + local] = run(tree, _points(starts[leaf] + _LOCAL[local], axes_ext))
    _pad_leaves(values, starts, grid)
    return values, leaves, group_of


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


def _block_task(root: n.Node, start: np.ndarray, size: int, grid: Grid, dtype):
    """One top block, end to end: its leaves, their samples, one extraction, the weld of the
    leaves by edge keys and the normals (each vertex from its leaf's pruned tree).

    Returns the block's welded surface (or None), which of its vertices lie on the block's faces
    (the only ones another block can share) and the block's SparseStats."""
    stats = SparseStats()
    groups = find_leaves(root, grid, stats, start[None, :], size)
    stats.leaves = sum(len(leaf_starts) for _, leaf_starts in groups)
    if not groups:
        return None, None, stats
    axes = grid.axes()
    values, leaves, group_of = sample_leaves(groups, grid, axes, dtype, stats, start, size)
    surface, leaf_of = extract_blocks(values, leaves.starts, grid, axes, leaves.canonical)
    if surface is None:
        return None, None, stats
    vertex_group = group_of[leaf_of]
    surface.normals = np.empty_like(surface.positions)
    for g, (tree, _) in enumerate(groups):
        mine = np.flatnonzero(vertex_group == g)
        if len(mine):
            surface.normals[mine] = field_normals(tree, surface.positions[mine], grid.normal_eps)
    high = np.minimum(start + size, np.asarray(grid.padded_shape) - 1)
    seam = on_faces(surface, start, high, grid)
    surface.samples = None  # the parent needs keys, positions, normals and faces only
    return surface, seam, stats


PROCESS_MIN_SAMPLES = 96**3  # grids below this run on threads: forking costs more than it saves
THREAD_MAX_PRIMITIVES = 4  # trees this small run on threads at any size: their blocks are a few
                           # big numpy calls that release the GIL (256³, 2 cores: S1 0.27 → 0.21 s,
                           # S4 0.95 → 0.82 s); bigger trees spend their time in many small calls
                           # that hold it (S2 0.39 s on processes against 0.50 on threads, S5 1.5
                           # against 2.8)


def worker_count() -> int:
    """CPUs this process may run on (at least 1, at most 16)."""
    try:
        return max(1, min(16, len(os.sched_getaffinity(0))))
    except AttributeError:  # not on Linux
        return max(1, min(16, os.cpu_count() or 1))


def default_executor(grid: Grid, node: n.Node | None = None) -> Executor:
    """Worker processes for big grids of big trees, threads otherwise.

    A small tree's block is a few big numpy calls that release the GIL, so threads overlap
    well and save the fork and the copy of the results back to the parent. A
    big tree's block makes many small calls that hold the GIL; forked workers run those in
    parallel, inherit every import and need no start-up. Fork is used only where it is safe: a
    platform that has it, a process with one thread, and not a daemon (a daemon — the
    service's own workers — may not have children; its parallelism is across requests)."""
    workers = worker_count()
    big = math.prod(grid.padded_shape) >= PROCESS_MIN_SAMPLES
    small_tree = node is not None and primitive_count(node) <= THREAD_MAX_PRIMITIVES
    if (big and not small_tree and workers > 1 and "fork" in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1 and not multiprocessing.current_process().daemon):
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    return ThreadPoolExecutor(workers)


def _add(total: SparseStats, part: SparseStats) -> None:
    for name in ("interval_boxes", "leaves", "samples", "primitive_evaluations"):
        setattr(total, name, getattr(total, name) + getattr(part, name))
    total.levels = [a + b for a, b in zip_longest(total.levels, part.levels, fillvalue=0)]


def mesh_sparse(node: n.Node, grid: Grid, dtype=np.float64, progress=None,
                executor: Executor | None = None, stats: SparseStats | None = None):
    """Vertices, faces and normals of the zero set over ``grid``, evaluating only near it.

    Each top block is one task on ``executor`` (by default ``default_executor``'s choice):
    pruning, sampling, extraction, normals and the weld of the block's leaves all run in the
    tasks; the parent only matches the vertices on the blocks' faces (and lets a thread pool
    of its own fill the output arrays)."""
    stats = stats if stats is not None else SparseStats()
    root = flatten(node)
    starts, size = top_blocks(grid)
    stats.dense_primitive_evaluations = math.prod(grid.samples) * primitive_count(node)
    pool, own = (executor, False) if executor is not None else (default_executor(grid, root), True)
    try:
        futures = [pool.submit(_block_task, root, start, size, grid, dtype) for start in starts]
        parts = []
        for done, future in enumerate(futures, 1):
            surface, seam, part = future.result()
            parts.append((surface, seam))
            _add(stats, part)
            if progress:
                progress(done / len(futures))
        return join(parts, pool.map if own and isinstance(pool, ThreadPoolExecutor) else map)
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)
