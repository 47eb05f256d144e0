"""Sparse meshing: interval-pruned blocks, evaluated and extracted only where surface may be.

The padded grid is cut into a few top blocks, one executor task each. Inside a task, blocks are
refined coarse to fine: a block whose interval bounds show that every sample has the same sign
(after the zero nudge) holds no triangle and is dropped. Each surviving leaf (LEAF_CELLS cells a
side) gets the tree pruned to the children that can matter there. A task then samples all its
leaves at once, each sample once (``sdf.mesh.leaves``: a leaf evaluates the samples it owns
and copies its face samples from the neighbour that owns them), extracts every leaf in one
vectorized marching-cubes call (``sdf.mesh.cubes``), gives each vertex one canonical slot and
takes normals from each leaf's pruned tree; the parent joins the tasks at their faces'
vertices. The mesh — vertices, faces and normals — equals the dense one bit for bit.

The knobs are the module constants: LEAF_CELLS (``sdf.mesh.leaves``: pruning granularity),
TOP_MIN_CELLS (task size), SHARED_TREE_LEAVES and WIDE_TREE_LEAVES (fewer evaluation groups
for a few more children per sample) and, for the default executor, PROCESS_MIN_SAMPLES and
THREAD_MAX_PRIMITIVES.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import threading
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import zip_longest

import numpy as np

from sdf import nodes as n
from sdf.eval import blend_kernels
from sdf.eval.batch import homogeneous, masked_union_gradient, union_assess
from sdf.eval.gradient import normals as field_normals
from sdf.eval.gradient import unit_normals
from sdf.eval.point import evaluate, widest
from sdf.eval.prune import MARGIN, assess, flatten, primitive_count, prune_masks, restrict
from sdf.eval.sampling import sampling
from sdf.eval.tape import tape_for
from sdf.jit import ENABLED
from sdf.mesh import leaves_kernels as leaf_kernels
from sdf.mesh import sparse_kernels as kernels
from sdf.mesh.extract import ZERO_BAND, extract_blocks, join, on_faces
from sdf.mesh.grid import Grid
from sdf.mesh.leaves import LEAF_CELLS, sample_leaves


@dataclass
class SparseStats:
    """What the pruning bought: counts of blocks and of primitive evaluations."""

    interval_boxes: int = 0  # boxes bounded by interval arithmetic, all levels
    leaves: int = 0  # leaf blocks sampled
    samples: int = 0  # grid samples evaluated
    primitive_evaluations: int = 0  # Σ samples × primitives in the pruned tree
    dense_primitive_evaluations: int = 0  # what the dense method would cost
    levels: list = field(default_factory=list)  # boxes kept per level


def _box_of(starts: np.ndarray, size: int, grid: Grid,
            probes: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World centre and half-extent of each block, and whether it holds pad samples.

    The box spans the block's whole index range and, with ``probes``, the normals' probe step
    beyond it, so the tree pruned for it also gives the dense mesher's values at every normal
    probe of its vertices; whether a block holds surface needs only its samples. (Sample k of an
    axis lies at origin + step·(k − 1), as ``Grid.axes`` places it.)"""
    if ENABLED:
        return kernels.box_of(np.ascontiguousarray(starts, dtype=np.int64), size,
                              np.asarray(grid.origin, dtype=np.float64), float(grid.step),
                              np.asarray(grid.samples, dtype=np.int64), grid.normal_eps if probes else 0.0)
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
    if ENABLED:
        return kernels.children(np.ascontiguousarray(starts, dtype=np.int64), size,
                                np.asarray(limit, dtype=np.int64))
    offsets = np.array([[i, j, k] for i in (0, size) for j in (0, size) for k in (0, size)])
    kids = (starts[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    return kids[np.all(kids < limit, axis=1)]


SHARED_TREE_LEAVES = 2  # the leaves of each block of this many leaves a side share one tree, the
                        # union of their pruned children: a few more children per sample, fewer
                        # (per-call costly) groups; WIDE_TREE_LEAVES for a node of WIDE_CHILDREN
                        # or more children, whose leaves would otherwise form many small groups.
WIDE_TREE_LEAVES = 4    # 256³, 2 cores, sharing 1, 2, 4, 8: S5 (200 children) 2.53, 1.19, 0.89,
WIDE_CHILDREN = 16      # 1.94 s; S3 (64) 0.89, 0.86, 0.74, 0.67; S5 at 512³ 4.66 s with 2, 3.17
                        # with 4; but S2 0.33 → 0.35 and S4 0.72 → 0.76 from 2 to 4 (2 children).
                        # (A root union of spheres or capsules shares nothing now: each leaf keeps
                        # its own children, all evaluated in one masked pass: ``_fused_leaves``.)


def _sharing(tree: n.Node) -> int:
    """Leaves a side of the blocks whose leaves share one pruned tree of ``tree``."""
    return WIDE_TREE_LEAVES if widest(tree) >= WIDE_CHILDREN else SHARED_TREE_LEAVES


def _shared_masks(mask: np.ndarray, starts: np.ndarray, leaves: int) -> np.ndarray:
    """Each leaf's child mask OR-ed over the leaves of its block of ``leaves`` leaves a side."""
    block = starts // (leaves * LEAF_CELLS)
    key = (block[:, 0] * (block[:, 1].max() + 1) + block[:, 1]) * (block[:, 2].max() + 1) + block[:, 2]
    _, parent = np.unique(key, return_inverse=True)
    parent = parent.reshape(-1)
    if ENABLED:
        return leaf_kernels.shared_masks(np.ascontiguousarray(mask), parent, int(parent.max()) + 1)
    union = np.zeros((parent.max() + 1, mask.shape[0]), dtype=bool)
    np.logical_or.at(union, parent, mask.T)
    return union[parent].T


NARY = (n.Union, n.Intersection, n.Difference, n.Blend)


TOP_MIN_CELLS = 64  # top blocks (tasks) span at least this many cells a side


def top_block_size(longest: int) -> int:
    """The side of the top blocks, in cells, for a grid whose longest axis has ``longest`` + 1
    padded samples; it grows with ``longest``."""
    levels = max(0, math.ceil(math.log2(max(longest / LEAF_CELLS, 1))) - 2)
    return max(LEAF_CELLS << levels, TOP_MIN_CELLS)


def top_blocks(grid: Grid) -> tuple[np.ndarray, int]:
    """Starts and size of the coarsest blocks: two to four per axis, a power-of-two multiple
    of LEAF_CELLS and at least TOP_MIN_CELLS."""
    limit = np.asarray(grid.padded_shape) - 1  # a block must start before the last sample
    size = top_block_size(int(limit.max()))
    ranges = [np.arange(0, limit[i], size) for i in range(3)]
    return np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, 3), size


def _prune_leaves(tree: n.Node, starts: np.ndarray, mask: np.ndarray, grid: Grid,
                  stats: SparseStats) -> list:
    """Leaves grouped by the tree pruned for each: [(tree, starts)] (see ``find_leaves``).

    Pruning happens at the leaf level only: coarser blocks just drop the boxes without surface,
    with the whole tree (finer trees at every level multiplied the groups, and a group's
    numpy calls cost the same for 6 boxes as for 600). A tree that collapses to one n-ary child
    is pruned again inside that child, on the same leaves."""
    sharing = _sharing(tree)
    if sharing > 1:
        mask = _shared_masks(mask, starts, sharing)
    groups = []
    for keep, idx in prune_masks(tree, mask):
        variant, boxes = restrict(tree, keep), starts[idx]
        # collapsed to one child (a coloured tree's child comes back in its colour: not the same object)
        if isinstance(variant, NARY) and keep.sum() == 1 and not isinstance(tree, n.Blend):
            center, half, _ = _box_of(boxes, LEAF_CELLS, grid)
            stats.interval_boxes += len(boxes)
            _, _, inner = assess(variant, center, half)
            groups.extend(_prune_leaves(variant, boxes, inner, grid, stats))
        else:
            groups.append((variant, boxes))
    return groups


def find_leaves(node: n.Node, grid: Grid, stats: SparseStats, starts: np.ndarray | None = None,
                size: int | None = None) -> list[tuple[n.Node, np.ndarray]]:
    """Leaf blocks that may hold surface, grouped by their pruned tree: [(tree, starts)],
    refined from the given blocks of ``size`` cells (by default every top block)."""
    limit = np.asarray(grid.padded_shape) - 1
    if starts is None:
        starts, size = top_blocks(grid)
    if fused_union(node):
        return _find_fused_leaves(node, grid, stats, starts, size, limit)
    band = ZERO_BAND * grid.step
    while True:
        center, half, pad = _box_of(starts, size, grid, probes=False)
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
            center, half, _ = _box_of(starts, size, grid)
            stats.interval_boxes += len(starts)
            _, _, mask = assess(node, center, half)
            return _prune_leaves(node, starts, mask, grid, stats)
        size //= 2
        starts = _children(starts, size, limit)


def _fused_leaves(root: n.Union, grid: Grid, stats: SparseStats, start: np.ndarray, size: int):
    """For a root union of spheres or capsules: the block's leaves, each its own group with the
    children its own mask keeps (no tree per group: one masked pass evaluates them all), as
    (groups, fused) for ``sample_leaves``; (None, None) where no leaf may hold surface."""
    limit = np.asarray(grid.padded_shape) - 1
    starts, mask = _fused_leaf_masks(root, grid, stats, start[None, :], size, limit)
    if not len(starts):
        return None, None
    counts = mask.sum(axis=0)
    members = np.nonzero(mask.T)[1].astype(np.int64)  # leaf by leaf, children ascending
    begin = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return [(root, starts)], (root, begin, members)


def _fused_leaf_masks(node: n.Union, grid: Grid, stats: SparseStats, starts: np.ndarray, size: int,
                      limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The leaves that may hold surface under a union of spheres or capsules and each one's
    (children, leaves) pruning mask. Each level's boxes weigh only the children their parent
    box kept (a child more than k above the smallest upper bound over a box stays so over its
    sub-boxes; sdf.eval.batch.union_assess), and every level's masks hold out to the normals'
    probes, so the leaf level's mask is the pruning mask as it is."""
    band = ZERO_BAND * grid.step
    among = None
    while True:
        center, half, pad = _box_of(starts, size, grid, probes=False)
        stats.interval_boxes += len(starts)
        lo, hi, mask = union_assess(node.children, center, half, node.smooth, MARGIN, among, grid.normal_eps)
        crossing = _may_cross(lo, hi, pad, band)
        starts, mask = starts[crossing], mask[:, crossing]
        stats.levels.append(len(starts))
        if size == LEAF_CELLS or not len(starts):
            return starts, mask
        size //= 2
        starts, parent = _children_of(starts, size, limit)
        among = mask[:, parent]


def _find_fused_leaves(node: n.Union, grid: Grid, stats: SparseStats, starts: np.ndarray, size: int,
                       limit: np.ndarray) -> list:
    """``find_leaves`` for a union of spheres or capsules (``_fused_leaf_masks``' leaves grouped
    by their pruned trees)."""
    starts, mask = _fused_leaf_masks(node, grid, stats, starts, size, limit)
    return _prune_leaves(node, starts, mask, grid, stats) if len(starts) else []


def _children_of(starts: np.ndarray, size: int, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_children`` (in its order) and the index of each one's block."""
    offsets = np.array([[i, j, k] for i in (0, size) for j in (0, size) for k in (0, size)])
    kids = (starts[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    inside = np.all(kids < limit, axis=1)
    return kids[inside], np.repeat(np.arange(len(starts)), 8)[inside]


def _block_task(root: n.Node, start: np.ndarray, size: int, grid: Grid, dtype):
    """One top block, end to end: its leaves, their samples, one extraction (each vertex in one
    canonical leaf slot, so the block's surface comes out welded) and the normals (each vertex
    from its leaf's pruned tree).

    Returns the block's surface (or None), which of its vertices lie on the block's faces
    (the only ones another block can share) and the block's SparseStats."""
    stats = SparseStats()
    if fused_union(root):  # each leaf its own group, all in one masked pass (batch kernels)
        groups, fused = _fused_leaves(root, grid, stats, start, size)
    else:
        groups, fused = find_leaves(root, grid, stats, start[None, :], size), None
    if not groups:
        return None, None, stats
    stats.leaves = sum(len(leaf_starts) for _, leaf_starts in groups)
    axes = grid.axes()
    with sampling(axes):  # lattices look their samples' coordinates up on the axes
        values, leaves, group_of = sample_leaves(groups, grid, axes, dtype, stats, start, size, fused)
    surface, leaf_of = extract_blocks(values, leaves.starts, grid, axes, leaves.canonical)
    if surface is None:
        return None, None, stats
    with sampling(axes):  # and so do the normals' vertices, two of whose coordinates are axis values
        surface.normals = _normals(root, groups, fused, surface, leaf_of, group_of, grid)
    high = np.minimum(start + size, np.asarray(grid.padded_shape) - 1)
    seam = on_faces(surface, start, high, grid)
    surface.samples = None  # the parent needs keys, positions, normals and faces only
    return surface, seam, stats


def _normals(root: n.Node, groups, fused, surface, leaf_of, group_of, grid: Grid) -> np.ndarray:
    """The block's vertex normals, each from its leaf's pruned tree — or all from the root's
    tape where it is short: a pruned tree's gradient is the whole tree's inside its leaves (the
    dense mesher takes the whole tree's, and sparse equals dense), and one pass over all the
    vertices costs less than sorting them into groups (S4 at 256³: 9 % of the CPU time)."""
    if fused is not None:  # every vertex in its own leaf's pruned union, in one pass
        _, begin, members = fused
        g = masked_union_gradient(root, surface.positions, np.asarray(leaf_of, dtype=np.int64), begin, members)
        return unit_normals(g)
    if len(groups) == 1:
        return field_normals(groups[0][0], surface.positions, grid.normal_eps)
    tape = tape_for(root, np.dtype(np.float64)) if ENABLED else None
    if tape is not None and len(tape.ops) <= ROOT_NORMALS_MAX_OPS:
        return field_normals(root, surface.positions, grid.normal_eps)
    vertex_group = group_of[leaf_of]  # each group's vertices, ascending (a stable sort by group)
    if ENABLED:
        order, cut = kernels.by_group(vertex_group, len(groups))
    else:
        order = np.argsort(vertex_group, kind="stable")
        cut = np.searchsorted(vertex_group[order], np.arange(len(groups) + 1))
    normals = np.empty_like(surface.positions)
    for g, (tree, _) in enumerate(groups):
        mine = order[cut[g] : cut[g + 1]]
        if len(mine):
            normals[mine] = field_normals(tree, surface.positions[mine], grid.normal_eps)
    return normals


ROOT_NORMALS_MAX_OPS = 16  # a taped root this short gives every vertex its normal (S2: 12 instructions,
                          # the same time as per group at 256³; S4: 3, 6 % faster)

PROCESS_MIN_SAMPLES = 200**3  # grids below this run on threads: forking and shipping the blocks
                              # back cost more than the GIL does, now that extraction and sampling
                              # are nogil kernels (2 shared cores, medians of 7, threads against
                              # processes: 128³ S2 0.125/0.176 s, S3 0.137/0.220, S5 0.164/0.237;
                              # 192³ S2 0.28/0.36, S3 0.31/0.58, S5 0.26/0.47; 256³ mixed: S2
                              # 0.33/0.24 and S3 0.53/0.45 with a core free, 0.28/0.37 and
                              # 0.49/0.59 with none; was 96³ before the kernels)
THREAD_MAX_PRIMITIVES = 4  # trees this small run on threads at any size: their blocks are mostly
                           # nogil kernels and big numpy calls (256³, 2 shared cores, serial →
                           # 2 threads: S1 0.112 → 0.078 s, S4 0.665 → 0.421 s; processes 0.185,
                           # 0.582); bigger trees spend more time in many small evaluation calls
                           # that hold the GIL, and at 256³ can gain from processes


INLINE_MAX_SAMPLES = 160**3  # in a daemon process (the service's workers, whose parallelism is
                             # across requests) grids below this mesh in the calling thread: at
                             # 128³ the playground's edit took 24.7 ms inline and 35.7 on two
                             # threads, S2 76 and 144 ms (2 cores, both busy with other requests)


class InlineExecutor(Executor):
    """Runs each task at once, in the calling thread (no pool, no hand-off)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # delivered through the future, as a pool would
            future.set_exception(exc)
        return future


def fused_union(node: n.Node) -> bool:
    """A union of all spheres or all capsules: its values, bounds and gradient are single
    compiled passes, so threads run it side by side (256³: S5 0.19 s on threads, 0.21 on
    processes; 384³ 0.42 and 0.50; S3 0.42 and 0.48 at 384³)."""
    return type(node) is n.Union and homogeneous(node.children) is not None  # a subclass: its own field


def fused_blend(node: n.Node) -> bool:
    """A blend of short skeletons that sdf.eval.blend_kernels sums in one compiled pass (values,
    bounds and gradient alike): threads run its blocks side by side (256³, 2 cores, medians of
    5, threads against processes: segment_blend_60 0.154/0.201 s, blobby_figure 0.075/0.110,
    metaball_cluster 0.051/0.088; inline 0.223, 0.093, 0.077)."""
    return ENABLED and type(node) is n.Blend and blend_kernels.fusible(node)


def taped(node: n.Node) -> bool:
    """A tree that runs on a tape (sdf.eval.tape): its sampling and normals are compiled passes
    that release the GIL, so threads run its blocks side by side (256³ S2, 2 cores: 0.139 s on
    threads, 0.256 on processes, 0.142 serial)."""
    return ENABLED and tape_for(node, np.dtype(np.float64)) is not None


def worker_count() -> int:
    """CPUs this process may run on (at least 1, at most 16)."""
    try:
        return max(1, min(16, len(os.sched_getaffinity(0))))
    except AttributeError:  # not on Linux
        return max(1, min(16, os.cpu_count() or 1))


def parallel_threads(grid: Grid) -> int:
    """Threads a pass over the mesh of ``grid`` may use: ``worker_count``, or 1 on one CPU and
    for a small grid in a daemon (see ``default_executor``)."""
    workers = worker_count()
    small = math.prod(grid.padded_shape) < INLINE_MAX_SAMPLES
    return 1 if workers == 1 or (multiprocessing.current_process().daemon and small) else workers


def default_executor(grid: Grid, node: n.Node | None = None) -> Executor:
    """Worker processes for big grids of big trees, threads otherwise, and the calling thread
    alone on one CPU or for a small grid in a daemon (the service's workers: their parallelism
    is across requests, and a second thread there only contends for the same cores).

    A small tree's block is a few big numpy calls that release the GIL, so threads overlap
    well and save the fork and the copy of the results back to the parent. A
    big tree's block makes many small calls that hold the GIL; forked workers run those in
    parallel, inherit every import and need no start-up. Fork is used only where it is safe: a
    platform that has it, a process with one thread, and not a daemon (a daemon — the
    service's own workers — may not have children; its parallelism is across requests)."""
    workers = parallel_threads(grid)
    if workers == 1:
        return InlineExecutor()
    big = math.prod(grid.padded_shape) >= PROCESS_MIN_SAMPLES
    small_tree = node is not None and (primitive_count(node) <= THREAD_MAX_PRIMITIVES or fused_union(node)
                                       or fused_blend(node) or taped(node))
    if (big and not small_tree and workers > 1 and "fork" in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1 and not multiprocessing.current_process().daemon):
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    return ThreadPoolExecutor(workers)


def _add(total: SparseStats, part: SparseStats) -> None:
    for name in ("interval_boxes", "leaves", "samples", "primitive_evaluations"):
        setattr(total, name, getattr(total, name) + getattr(part, name))
    total.levels = [a + b for a, b in zip_longest(total.levels, part.levels, fillvalue=0)]


def _warm(node: n.Node, grid: Grid) -> None:
    """One evaluation of the whole tree here before any block starts, so per-process caches (a
    mesh node's acceleration structures, a redistance's mesh) are built once in this process and
    inherited by forked workers, not rebuilt in each (a few ms for an analytic tree)."""
    centre = np.asarray(grid.origin) + grid.step * (np.asarray(grid.samples) - 1) / 2
    evaluate(node, centre[None, :])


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
    if executor is None:
        _warm(root, grid)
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
