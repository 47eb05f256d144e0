"""Marching cubes on blocks of the padded grid, welded by exact edge keys.

scikit-image extracts each block; its float32 vertices only tell *which* grid edge a vertex lies
on. The position is then recomputed in float64 from the two samples of that edge, and the edge's
global index is the weld key, so blocks of any size give bit-identical vertices and need no
epsilon to weld (MEASUREMENTS.md: seams).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage.measure import marching_cubes

from sdf.mesh.grid import Grid

ZERO_BAND = 1e-3  # samples with |f| below ZERO_BAND · step are moved outside (exact-zero pitfall)


@dataclass
class BlockSurface:
    keys: np.ndarray  # (V,) int64 global edge keys
    positions: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, indices into this block's vertices


def nudge_zeros(values: np.ndarray, grid: Grid) -> np.ndarray:
    """Moves near-zero samples to +band so no vertex sits on a sample (in place)."""
    band = ZERO_BAND * grid.step
    values[np.abs(values) < band] = band
    return values


def extract_block(values: np.ndarray, start: tuple[int, int, int], grid: Grid,
                  axes: list[np.ndarray]) -> BlockSurface | None:
    """Surface of one block of samples whose first sample has padded index ``start``."""
    if values.min() >= 0 or values.max() <= 0:
        return None
    verts, faces, _, _ = marching_cubes(values, level=0.0, allow_degenerate=True)
    frac = np.abs(verts - np.round(verts))
    axis = np.argmax(frac, axis=1)
    rows = np.arange(len(verts))
    low = np.round(verts).astype(np.int64)
    low[rows, axis] = np.floor(verts[rows, axis]).astype(np.int64)
    high = low.copy()
    high[rows, axis] += 1
    v0 = values[low[:, 0], low[:, 1], low[:, 2]].astype(np.float64)
    v1 = values[high[:, 0], high[:, 1], high[:, 2]].astype(np.float64)
    t = v0 / (v0 - v1)
    g = low + np.asarray(start, dtype=np.int64)
    positions = np.stack([axes[i][g[:, i]] for i in range(3)], axis=1)
    positions[rows, axis] += t * grid.step
    nx, ny, nz = grid.padded_shape
    keys = ((axis * nx + g[:, 0]) * ny + g[:, 1]) * nz + g[:, 2]
    return BlockSurface(keys=keys, positions=positions, faces=faces.astype(np.int64))


def weld(blocks: list[BlockSurface]) -> tuple[np.ndarray, np.ndarray]:
    """One indexed mesh from block surfaces: shared edge keys become one vertex."""
    blocks = [b for b in blocks if b is not None and len(b.faces)]
    if not blocks:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    keys = np.concatenate([b.keys for b in blocks])
    positions = np.concatenate([b.positions for b in blocks])
    offsets = np.cumsum([0] + [len(b.keys) for b in blocks[:-1]])
    faces = np.concatenate([b.faces + o for b, o in zip(blocks, offsets)])
    unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return positions[first], faces[keep]
