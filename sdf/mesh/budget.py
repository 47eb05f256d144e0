"""How much memory the sparse mesher may need, estimated before it starts.

Where the memory goes: inside a top block (one task), ``find_leaves`` bounds the *whole* tree over
every box of a level at once (pruning happens at the leaves only), so an n-ary node of C children
makes (C × boxes) arrays of float64 interval bounds, and its (C × boxes) pruning masks; the leaf
level has the most boxes, up to (block / LEAF_CELLS)³. ``sdf.eval.batch`` then evaluates the pruned
trees as (children × points) arrays, which pruning keeps small. A task runs on each of the
executor's threads at once. A smooth union of 9,999 tiny spheres at 256³ is 9,999 × 32,768 boxes ×
8 bytes = 2.6 GB per array; measured, it grew past 12 GiB.

The estimate is an upper bound of those arrays (every box crossing the surface), meant to refuse
the scenes that cannot fit before they start; a worker's memory ceiling catches the rest.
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


def sparse_peak_bytes(node: n.Node, resolution: int, bounds=None, threads: int | None = None) -> int:
    """An upper bound of the sparse mesher's peak memory for ``node`` at ``resolution``, in bytes.

    >>> sphere = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    >>> sparse_peak_bytes(sphere, 256, threads=1) < 512 * 2**20
    True
    >>> many = n.Union(children=tuple(n.Sphere(center=(i / 5000, 0.0, 0.0), radius=0.01) for i in range(5000)))
    >>> sparse_peak_bytes(many, 256, threads=2) > 4 * 2**30
    True
    """
    lo, hi = mesh_bounds(node, resolution, bounds)
    grid = make_grid(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64), resolution)
    return _peak(node, top_block_size(max(grid.padded_shape) - 1), threads)


def sparse_peak_bound(node: n.Node, resolution: int, threads: int | None = None) -> int:
    """An upper bound of ``sparse_peak_bytes`` for any bounds, without building the grid: a check
    that passes with it needs no closer estimate (a grid has at most ``resolution`` + 1 samples a
    side, + 2 of pad; the slack of 2 more keeps it an upper bound).

    >>> sphere = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
    >>> sparse_peak_bound(sphere, 200, threads=2) >= sparse_peak_bytes(sphere, 200, threads=2)
    True
    """
    return _peak(node, top_block_size(resolution + 4), threads)


def _peak(node: n.Node, block: int, threads: int | None) -> int:
    boxes = (block // LEAF_CELLS) ** 3  # leaf boxes of one top block, all of them crossing at worst
    width = max(1, widest(flatten(node)))
    threads = threads or worker_count()
    return BASE_BYTES + threads * ARRAYS * width * boxes * 8
