"""Marching cubes on batches of sample blocks of the padded grid, welded by exact edge keys.

The triangles come from ``sdf.mesh.cubes`` (Lewiner's cases as scikit-image computes them). A
vertex's position is computed in float64 from the two samples of its grid edge, and the edge's
global index is the weld key, so blocks of any size give bit-identical vertices and need no
epsilon to weld (sdf/bench/MEASUREMENTS.md: Seams).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdf.jit import ENABLED
from sdf.mesh import cubes, cubes_kernels
from sdf.mesh import extract_kernels as kernels
from sdf.mesh.grid import Grid

ZERO_BAND = 1e-3  # samples with |f| below ZERO_BAND · step are moved outside (exact-zero pitfall)


@dataclass
class BlockSurface:
    keys: np.ndarray  # (V,) int64 global edge keys
    positions: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) integer indices into this block's vertices
    normals: np.ndarray | None = None  # (V, 3) when the block computed them
    samples: np.ndarray | None = None  # (V, 3) padded index of each vertex's edge (or cell)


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


def _strides(shape) -> np.ndarray:
    """Flat-index step of one sample along each axis of a C-ordered array of ``shape``."""
    return np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)


def extract_blocks(values: np.ndarray, origins: np.ndarray, grid: Grid, axes: list[np.ndarray],
                   canonical=None) -> tuple[BlockSurface | None, np.ndarray | None]:
    """Surface of a batch of equal sample blocks (B, m0, m1, m2) whose first samples have the
    padded indices ``origins`` (B, 3), and the block of each vertex.

    A sample past the padded grid must hold a positive value (the pad value), so that no cell
    past the grid crosses. The triangles are Lewiner's (``sdf.mesh.cubes``: scikit-image's
    tables and tests); a vertex on a grid edge is placed in float64 from the edge's two samples
    and keyed by the edge, so any blocking of the grid gives bit-identical vertices and needs no
    epsilon to weld (sdf/bench/MEASUREMENTS.md: Seams). A cell-centre vertex is keyed by its cell.
    Vertices are shared within a block. Blocks that overlap (share face samples) may pass
    ``canonical``: a function from vertex slots (4 × flat sample index + axis, 3 for a centre)
    to the slot of the same vertex in the one block that should hold it; the batch's vertices
    are then unique. Otherwise ``weld_keyed`` merges the copies of different blocks."""
    if ENABLED:
        return _extract_compiled(values, origins, grid, axes, canonical)
    return _extract_numpy(values, origins, grid, axes, canonical)


def _extract_compiled(values, origins, grid, axes, canonical):
    """``_extract_numpy``'s surface from the kernels of ``sdf.mesh.extract_kernels``."""
    b, *shape = values.shape
    flat = values.reshape(-1)
    base, index, step = kernels.crossing_cells(flat, b, *shape)
    if not len(base):
        return None, None
    bucket, row = cubes_kernels.classify(flat, base, index, step)
    slots = kernels.face_slots(base, bucket, row, index, step)
    used, faces = kernels.number(slots, flat.size * 4)
    if canonical is not None:
        used, faces = kernels.renumber(canonical(used), faces, flat.size * 4)
    keys, positions, g, blk, centre = kernels.place(
        used, flat, np.asarray(origins, dtype=np.int64), *axes, *shape, grid.step,
        np.asarray(grid.padded_shape, dtype=np.int64))
    if len(centre):
        sample = used[centre] >> 2
        positions[centre] += cubes.centre_offsets(flat[sample[:, None] + step[None, :]]) * grid.step
    return BlockSurface(keys=keys, positions=positions, faces=faces, samples=g), blk


def _extract_numpy(values, origins, grid, axes, canonical):
    """The reference of ``extract_blocks`` (run where ``not sdf.jit.ENABLED``)."""
    b, *shape = values.shape
    flat = values.reshape(-1)
    block_size = int(np.prod(shape))
    strides = _strides(shape)
    corner_step = cubes.CORNERS @ strides
    index = cubes.cube_indices(values)
    crossing = np.flatnonzero((index != 0) & (index != 255))
    if not len(crossing):
        return None, None
    blk, i, j, k = np.unravel_index(crossing, index.shape)
    base = blk * block_size + i * strides[0] + j * strides[1] + k  # each cell's corner-0 sample
    corners = flat[base[:, None] + corner_step[None, :]]
    cell_of, edges = cubes.triangulate(corners, index.reshape(-1)[crossing])
    # a vertex's slot: 4 × its lower sample + its edge's axis (3 for a cell centre)
    slot_step = corner_step[cubes.EDGE_LOW_OF] * 4 + cubes.EDGE_AXIS_OF
    slots = (base * 4)[cell_of][:, None] + slot_step[edges]
    present = np.zeros(flat.size * 4, dtype=bool)
    present[slots] = True
    used = np.flatnonzero(present)
    number = np.empty(flat.size * 4, dtype=np.int32)  # only the used entries are ever read
    number[used] = np.arange(len(used), dtype=np.int32)
    faces = number[slots]
    if canonical is not None:
        chosen = canonical(used)
        present[:] = False
        present[chosen] = True
        used = np.flatnonzero(present)
        number[used] = np.arange(len(used), dtype=np.int32)
        faces = number[chosen][faces]
    sample, axis = used >> 2, used & 3
    blk, rest = np.divmod(sample, block_size)
    i, rest = np.divmod(rest, strides[0])
    j, k = np.divmod(rest, strides[1])
    g = origins[blk] + np.stack([i, j, k], axis=1)
    positions = np.stack([axes[a][g[:, a]] for a in range(3)], axis=1)
    nx, ny, nz = grid.padded_shape
    keys = ((axis * nx + g[:, 0]) * ny + g[:, 1]) * nz + g[:, 2]  # axis 3: 3·N + cell index
    edge = np.flatnonzero(axis < 3)
    v0 = flat[sample[edge]].astype(np.float64)
    v1 = flat[sample[edge] + strides[axis[edge]]].astype(np.float64)
    positions[edge, axis[edge]] += v0 / (v0 - v1) * grid.step
    centre = np.flatnonzero(axis == 3)
    if len(centre):
        offsets = cubes.centre_offsets(flat[sample[centre][:, None] + corner_step[None, :]])
        positions[centre] += offsets * grid.step
    return BlockSurface(keys=keys, positions=positions, faces=faces, samples=g), blk


def weld_keyed(blocks: list[BlockSurface]) -> BlockSurface | None:
    """One surface from block surfaces, shared edge keys made one vertex, keys kept (sorted).
    None if no block has a face. Its normals are the blocks' own (None unless every block
    computed them)."""
    blocks = [b for b in blocks if b is not None and len(b.faces)]
    if not blocks:
        return None
    offsets = np.cumsum([0] + [len(b.keys) for b in blocks[:-1]])
    keys = np.concatenate([b.keys for b in blocks])
    unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[np.concatenate([b.faces + o for b, o in zip(blocks, offsets)])]
    normals = None
    if all(b.normals is not None for b in blocks):
        normals = np.concatenate([b.normals for b in blocks])[first]
    positions = np.concatenate([b.positions for b in blocks])[first]
    return BlockSurface(keys=unique, positions=positions, faces=faces, normals=normals)


def weld(blocks: list[BlockSurface]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One indexed mesh from block surfaces: shared edge keys become one vertex.

    Returns vertices, faces and the blocks' normals (None unless every block computed them).
    """
    surface = weld_keyed(blocks)
    if surface is None:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None
    return surface.positions, surface.faces, surface.normals


def on_faces(surface: BlockSurface, low: np.ndarray, high: np.ndarray, grid: Grid) -> np.ndarray:
    """Which vertices of ``surface`` (from ``extract_blocks``) lie on a face of the sample box
    [low, high] (padded indices): the only ones that a neighbouring box can share.
    Cell-centre vertices never do."""
    if ENABLED:
        return kernels.on_faces(surface.keys, surface.samples, np.asarray(low, dtype=np.int64),
                                np.asarray(high, dtype=np.int64), 3 * int(np.prod(grid.padded_shape)))
    edge = surface.keys < 3 * int(np.prod(grid.padded_shape))
    return edge & np.any((surface.samples == low) | (surface.samples == high), axis=1)


def join(parts: list[tuple[BlockSurface, np.ndarray]],
         map_parts=map) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One indexed mesh from welded parts (``extract_blocks`` with canonical slots) and, per
    part, which vertices lie on its boundary (``on_faces``): only those can repeat in another
    part, so only they are matched. The rest is one gather per part, written straight into the
    output arrays; ``map_parts`` (a thread pool's ``map``) may run those concurrently."""
    parts = [(s, seam) for s, seam in parts if s is not None]
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), None
    offsets = np.cumsum([0] + [len(s.keys) for s, _ in parts])
    keys = np.concatenate([s.keys for s, _ in parts])
    seam = np.flatnonzero(np.concatenate([m for _, m in parts]))
    ids = np.arange(len(keys))
    owner = ids.copy()
    _, first, inverse = np.unique(keys[seam], return_index=True, return_inverse=True)
    owner[seam] = seam[first][inverse.reshape(-1)]  # each seam vertex → its first occurrence
    kept = owner == ids
    index = (np.cumsum(kept) - 1)[owner]
    rows = np.cumsum([0] + [len(s.faces) for s, _ in parts])
    vertices = np.concatenate([[0], np.cumsum([np.count_nonzero(kept[lo:hi])
                                               for lo, hi in zip(offsets[:-1], offsets[1:])])])
    with_normals = all(s.normals is not None for s, _ in parts)
    positions = np.empty((vertices[-1], 3))
    normals = np.empty((vertices[-1], 3)) if with_normals else None
    faces = np.empty((rows[-1], 3), dtype=np.int64)

    def fill(i: int) -> None:
        s, lo, hi, v = parts[i][0], offsets[i], offsets[i + 1], slice(vertices[i], vertices[i + 1])
        if ENABLED:
            vertex = np.ascontiguousarray(s.positions)
            normal = np.ascontiguousarray(s.normals, dtype=np.float64) if with_normals else vertex
            kernels.fill_part(index, kept, lo, np.ascontiguousarray(s.faces), vertex, normal, with_normals,
                              faces, positions, normals if with_normals else positions, rows[i], vertices[i])
            return
        np.take(index[lo:hi], s.faces, out=faces[rows[i] : rows[i + 1]])
        np.compress(kept[lo:hi], s.positions, axis=0, out=positions[v])
        if with_normals:
            np.compress(kept[lo:hi], s.normals, axis=0, out=normals[v])

    list(map_parts(fill, range(len(parts))))
    return positions, faces, normals
