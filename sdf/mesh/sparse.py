"""Sparse meshing: interval-pruned blocks, evaluated and extracted only where surface may be.

Blocks of the padded grid are refined coarse to fine. A block whose interval bounds show that
every sample has the same sign (after the zero nudge) holds no triangle and is dropped; inside
the others the tree is pruned to the children that can matter there. Leaf blocks are sampled and
extracted on an executor and welded by exact edge keys, so the mesh equals the dense one.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from sdf import nodes as n
from sdf.evaluate import evaluate
from sdf.interval import interval
from sdf.mesh.extract import ZERO_BAND, BlockSurface, extract_leaves, nudge_zeros, weld
from sdf.mesh.grid import Grid
from sdf.prune import MARGIN, primitive_count, prune

LEAF_CELLS = 8  # cells per leaf block edge: smaller prunes more, larger costs less per block
TASK_POINTS = 1 << 17  # samples per executor task (chunk size of the evaluation)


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
    """World centre and half-extent of the real samples of each block, and whether it has pad."""
    n_real = np.asarray(grid.samples)
    first = np.maximum(starts, 1)
    last = np.minimum(starts + size, n_real)  # real sample indices run 1..n
    lo = np.stack([axes[i][first[:, i]] for i in range(3)], axis=1)
    hi = np.stack([axes[i][last[:, i]] for i in range(3)], axis=1)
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


def find_leaves(node: n.Node, grid: Grid, stats: SparseStats) -> list[tuple[n.Node, np.ndarray]]:
    """Leaf blocks that may hold surface, grouped by their pruned tree: [(node, starts)]."""
    axes = grid.axes()
    limit = np.asarray(grid.padded_shape) - 1  # a block must start before the last sample
    levels = max(0, math.ceil(math.log2(max(limit.max() / LEAF_CELLS, 1))) - 2)
    size = LEAF_CELLS << levels
    ranges = [np.arange(0, limit[i], size) for i in range(3)]
    starts = np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3)
    groups = [(node, starts)]
    band = ZERO_BAND * grid.step
    while True:
        kept_groups = []
        for tree, block_starts in groups:
            center, half, pad = _box_of(block_starts, size, grid, axes)
            stats.interval_boxes += len(block_starts)
            lo, hi = interval(tree, center, half)
            keep = _may_cross(lo, hi, pad, band)
            if keep.any():
                for variant, idx in prune(tree, center[keep], half[keep]):
                    kept_groups.append((variant, block_starts[keep][idx]))
        stats.levels.append(sum(len(s) for _, s in kept_groups))
        if size == LEAF_CELLS:
            return kept_groups
        size //= 2
        groups = [(tree, _children(s, size, limit)) for tree, s in kept_groups]


_LOCAL = np.stack(np.meshgrid(*[np.arange(LEAF_CELLS + 1)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)


def _task(tree: n.Node, starts: np.ndarray, grid: Grid, dtype) -> BlockSurface | None:
    """Samples and extracts a batch of leaf blocks that share one pruned tree."""
    axes = grid.axes()
    last = np.asarray(grid.padded_shape) - 1
    index = np.minimum(starts[:, None, :] + _LOCAL[None, :, :], last)  # (K, B³, 3), clipped at the end
    points = np.stack([axes[i][index[..., i]] for i in range(3)], axis=-1).reshape(-1, 3)
    values = evaluate(tree, points.astype(dtype, copy=False), dtype=dtype)
    values = values.reshape(len(starts), *(LEAF_CELLS + 1,) * 3)
    pad = np.any((index == 0) | (index == last), axis=-1).reshape(values.shape)
    values[pad] = grid.pad_value
    nudge_zeros(values, grid)
    sizes = np.minimum(starts + LEAF_CELLS, last) - starts + 1
    return extract_leaves(values, sizes, starts, grid, axes)


def mesh_sparse(node: n.Node, grid: Grid, dtype=np.float64, progress=None,
                executor: Executor | None = None, stats: SparseStats | None = None):
    """Vertices and faces of the zero set over ``grid``, evaluating only near the surface."""
    stats = stats if stats is not None else SparseStats()
    groups = find_leaves(node, grid, stats)
    per_task = max(1, TASK_POINTS // (LEAF_CELLS + 1) ** 3)
    tasks = [(tree, starts[i : i + per_task]) for tree, starts in groups
             for i in range(0, len(starts), per_task)]
    samples_per_leaf = (LEAF_CELLS + 1) ** 3
    for tree, starts in tasks:
        stats.leaves += len(starts)
        stats.samples += len(starts) * samples_per_leaf
        stats.primitive_evaluations += len(starts) * samples_per_leaf * primitive_count(tree)
    stats.dense_primitive_evaluations = math.prod(grid.samples) * primitive_count(node)
    own = executor is None
    pool = executor or ThreadPoolExecutor(max_workers=2)
    try:
        futures = [pool.submit(_task, tree, starts, grid, dtype) for tree, starts in tasks]
        blocks = []
        for done, future in enumerate(futures, 1):
            blocks.append(future.result())
            if progress:
                progress(done / len(futures))
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)
    return weld(blocks)
