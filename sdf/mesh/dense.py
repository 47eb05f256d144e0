"""Dense meshing: every grid sample is evaluated, slab by slab, then extracted in blocks."""

from __future__ import annotations

import numpy as np

from sdf import nodes as n
from sdf.eval.point import evaluate
from sdf.eval.sampling import sampling
from sdf.jit import ENABLED
from sdf.mesh import dense_kernels as kernels
from sdf.mesh.extract import ZERO_BAND, extract_blocks, mirror_pad, nudge_zeros, weld
from sdf.mesh.grid import Grid

SLAB_POINTS = 1 << 20  # samples evaluated per call (bounded memory for the points array)
BLOCK_CELLS = 64  # cells per block edge for extraction (bounds the extractor's work arrays)


def sample_grid(node: n.Node, grid: Grid, dtype=np.float64, progress=None) -> np.ndarray:
    """The padded grid of field values: zeros nudged, the pad layer closing every surface."""
    axes = grid.axes()
    values = np.full(grid.padded_shape, grid.pad_value, dtype=dtype)
    nx, ny, nz = grid.samples
    if ENABLED:
        with sampling(axes):  # lattices look their samples' coordinates up on the axes
            return _sample_compiled(node, grid, dtype, progress, axes, values)
    xs, ys = np.meshgrid(axes[0][1:-1], axes[1][1:-1], indexing="ij")
    plane = np.stack([xs.ravel(), ys.ravel()], axis=1)
    per_slab = max(1, SLAB_POINTS // (nx * ny))
    for k0 in range(0, nz, per_slab):
        k1 = min(nz, k0 + per_slab)
        zs = axes[2][1 + k0 : 1 + k1]
        points = np.empty((len(plane) * len(zs), 3), dtype=dtype)
        points[:, :2] = np.tile(plane, (len(zs), 1))
        points[:, 2] = np.repeat(zs, len(plane))
        slab = evaluate(node, points, dtype=dtype).reshape(len(zs), nx, ny)
        values[1:-1, 1:-1, 1 + k0 : 1 + k1] = np.moveaxis(slab, 0, -1)
        if progress:
            progress(0.8 * k1 / nz)
    nudge_zeros(values, grid)
    return mirror_pad(values, grid, [True] * 3, [True] * 3)


def _sample_compiled(node, grid, dtype, progress, axes, values):
    """``sample_grid`` with its slab points and stores in kernels (the same values): each slab
    nudged as it is stored (the pad, one cell outside, is never nudged)."""
    nx, ny, nz = grid.samples
    band = values.dtype.type(ZERO_BAND * grid.step)
    per_slab = max(1, SLAB_POINTS // (nx * ny))
    for k0 in range(0, nz, per_slab):
        k1 = min(nz, k0 + per_slab)
        points = np.empty((nx * ny * (k1 - k0), 3), dtype=dtype)
        kernels.slab_points(points, axes[0], axes[1], axes[2][1 + k0 : 1 + k1])
        slab = np.ascontiguousarray(evaluate(node, points, dtype=dtype).reshape(-1))
        kernels.store_slab(values, slab, k0, band)
        if progress:
            progress(0.8 * k1 / nz)
    return mirror_pad(values, grid, [True] * 3, [True] * 3)


def block_starts(shape: tuple[int, int, int], cells: int):
    """Start indices of blocks of ``cells`` cells covering a padded grid (blocks share a face)."""
    ranges = [range(0, max(s - 1, 1), cells) for s in shape]
    return [(i, j, k) for i in ranges[0] for j in ranges[1] for k in ranges[2]]


def mesh_dense(node: n.Node, grid: Grid, dtype=np.float64, progress=None):
    """Vertices and faces of the zero set over ``grid`` with every sample evaluated (normals None:
    the caller takes them from the field)."""
    values = sample_grid(node, grid, dtype, progress)
    axes = grid.axes()
    starts = block_starts(values.shape, BLOCK_CELLS)
    blocks = []
    for count, (i, j, k) in enumerate(starts, 1):
        block = values[i : i + BLOCK_CELLS + 1, j : j + BLOCK_CELLS + 1, k : k + BLOCK_CELLS + 1]
        surface, _ = extract_blocks(block[None], np.array([[i, j, k]]), grid, axes)
        blocks.append(surface)
        if progress:
            progress(0.8 + 0.2 * count / len(starts))
    return weld(blocks)
