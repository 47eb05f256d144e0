"""Sparse meshing: interval-pruned blocks, evaluated and extracted only where surface may be.

The padded grid is cut into a few top blocks, one executor task each. Inside a task, blocks are
refined coarse to fine: a block whose interval bounds show that every sample has the same sign
(after the zero nudge) holds no triangle and is dropped. Each surviving leaf gets the tree
pruned to the children that can matter there, and the leaves are gathered into 64-cell regions:
each region samples its leaves once (each group with its own pruned tree), extracts them with
one masked marching-cubes call and takes normals from the union of its groups' trees. A task
welds its regions by exact edge keys; the parent joins the tasks at their faces' vertices. The
mesh — vertices, faces and normals — equals the dense one bit for bit.

The knobs are the module constants: LEAF_CELLS (pruning granularity), REGION_CELLS (extraction
batch) and SHARE_SIBLING_TREES (fewer evaluation groups for a few more children per sample).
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
from sdf.mesh.extract import (
    ZERO_BAND, extract_masked, join, mirror_pad, nudge_zeros, on_faces, weld_keyed,
)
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


def _box_of(starts: np.ndarray, size: int, grid: Grid, axes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World centre and half-extent of each block, and whether it holds pad samples.

    The box spans the block's whole index range grown by the normals' probe step, so the tree
    pruned for it also gives the dense mesher's values at every normal probe of its vertices.
    """
    n_real = np.asarray(grid.samples)
    last = np.minimum(starts + size, n_real + 1)
    lo = np.stack([axes[i][starts[:, i]] for i in range(3)], axis=1) - grid.normal_eps
    hi = np.stack([axes[i][last[:, i]] for i in range(3)], axis=1) + grid.normal_eps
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


def top_blocks(grid: Grid) -> tuple[np.ndarray, int]:
    """Starts and size of the coarsest blocks: two to four per axis, a power-of-two multiple
    of LEAF_CELLS (and of REGION_CELLS, so each holds whole regions)."""
    limit = np.asarray(grid.padded_shape) - 1  # a block must start before the last sample
    levels = max(0, math.ceil(math.log2(max(limit.max() / LEAF_CELLS, 1))) - 2)
    size = max(LEAF_CELLS << levels, REGION_CELLS)
    ranges = [np.arange(0, limit[i], size) for i in range(3)]
    return np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3), size


def _prune_leaves(tree: n.Node, starts: np.ndarray, mask: np.ndarray, grid: Grid, axes,
                  stats: SparseStats, root_keep: np.ndarray | None = None) -> list:
    """Leaves grouped by the tree pruned for each: [(tree, starts, keep)] (see ``find_leaves``).

    Pruning happens at the leaf level only: coarser blocks just drop the boxes without surface,
    with the whole tree (finer trees at every level multiplied the groups, and a group's
    numpy calls cost the same for 6 boxes as for 600). A tree that collapses to one n-ary child
    is pruned again inside that child, on the same leaves; ``root_keep`` is then the root's
    restriction above it."""
    if SHARE_SIBLING_TREES:
        mask = _sibling_union(mask, starts)
    groups = []
    for keep, idx in prune_masks(tree, mask):
        variant, boxes = restrict(tree, keep), starts[idx]
        keep_in_root = keep if root_keep is None else root_keep
        if isinstance(variant, NARY) and any(variant is child for child in tree.children):  # collapsed
            center, half, _ = _box_of(boxes, LEAF_CELLS, grid, axes)
            stats.interval_boxes += len(boxes)
            _, _, inner = assess(variant, center, half)
            groups.extend(_prune_leaves(variant, boxes, inner, grid, axes, stats, keep_in_root))
        else:
            groups.append((variant, boxes, keep_in_root))
    return groups


def find_leaves(node: n.Node, grid: Grid, stats: SparseStats, starts: np.ndarray | None = None,
                size: int | None = None) -> list[tuple[n.Node, np.ndarray, np.ndarray | None]]:
    """Leaf blocks that may hold surface, grouped by their pruned tree: [(tree, starts, keep)],
    refined from the given blocks of ``size`` cells (by default every top block).

    ``keep`` marks the children of the n-ary root that the leaves keep (a superset of ``tree``'s
    where a restriction collapsed to one child and was pruned inside it); None for a root that
    is not n-ary. A region takes the union of its groups' trees from them (``region_tree``)."""
    axes = grid.axes()
    limit = np.asarray(grid.padded_shape) - 1
    if starts is None:
        starts, size = top_blocks(grid)
    band = ZERO_BAND * grid.step
    while True:
        center, half, pad = _box_of(starts, size, grid, axes)
        stats.interval_boxes += len(starts)
        lo, hi, mask = assess(node, center, half)
        crossing = _may_cross(lo, hi, pad, band)
        starts = starts[crossing]
        stats.levels.append(len(starts))
        if not len(starts):
            return []
        if size == LEAF_CELLS:
            if mask is None:
                return [(node, starts, None)]
            return _prune_leaves(node, starts, mask[:, crossing], grid, axes, stats)
        size //= 2
        starts = _children(starts, size, limit)


REGION_CELLS = 64  # leaves are extracted together per region of this many cells: one masked
                   # marching-cubes call per region instead of one per leaf (2–3× less overhead)


def region_tree(root: n.Node, keeps: list) -> n.Node:
    """The root restricted to every child that some group of a region keeps. A group's tree
    drops only children that cannot change the field (so neither its gradient) over its
    blocks, so this superset gives the same normals, bit for bit, in one call instead of one
    per group."""
    if keeps[0] is None:
        return root
    return restrict(root, np.logical_or.reduce(keeps))


def _leaf_cells(starts: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Cell mask, (samples − 1) per axis, of the leaves starting at ``starts`` (multiples of
    LEAF_CELLS), without a Python loop over the leaves."""
    b = LEAF_CELLS
    slots = np.zeros(tuple(-(-(samples - 1) // b)), dtype=bool)
    slots[tuple((starts // b).T)] = True
    cells = slots.repeat(b, axis=0).repeat(b, axis=1).repeat(b, axis=2)
    return cells[tuple(slice(0, s - 1) for s in samples)]


def _cell_corners(cells: np.ndarray) -> np.ndarray:
    """Sample mask (one more per axis) of every corner of the given cells."""
    out = np.zeros(tuple(s + 1 for s in cells.shape), dtype=bool)
    out[:-1, :-1, :-1] = cells
    for axis in range(3):  # a sample is a corner of cell c or c − 1 on each axis: dilate by one
        head, tail = [slice(None)] * 3, [slice(None)] * 3
        head[axis], tail[axis] = slice(1, None), slice(None, -1)
        out[tuple(head)] |= out[tuple(tail)].copy()
    return out


def _region_task(origin: np.ndarray, trees: list, leaf_sets: list, grid: Grid, dtype,
                 normal_tree: n.Node):
    """Samples the leaves of one region (each group with its pruned tree, every sample once),
    extracts them with one masked marching-cubes call and takes normals from ``normal_tree``.

    Returns the surface (or None), the samples evaluated and the primitive evaluations."""
    axes = grid.axes()
    last = np.asarray(grid.padded_shape) - 1
    shape = tuple(np.minimum(origin + REGION_CELLS, last) - origin + 1)
    local = [axes[i][origin[i] : origin[i] + shape[i]] for i in range(3)]
    volume = np.full(shape, grid.pad_value, dtype=dtype)
    done = np.zeros(shape, dtype=bool)
    cells = np.zeros(shape, dtype=bool)  # skimage's mask: cell c is processed if cells[c + 1]
    samples = primitives = 0
    for tree, starts in zip(trees, leaf_sets):
        starts = starts - origin
        lo, hi = starts.min(axis=0), np.minimum(starts.max(axis=0) + LEAF_CELLS + 1, shape)
        box = tuple(slice(lo[a], hi[a]) for a in range(3))  # the group's leaves lie in here
        leaf_cells = _leaf_cells(starts - lo, hi - lo)
        cells[tuple(slice(lo[a] + 1, hi[a]) for a in range(3))] |= leaf_cells
        need = _cell_corners(leaf_cells)
        need &= ~done[box]  # a sample shared with an earlier group is valid for either tree
        index = np.nonzero(need)
        points = np.stack([local[a][index[a] + lo[a]] for a in range(3)], axis=1)
        volume[box][index] = evaluate(tree, points, dtype=dtype)
        done[box] |= need
        samples += len(points)
        primitives += len(points) * primitive_count(tree)
    low = [origin[a] == 0 for a in range(3)]  # which faces of the region are the grid's pad
    high = [origin[a] + shape[a] - 1 == last[a] for a in range(3)]
    for a in range(3):
        if low[a]:
            volume[(slice(None),) * a + (0,)] = grid.pad_value
        if high[a]:
            volume[(slice(None),) * a + (-1,)] = grid.pad_value
    nudge_zeros(volume, grid)
    mirror_pad(volume, grid, low, high)
    surface = extract_masked(volume, cells, tuple(origin), grid, axes)
    if surface is not None:
        surface.normals = field_normals(normal_tree, surface.positions, grid.normal_eps)
    return surface, samples, primitives


def _regions(groups: list) -> dict[tuple, tuple[list, list, list]]:
    """The leaf groups split by region: {region key: (trees, leaf starts, keeps)}."""
    regions: dict[tuple, tuple[list, list, list]] = {}
    for tree, starts, keep in groups:
        keys = starts // REGION_CELLS
        order = np.lexsort(keys.T[::-1])
        keys, starts = keys[order], starts[order]
        bounds = np.flatnonzero(np.any(np.diff(keys, axis=0) != 0, axis=1)) + 1
        for chunk in np.split(starts, bounds):
            trees, leaf_sets, keeps = regions.setdefault(tuple(chunk[0] // REGION_CELLS), ([], [], []))
            trees.append(tree)
            leaf_sets.append(chunk)
            keeps.append(keep)
    return regions


def _block_task(root: n.Node, start: np.ndarray, size: int, grid: Grid, dtype):
    """One top block, end to end: its leaves, then each of its regions sampled and extracted.

    Returns the block's welded surface (or None), which of its vertices lie on the block's faces
    (the only ones another block can share) and the block's SparseStats."""
    stats = SparseStats()
    groups = find_leaves(root, grid, stats, start[None, :], size)
    stats.leaves = sum(len(starts) for _, starts, _ in groups)
    surfaces = []
    for key, (trees, leaf_sets, keeps) in _regions(groups).items():
        surface, samples, primitives = _region_task(np.asarray(key) * REGION_CELLS, trees, leaf_sets,
                                                    grid, dtype, region_tree(root, keeps))
        surfaces.append(surface)
        stats.samples += samples
        stats.primitive_evaluations += primitives
    surface = weld_keyed(surfaces)
    if surface is None:
        return None, None, stats
    high = np.minimum(start + size, np.asarray(grid.padded_shape) - 1)
    return surface, on_faces(surface.keys, start, high, grid), stats


PROCESS_MIN_SAMPLES = 96**3  # grids below this run on threads: forking costs more than it saves


def worker_count() -> int:
    """CPUs this process may run on (at least 1, at most 16)."""
    try:
        return max(1, min(16, len(os.sched_getaffinity(0))))
    except AttributeError:  # not on Linux
        return max(1, min(16, os.cpu_count() or 1))


def default_executor(grid: Grid) -> Executor:
    """Worker processes for big grids, threads otherwise.

    scikit-image's marching cubes and numpy's small operations hold the GIL, so threads overlap
    little; forked workers inherit every import and need no start-up. Fork is used only where it
    is safe: a platform that has it, a process with one thread, and not a daemon (a daemon — the
    service's own workers — may not have children; its parallelism is across requests)."""
    workers = worker_count()
    big = math.prod(grid.padded_shape) >= PROCESS_MIN_SAMPLES
    if (big and workers > 1 and "fork" in multiprocessing.get_all_start_methods()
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
    pruning, sampling, extraction, normals and the weld of the block's regions all run in the
    tasks; the parent only matches the vertices on the blocks' faces."""
    stats = stats if stats is not None else SparseStats()
    root = flatten(node)
    starts, size = top_blocks(grid)
    stats.dense_primitive_evaluations = math.prod(grid.samples) * primitive_count(node)
    pool, own = (executor, False) if executor is not None else (default_executor(grid), True)
    try:
        futures = [pool.submit(_block_task, root, start, size, grid, dtype) for start in starts]
        parts = []
        for done, future in enumerate(futures, 1):
            surface, seam, part = future.result()
            parts.append((surface, seam))
            _add(stats, part)
            if progress:
                progress(done / len(futures))
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)
    return join(parts)
