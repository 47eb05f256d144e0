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
    normals: np.ndarray | None = None  # (V, 3) when the block computed them


def nudge_zeros(values: np.ndarray, grid: Grid) -> np.ndarray:
    """Moves near-zero samples to +band so no vertex sits on a sample (in place)."""
    band = ZERO_BAND * grid.step
    values[np.abs(values) < band] = band
    return values


def mirror_pad(values: np.ndarray, grid: Grid, low: list[bool], high: list[bool]) -> np.ndarray:
    """Pad samples (in place) become max(pad, −inner neighbour), on the faces that are the grid's.

    A surface that leaves the bounds then closes exactly half a cell beyond them, whatever the
    field's magnitude (a constant pad put the cap at t ≈ 1 for deep interiors, where scikit-image's
    float32 vertex lands on the pad sample itself). Every pad sample must hold ``pad_value`` and
    the inner samples must be nudged before the call, so blocks and the whole grid agree.
    """
    for a in range(3):
        for is_pad, outer, inner in ((low[a], 0, 1), (high[a], -1, -2)):
            if is_pad:
                index = (slice(None),) * a
                values[index + (outer,)] = np.maximum(grid.pad_value, -values[index + (inner,)])
    return values


def edge_surface(verts: np.ndarray, faces: np.ndarray, samples, starts: np.ndarray, grid: Grid,
                 axes: list[np.ndarray]) -> BlockSurface:
    """Exact vertices and weld keys from marching-cubes output in block-local index units.

    ``samples(index)`` returns the block values at local indices (V, 3) of each vertex's block;
    ``starts`` (V, 3) is the padded global index of each vertex's block origin.

    Most vertices lie on a grid edge (one fractional coordinate, a sign change along it): their
    key is the edge and their position is recomputed in float64 from its two samples. Lewiner's
    marching cubes also adds a vertex inside some ambiguous cells (MC33's tunnels): it belongs
    to that cell alone, is keyed by the cell and keeps scikit-image's position (identical in
    every caller as long as blocks start at the same multiples of their size).
    """
    rounded = np.round(verts)
    frac = np.abs(verts - rounded)
    axis = np.argmax(frac, axis=1)
    rows = np.arange(len(verts))
    low = rounded.astype(np.int64)
    low[rows, axis] = np.floor(verts[rows, axis]).astype(np.int64)
    high = low.copy()
    high[rows, axis] += 1
    v0 = samples(low).astype(np.float64)
    v1 = samples(high).astype(np.float64)
    on_edge = (np.count_nonzero(frac, axis=1) == 1) & ((v0 < 0) != (v1 < 0))
    g = low + starts
    positions = np.stack([axes[i][g[:, i]] for i in range(3)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        positions[rows, axis] += np.where(on_edge, v0 / (v0 - v1), 0.0) * grid.step
    nx, ny, nz = grid.padded_shape
    keys = ((axis * nx + g[:, 0]) * ny + g[:, 1]) * nz + g[:, 2]
    inside = np.flatnonzero(~on_edge)
    if len(inside):
        cell = np.floor(verts[inside]).astype(np.int64)
        g_cell = cell + starts[inside]
        offset = (verts[inside] - cell).astype(np.float64) * grid.step
        positions[inside] = np.stack([axes[i][g_cell[:, i]] for i in range(3)], axis=1) + offset
        keys[inside] = 3 * nx * ny * nz + (g_cell[:, 0] * ny + g_cell[:, 1]) * nz + g_cell[:, 2]
    return BlockSurface(keys=keys, positions=positions, faces=faces.astype(np.int64))


def _at(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Samples at local indices, clamped to the block: a float32 vertex that rounds onto the
    block's last sample has no sample past it (its edge is then degenerate: not on an edge)."""
    top = np.asarray(values.shape, dtype=np.int64) - 1
    i = np.minimum(index, top)
    return values[i[:, 0], i[:, 1], i[:, 2]]


def crosses(values: np.ndarray) -> bool:
    """Does the block change sign (skimage raises on blocks without a crossing)?"""
    return values.min() < 0 < values.max()


def extract_block(values: np.ndarray, start: tuple[int, int, int], grid: Grid,
                  axes: list[np.ndarray]) -> BlockSurface | None:
    """Surface of one block of samples whose first sample has padded index ``start``."""
    if not crosses(values):
        return None
    verts, faces, _, _ = marching_cubes(values, level=0.0, allow_degenerate=True)
    starts = np.broadcast_to(np.asarray(start, dtype=np.int64), verts.shape)
    return edge_surface(verts, faces, lambda i: _at(values, i), starts, grid, axes)


def extract_masked(values: np.ndarray, mask: np.ndarray, start: tuple[int, int, int], grid: Grid,
                   axes: list[np.ndarray]) -> BlockSurface | None:
    """Surface of the cells of one block that ``mask`` selects (one marching-cubes call)."""
    if not crosses(values):
        return None
    try:
        verts, faces, _, _ = marching_cubes(values, level=0.0, allow_degenerate=True, mask=mask)
    except RuntimeError:  # skimage's way of saying that no selected cell crosses the level
        return None
    starts = np.broadcast_to(np.asarray(start, dtype=np.int64), verts.shape)
    return edge_surface(verts, faces, lambda i: _at(values, i), starts, grid, axes)


def weld_keyed(blocks: list[BlockSurface]) -> BlockSurface | None:
    """One surface from block surfaces, shared edge keys made one vertex, keys kept (sorted):
    a surface that ``join`` can weld again to its neighbours. None if no block has a face.

    Its normals are the blocks' own (None unless every block computed them)."""
    blocks = [b for b in blocks if b is not None and len(b.faces)]
    if not blocks:
        return None
    keys = np.concatenate([b.keys for b in blocks])
    offsets = np.cumsum([0] + [len(b.keys) for b in blocks[:-1]])
    faces = np.concatenate([b.faces + o for b, o in zip(blocks, offsets)])
    unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    positions = np.concatenate([b.positions for b in blocks])[first]
    normals = None
    if all(b.normals is not None for b in blocks):
        normals = np.concatenate([b.normals for b in blocks])[first]
    return BlockSurface(keys=unique, positions=positions, faces=faces[keep], normals=normals)


def weld(blocks: list[BlockSurface]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One indexed mesh from block surfaces: shared edge keys become one vertex.

    Returns vertices, faces and the blocks' normals (None unless every block computed them).
    """
    surface = weld_keyed(blocks)
    if surface is None:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None
    return surface.positions, surface.faces, surface.normals


def on_faces(keys: np.ndarray, low: np.ndarray, high: np.ndarray, grid: Grid) -> np.ndarray:
    """Which edge keys lie on a face of the sample box [low, high] (padded indices): the only
    vertices that a neighbouring box can share. Cell-interior vertices never do."""
    nx, ny, nz = grid.padded_shape
    g = np.stack([keys // (ny * nz) % nx, keys // nz % ny, keys % nz], axis=1)
    edge = keys < 3 * nx * ny * nz
    return edge & np.any((g == low) | (g == high), axis=1)


def join(parts: list[tuple[BlockSurface, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One indexed mesh from welded parts (``weld_keyed``) and, per part, which vertices lie on
    its boundary (``on_faces``): only those can repeat in another part, so only they are
    matched, and the rest of the work is one gather of the faces."""
    parts = [(s, seam) for s, seam in parts if s is not None]
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None
    keys = np.concatenate([s.keys for s, _ in parts])
    seam = np.flatnonzero(np.concatenate([m for _, m in parts]))
    ids = np.arange(len(keys))
    owner = ids.copy()
    _, first, inverse = np.unique(keys[seam], return_index=True, return_inverse=True)
    owner[seam] = seam[first][inverse.reshape(-1)]  # each seam vertex → its first occurrence
    kept = owner == ids
    index = (np.cumsum(kept) - 1)[owner]
    offsets = np.cumsum([0] + [len(s.keys) for s, _ in parts[:-1]])
    faces = index[np.concatenate([s.faces + o for (s, _), o in zip(parts, offsets)])]
    positions = np.concatenate([s.positions for s, _ in parts])[kept]
    normals = None
    if all(s.normals is not None for s, _ in parts):
        normals = np.concatenate([s.normals for s, _ in parts])[kept]
    return positions, faces, normals
