"""Compiled ``extract_blocks`` plumbing (``sdf.jit``): crossing cells, slots, vertex placement.

The numpy code of ``sdf.mesh.extract`` is the reference; these kernels give its arrays bit for
bit. Vertex slots (4 × flat sample index + axis) are numbered by rank in a bitmap of the slot
space (one bit a slot, a running count a word) instead of the reference's dense arrays of
flat.size × 4 entries, so a block costs memory and time in proportion to its vertices.
"""

from __future__ import annotations

import numpy as np

from sdf.jit import kernel
from sdf.mesh import cubes, cubes_kernels

CORNERS = cubes.CORNERS.astype(np.int64)
SLOT_LOW = cubes.EDGE_LOW_OF.astype(np.int64)  # per edge id: the corner of its lower sample
SLOT_AXIS = cubes.EDGE_AXIS_OF.astype(np.int64)
M1 = np.uint64(0x5555555555555555)
M2 = np.uint64(0x3333333333333333)
M4 = np.uint64(0x0F0F0F0F0F0F0F0F)
H01 = np.uint64(0x0101010101010101)


@kernel
def _popcount(x):
    x = x - ((x >> np.uint64(1)) & M1)
    x = (x & M2) + ((x >> np.uint64(2)) & M2)
    x = (x + (x >> np.uint64(4))) & M4
    return np.int64((x * H01) >> np.uint64(56))


@kernel
def crossing_cells(flat, blocks, m0, m1, m2):
    """Flat corner-0 sample and case index of every crossing cell of ``blocks`` C-ordered blocks
    of m0 × m1 × m2 samples, in (block, i, j, k) order, and each corner's flat offset."""
    s0, s1 = m1 * m2, m2
    size = m0 * s0
    step = np.empty(8, dtype=np.int64)
    for c in range(8):
        step[c] = CORNERS[c, 0] * s0 + CORNERS[c, 1] * s1 + CORNERS[c, 2]
    base = np.empty(blocks * (m0 - 1) * (m1 - 1) * (m2 - 1), dtype=np.int64)
    index = np.empty(len(base), dtype=np.uint8)
    if m2 <= 6:  # rows as bit masks, cell codes by table (the sparse mesher's leaves)
        return _small_crossing_cells(flat, blocks, m0, m1, m2, base, index, step)
    above = np.empty(size, dtype=np.int64)
    n = 0
    for b in range(blocks):
        first = b * size
        for s in range(size):
            above[s] = flat[first + s] > 0
        for i in range(m0 - 1):
            for j in range(m1 - 1):
                row = i * s0 + j * s1
                for s in range(row, row + m2 - 1):
                    code = (above[s + step[0]] | above[s + step[1]] << 1 | above[s + step[2]] << 2
                            | above[s + step[3]] << 3 | above[s + step[4]] << 4
                            | above[s + step[5]] << 5 | above[s + step[6]] << 6
                            | above[s + step[7]] << 7)
                    if code != 0 and code != 255:
                        base[n] = first + s
                        index[n] = code
                        n += 1
    return base[:n], index[:n], step


@kernel
def _small_crossing_cells(flat, blocks, m0, m1, m2, base, index, step):
    """``crossing_cells`` for rows of at most 6 samples: each row of samples along z as a bit
    mask, and per pair of rows (y, y + 1) a table entry holding the low four bits of all its
    cells' codes, cell k in byte k (as ``cubes._row_pair_table``)."""
    s0, s1 = m1 * m2, m2
    size = m0 * s0
    mask = np.uint64(255)
    pair = np.zeros(1 << (2 * m2), dtype=np.uint64)
    for near in range(1 << m2):
        for far in range(1 << m2):
            code = 0
            for k in range(m2 - 1):
                c = ((near >> k) & 1) | ((near >> (k + 1)) & 1) << 1
                c |= ((far >> (k + 1)) & 1) << 2 | ((far >> k) & 1) << 3
                code |= c << (8 * k)
            pair[(near << m2) | far] = np.uint64(code)
    full = np.uint64(0)
    for k in range(m2 - 1):
        full |= mask << np.uint64(8 * k)
    rows = np.empty(m0 * m1, dtype=np.int64)
    n = 0
    for b in range(blocks):
        first = b * size
        for r in range(m0 * m1):
            bits = 0
            for k in range(m2):
                if flat[first + r * m2 + k] > 0:
                    bits |= 1 << k
            rows[r] = bits
        for i in range(m0 - 1):
            for j in range(m1 - 1):
                low = pair[(rows[i * m1 + j] << m2) | rows[i * m1 + j + 1]]
                high = pair[(rows[(i + 1) * m1 + j] << m2) | rows[(i + 1) * m1 + j + 1]]
                cube = low | (high << np.uint64(4))
                if cube == 0 or cube == full:
                    continue
                row = first + i * s0 + j * s1
                for k in range(m2 - 1):
                    code = (cube >> np.uint64(8 * k)) & mask
                    if code != 0 and code != mask:
                        base[n] = row + k
                        index[n] = code
                        n += 1
    return base[:n], index[:n], step


@kernel
def _bitmap(slots, nslots):
    """The set of ``slots`` (any shape, flattened) as bits, and the count of set bits before
    each word."""
    words = np.zeros((nslots + 63) >> 6, dtype=np.uint64)
    for s in slots.reshape(-1):
        words[s >> 6] |= np.uint64(1) << np.uint64(s & 63)
    before = np.empty(len(words) + 1, dtype=np.int64)
    before[0] = 0
    for w in range(len(words)):
        before[w + 1] = before[w] + _popcount(words[w])
    return words, before


@kernel
def _rank(words, before, s):
    below = words[s >> 6] & ((np.uint64(1) << np.uint64(s & 63)) - np.uint64(1))
    return before[s >> 6] + _popcount(below)


@kernel
def _members(words, before):
    """The set bits' slots, ascending."""
    out = np.empty(before[len(words)], dtype=np.int64)
    n = 0
    for w in range(len(words)):
        x = words[w]
        while x:
            low = x & (~x + np.uint64(1))
            out[n] = (w << 6) + _popcount(low - np.uint64(1))
            n += 1
            x ^= low
    return out


@kernel
def number(slots, nslots):
    """``used`` (the distinct slots, ascending) and each slot's rank in it, as int32."""
    words, before = _bitmap(slots, nslots)
    ranks = np.empty(slots.shape, dtype=np.int32)
    flat_in, flat_out = slots.reshape(-1), ranks.reshape(-1)
    for t in range(len(flat_in)):
        flat_out[t] = _rank(words, before, flat_in[t])
    return _members(words, before), ranks


@kernel
def face_slots(base, bucket, row, index, step):
    """Each triangle's three vertex slots, in ``cubes.triangulate``'s order and winding."""
    cells, first = cubes_kernels.order(bucket)
    slots = np.empty((first[len(cells)], 3), dtype=np.int64)
    slot_step = np.empty(13, dtype=np.int64)
    for e in range(13):
        slot_step[e] = step[SLOT_LOW[e]] * 4 + SLOT_AXIS[e]
    for i in range(len(cells)):
        start, ntri = cubes_kernels.rows_of(bucket, row, index, cells[i])
        base4 = base[cells[i]] * 4
        for t in range(ntri):
            for e in range(3):
                slots[first[i] + t, e] = base4 + slot_step[cubes_kernels.PACKED[start + 3 * t + 2 - e]]
    return slots


@kernel
def renumber(chosen, faces, nslots):
    """The canonical vertices: distinct ``chosen`` slots ascending, and ``faces`` (ranks into
    the old vertices) as ranks into them."""
    used, ranks = number(chosen, nslots)
    out = np.empty(faces.shape, dtype=np.int32)
    for t in range(faces.shape[0]):
        for e in range(3):
            out[t, e] = ranks[faces[t, e]]
    return used, out


@kernel(error_model="numpy")
def place(used, flat, origins, ax0, ax1, ax2, m0, m1, m2, step, shape):
    """Keys, float64 positions (edge vertices interpolated, centres at their cell's corner),
    padded sample indices and blocks of the vertices at slots ``used`` (ascending: the block
    is tracked, not divided out; small blocks decode a sample by table), and which are centres."""
    s0, s1 = m1 * m2, m2
    size = m0 * s0
    strides = np.array([s0, s1, 1], dtype=np.int64)
    count = len(used)
    keys = np.empty(count, dtype=np.int64)
    positions = np.empty((count, 3), dtype=np.float64)
    g = np.empty((count, 3), dtype=np.int64)
    blk = np.empty(count, dtype=np.int64)
    centres = np.empty(count, dtype=np.int64)
    table = size <= 4096
    local = np.empty((size if table else 0, 3), dtype=np.int64)
    if table:
        for rest in range(size):
            local[rest, 0], local[rest, 1], local[rest, 2] = rest // s0, (rest % s0) // s1, rest % s1
    nc = 0
    b, start = 0, 0
    for v in range(count):
        sample, axis = used[v] >> 2, used[v] & 3
        while sample >= start + size:
            b += 1
            start += size
        rest = sample - start
        if table:
            i, j, k = local[rest, 0], local[rest, 1], local[rest, 2]
        else:
            i = rest // s0
            j = (rest - i * s0) // s1
            k = rest - i * s0 - j * s1
        g0, g1, g2 = origins[b, 0] + i, origins[b, 1] + j, origins[b, 2] + k
        g[v, 0], g[v, 1], g[v, 2], blk[v] = g0, g1, g2, b
        positions[v, 0], positions[v, 1], positions[v, 2] = ax0[g0], ax1[g1], ax2[g2]
        keys[v] = ((axis * shape[0] + g0) * shape[1] + g1) * shape[2] + g2
        if axis < 3:
            v0 = np.float64(flat[sample])
            v1 = np.float64(flat[sample + strides[axis]])
            positions[v, axis] += v0 / (v0 - v1) * step
        else:
            centres[nc] = v
            nc += 1
    return keys, positions, g, blk, centres[:nc]


@kernel
def on_faces(keys, samples, low, high, edges):
    """``extract.on_faces``: edge vertices (key < ``edges``) with a sample index on the box."""
    out = np.zeros(len(keys), dtype=np.bool_)
    for v in range(len(keys)):
        if keys[v] < edges:
            for a in range(3):
                if samples[v, a] == low[a] or samples[v, a] == high[a]:
                    out[v] = True
                    break
    return out


@kernel
def fill_part(index, kept, lo, faces, positions, normals, with_normals, faces_out, positions_out,
              normals_out, row, first):
    """One part of ``join``: its faces renumbered through ``index`` into rows ``row`` … of
    ``faces_out``, its kept vertices (and normals) from row ``first`` on."""
    for t in range(faces.shape[0]):
        for e in range(3):
            faces_out[row + t, e] = index[lo + faces[t, e]]
    v = first
    for p in range(positions.shape[0]):
        if kept[lo + p]:
            for a in range(3):
                positions_out[v, a] = positions[p, a]
            if with_normals:
                for a in range(3):
                    normals_out[v, a] = normals[p, a]
            v += 1
