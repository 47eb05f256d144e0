"""How much memory the sparse mesher may need, estimated before it starts.

Where the memory goes: inside a top block (one task), ``find_leaves`` bounds the *whole* tree over
every box of a level at once (pruning happens at the leaves only), so an n-ary node of C children
makes (C × boxes) arrays of float64 interval bounds, and its (C × boxes) pruning masks; the leaf
level has the most boxes, up to (block / LEAF_CELLS)³. ``sdf.eval.batch`` then evaluates the pruned
trees as (children × points) arrays, which pruning keeps small. A task runs on each of the
executor's threads at once. A smooth union of 9,999 tiny spheres at 256³ is 9,999 × 32,768 boxes ×
8 bytes = 2.6 GB per array; measured, it grew past 12 GiB.

Then the surface: every crossing cell costs the extraction its triangles, welding keys and normals
(marching cubes), or its Hermite data, patches, fans and the checks' arrays (``extractor="dual"``,
one pass over all the cells at once). The cells are counted on a coarse grid over the same box and
scaled by the area, (resolution / coarse)²: 0.99–1.12 of the true count on S1, S2 and S4 at 64–256³
(S4 counted at 48: at 24 over a third of its cells cross). Measured (a fresh process's VmHWM, blocks on
threads as in the service's workers) over ``BASE_BYTES``, per counted cell: marching cubes at most
0.28 KiB (S4 at 256³ and 512³), dual at most 5.3 KiB (S1 and S4 at 256³: S4's peak was 4.3 GiB,
marching cubes' 0.46).

The estimate is an upper bound of those arrays (every box crossing the surface) and of the surface's
measured cost, meant to refuse the scenes that cannot fit before they start; a worker's memory
ceiling catches the rest.
"""

from __future__ import annotations

import numpy as np

from sdf import nodes as n
from sdf.eval.point import widest
from sdf.eval.prune import flatten
from sdf.mesh.grid import make_grid, mesh_bounds
from sdf.mesh.leaves import LEAF_CELLS
from sdf.mesh.sparse import top_block_size, worker_count

ARRAYS = 2  # (C × boxes) float64 arrays alive at once per task: the children's lower and upper bounds
BASE_BYTES = 256 * 1024 * 1024  # the worker itself (numpy, scipy, VTK) and a mesh's own arrays
CELL_BYTES = {"marching_cubes": 400, "dual": 12 * 1024}  # a counted crossing cell: MC 1.4× the worst
                                                         # measured (287 B; a 256³ gyroid of 9.7 M
                                                         # cells peaked at 150 B each), dual over 2×
COARSE_CELLS = 24  # cells along the longest side of the grid the crossing cells are counted on
SATURATED = 0.25  # a coarse grid with more of its cells crossing does not resolve the surface
FINEST_COARSE = 96  # the finest grid counted on (97³ samples)


def sparse_peak_bytes(node: n.Node, resolution: int, bounds=None, threads: int | None = None,
                      extractor: str = "marching_cubes") -> int:
    """An upper bound of the mesher's peak memory for ``node`` at ``resolution`` by ``extractor``, in
    bytes: ``blocks_peak_bytes`` and the surface's cost (its crossing cells, ``surface_cells``).

    >>> sphere = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    >>> [round(sparse_peak_bytes(sphere, 256, threads=1, extractor=e) / 2**20) for e in CELL_BYTES]  # MiB
    [368, 3691]
    """
    return (blocks_peak_bytes(node, resolution, bounds, threads)
            + int(CELL_BYTES[extractor] * surface_cells(node, resolution, bounds)))


def surface_cells(node: n.Node, resolution: int, bounds=None) -> float:
    """The crossing cells at ``resolution``, estimated: those of a coarse grid over the same box
    (``COARSE_CELLS`` along its longest side) times (resolution / coarse)². Where more than
    ``SATURATED`` of its cells cross, the surface is finer than the coarse grid: it is doubled (up
    to ``FINEST_COARSE``), and if it is still saturated the count is scaled as a volume, (resolution
    / coarse)³, at most every cell.

    >>> round(surface_cells(n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0), 256) / 294296, 1)  # counted
    1.0
    """
    box = mesh_bounds(node, resolution, bounds)
    coarse = min(resolution, COARSE_CELLS)
    crossing, cells = _crossing_cells(node, box, coarse)
    while crossing > SATURATED * cells and coarse < min(resolution, FINEST_COARSE):
        coarse = min(2 * coarse, resolution, FINEST_COARSE)
        crossing, cells = _crossing_cells(node, box, coarse)
    power = 3 if crossing > SATURATED * cells else 2
    return crossing * (resolution / coarse) ** power


def _crossing_cells(node: n.Node, box, coarse: int) -> tuple[int, int]:
    """Crossing cells and all cells of the grid of ``coarse`` cells over ``box``."""
    from sdf.eval.point import evaluate

    grid = make_grid(*box, coarse)
    axes = [grid.origin[i] + grid.step * np.arange(grid.samples[i]) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = (np.asarray(evaluate(node, points)) < 0).reshape(grid.samples).astype(np.int8)
    corners = sum(inside[i:inside.shape[0] - 1 + i, j:inside.shape[1] - 1 + j, k:inside.shape[2] - 1 + k]
                  for i in (0, 1) for j in (0, 1) for k in (0, 1))
    return int(np.count_nonzero((corners > 0) & (corners < 8))), corners.size


def blocks_peak_bytes(node: n.Node, resolution: int, bounds=None, threads: int | None = None) -> int:
    """An upper bound of the sparse mesher's blocks' peak memory (the tree's interval arrays).

    >>> sphere = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    >>> blocks_peak_bytes(sphere, 256, threads=1) < 512 * 2**20
    True
    >>> many = n.Union(children=tuple(n.Sphere(center=(i / 5000, 0.0, 0.0), radius=0.01) for i in range(5000)))
    >>> blocks_peak_bytes(many, 256, threads=2) > 4 * 2**30
    True
    """
    lo, hi = mesh_bounds(node, resolution, bounds)
    grid = make_grid(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64), resolution)
    return _peak(node, top_block_size(max(grid.padded_shape) - 1), threads)


def sparse_peak_bound(node: n.Node, resolution: int, threads: int | None = None,
                      extractor: str = "marching_cubes") -> int:
    """An upper bound of ``sparse_peak_bytes`` for any bounds, without building the grid or sampling
    the field: a check that passes with it needs no closer estimate (a grid has at most
    ``resolution`` + 1 samples a side, + 2 of pad, the slack of 2 more keeps it an upper bound; the
    surface has at most every cell, resolution³).

    >>> sphere = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    >>> sparse_peak_bound(sphere, 200, threads=2) >= sparse_peak_bytes(sphere, 200, threads=2)
    True
    """
    return blocks_peak_bound(node, resolution, threads) + CELL_BYTES[extractor] * resolution ** 3


def blocks_peak_bound(node: n.Node, resolution: int, threads: int | None = None) -> int:
    """An upper bound of ``blocks_peak_bytes`` for any bounds, without building the grid."""
    return _peak(node, top_block_size(resolution + 4), threads)


def _peak(node: n.Node, block: int, threads: int | None) -> int:
    boxes = (block // LEAF_CELLS) ** 3  # leaf boxes of one top block, all of them crossing at worst
    width = max(1, widest(flatten(node)))
    threads = threads or worker_count()
    return BASE_BYTES + threads * ARRAYS * width * boxes * 8
