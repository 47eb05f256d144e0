"""Compiled Lewiner triangulation (``sdf.jit``): ``cubes.triangulate``'s triangles in its order.

``cubes.triangulate`` (the reference) groups cells by case and, within a case, by the branch of
its tests, one ``add`` per (table, row) in a fixed order; within a branch, cells keep their
order. Here every cell gets its branch (a global ``bucket``) and table row from the same tests in
the same double arithmetic, and a stable counting sort by bucket emits the triangles in exactly
that order. The branch lists below mirror the ``add`` calls of ``cubes``; the tests check the
two to the last triangle.
"""

from __future__ import annotations

import numpy as np

from sdf.jit import kernel
from sdf.mesh import cubes

T = cubes.T
# Per case, its branches in the order cubes.triangulate adds them: the table each one reads.
BRANCHES = {
    3: ["TILING3_2", "TILING3_1"],
    4: ["TILING4_1", "TILING4_2"],
    6: ["TILING6_2", "TILING6_1_1", "TILING6_1_2"],
    7: ["TILING7_1"] + ["TILING7_2"] * 3 + ["TILING7_3"] * 3 + ["TILING7_4_2", "TILING7_4_1"],
    10: ["TILING10_1_1_", "TILING10_2", "TILING10_2_", "TILING10_1_1", "TILING10_1_2"],
    12: ["TILING12_1_1_", "TILING12_2", "TILING12_2_", "TILING12_1_1", "TILING12_1_2"],
    13: ["TILING13_1", "TILING13_2", "TILING13_3", "TILING13_4", "TILING13_3_", "TILING13_2_",
         "TILING13_1_", "TILING13_5_1", "TILING13_5_2"],
}


def _pack():
    """One int16 array of every branch's table, and per bucket: start, config stride, row
    stride and triangles per row (cases 1–14 in order, their branches in order)."""
    parts, start, cfg_stride, row_stride, ntri, first = [], [], [], [], [], np.zeros(16, np.int64)
    offset = 0
    for case in range(1, 15):
        first[case] = len(start)
        for name in BRANCHES.get(case, [f"TILING{case}"]):
            table = T[name]
            parts.append(table.reshape(-1))
            start.append(offset)
            cfg_stride.append(table[0].size)
            row_stride.append(table.shape[2] if table.ndim == 3 else 0)
            ntri.append(table.shape[-1] // 3)
            offset += table.size
    first[15] = len(start)
    as64 = lambda x: np.asarray(x, dtype=np.int64)
    return np.concatenate(parts), as64(start), as64(cfg_stride), as64(row_stride), as64(ntri), first


PACKED, B_START, B_CFG, B_ROW, B_NTRI, FIRST = _pack()
BRANCHES_OF = np.diff(FIRST)  # per case (0–14): how many branches (1: no test to run)
CASE_OF = cubes.CASE_OF.astype(np.int64)
CONFIG_OF = cubes.CONFIG_OF.astype(np.int64)
FACE_CORNERS = cubes.FACE_CORNERS.astype(np.int64)
INTERNAL_EDGE = cubes.INTERNAL_EDGE.astype(np.int64)
VERDICT = cubes.VERDICT.astype(np.int64)
EPS = cubes.EPS
TEST3, TEST4, TEST6, TEST7 = (T[f"TEST{c}"].astype(np.int64) for c in (3, 4, 6, 7))
TEST10, TEST12, TEST13 = (T[f"TEST{c}"].astype(np.int64) for c in (10, 12, 13))
SUBCONFIG13 = T["SUBCONFIG13"].astype(np.int64)
TILING13_5_1 = T["TILING13_5_1"].astype(np.int64)
SUB13_FIRST = np.array([0, 1, 7, 19, 27, 39, 45], dtype=np.int64)  # cubes.SUB13's ranges
SUB13_STOP = np.array([1, 7, 19, 23, 39, 45, 46], dtype=np.int64)


@kernel
def _face(v, cell, face):
    """cubes._face_test for one cell (v: the cells' corners, as every helper here takes them:
    no per-cell array views, whose reference counts would cost more than the tests)."""
    f = abs(face)
    a, b = v[cell, FACE_CORNERS[f, 0]], v[cell, FACE_CORNERS[f, 1]]
    c, d = v[cell, FACE_CORNERS[f, 2]], v[cell, FACE_CORNERS[f, 3]]
    ac_bd = a * c - b * d
    if ac_bd > -EPS and ac_bd < EPS:
        return face >= 0
    return face * a * ac_bd >= 0


@kernel(error_model="numpy")
def _internal(v, cell, s, edge):
    """cubes._internal_test for one cell (edge −1: cases 4 and 10)."""
    outside = False
    if edge < 0:
        v0, v1, v2, v3 = v[cell, 0], v[cell, 1], v[cell, 2], v[cell, 3]
        v4, v5, v6, v7 = v[cell, 4], v[cell, 5], v[cell, 6], v[cell, 7]
        a = (v4 - v0) * (v6 - v2) - (v7 - v3) * (v5 - v1)
        b = v2 * (v4 - v0) + v0 * (v6 - v2) - v1 * (v7 - v3) - v3 * (v5 - v1)
        t = -b / (2 * a + EPS)
        outside = (t < 0) or (t > 1)
        at = v0 + (v4 - v0) * t
        bt = v3 + (v7 - v3) * t
        ct = v2 + (v6 - v2) * t
        dt = v1 + (v5 - v1) * t
    else:
        e = INTERNAL_EDGE[edge]
        vp = v[cell, e[0]]
        t = vp / (vp - v[cell, e[1]] + EPS)
        at = 0.0
        bt = v[cell, e[2]] + (v[cell, e[3]] - v[cell, e[2]]) * t
        ct = v[cell, e[4]] + (v[cell, e[5]] - v[cell, e[4]]) * t
        dt = v[cell, e[6]] + (v[cell, e[7]] - v[cell, e[6]]) * t
    pattern = (at >= 0) * 1 + (bt >= 0) * 2 + (ct >= 0) * 4 + (dt >= 0) * 8
    verdict = VERDICT[pattern]
    saddle = at * ct - bt * dt
    if pattern == 5:
        verdict = 1 if saddle < EPS else -1
    elif pattern == 10:
        verdict = 1 if saddle >= EPS else -1
    if outside:
        verdict = 1
    if verdict > 0:
        return s > 0
    return verdict < 0 and s < 0


@kernel
def _branch(v, cell, case, cfg):
    """(branch within the case, table row) of one cell; branch −1: no triangles."""
    if case == 3:
        return (0 if _face(v, cell, TEST3[cfg]) else 1), 0
    if case == 4:
        return (0 if _internal(v, cell, TEST4[cfg], -1) else 1), 0
    if case == 6:
        if _face(v, cell, TEST6[cfg, 0]):
            return 0, 0
        return (1 if _internal(v, cell, TEST6[cfg, 1], TEST6[cfg, 2]) else 2), 0
    if case == 7:
        sub = 0
        for k in range(3):
            if _face(v, cell, TEST7[cfg, k]):
                sub += 1 << k
        if sub == 0:
            return 0, 0
        if sub == 1 or sub == 2 or sub == 4:
            row = 0 if sub == 1 else (1 if sub == 2 else 2)
            return 1 + row, row
        if sub == 3 or sub == 5 or sub == 6:
            row = 0 if sub == 3 else (1 if sub == 5 else 2)
            return 4 + row, row
        return (7 if _internal(v, cell, TEST7[cfg, 3], TEST7[cfg, 4]) else 8), 0
    if case == 10 or case == 12:
        test = TEST10[cfg] if case == 10 else TEST12[cfg]
        f0, f1 = _face(v, cell, test[0]), _face(v, cell, test[1])
        if f0 and f1:
            return 0, 0
        if f0:
            return 1, 0
        if f1:
            return 2, 0
        edge = -1 if case == 10 else test[3]
        return (3 if _internal(v, cell, test[2], edge) else 4), 0
    if case == 13:
        faces = 0
        for k in range(6):
            if _face(v, cell, TEST13[cfg, k]):
                faces += 1 << k
        sub = SUBCONFIG13[faces]
        for r in range(7):
            if sub >= SUB13_FIRST[r] and sub < SUB13_STOP[r]:
                return r, sub - SUB13_FIRST[r]
        if sub >= 23 and sub < 27:
            row = sub - 23
            edge = TILING13_5_1[cfg, row, 0]
            return (7 if _internal(v, cell, TEST13[cfg, 6], edge) else 8), row
        return -1, 0
    return 0, 0


@kernel
def classify(flat, base, index, step):
    """Each cell's bucket (−1: none) and table row. Cell c's corner k is ``flat[base[c] +
    step[k]]``; the tests see it rounded to float32, in double, as scikit-image does."""
    count = len(index)
    bucket = np.empty(count, dtype=np.int64)
    row = np.zeros(count, dtype=np.int64)
    v = np.empty((1, 8), dtype=np.float64)
    for c in range(count):
        case = CASE_OF[index[c]]
        if case < 1 or case > 14:
            bucket[c] = -1
            continue
        branch, r = 0, 0
        if BRANCHES_OF[case] > 1:
            for k in range(8):
                v[0, k] = np.float64(np.float32(flat[base[c] + step[k]]))
            branch, r = _branch(v, 0, case, CONFIG_OF[index[c]])
        bucket[c] = -1 if branch < 0 else FIRST[case] + branch
        row[c] = r
    return bucket, row


@kernel
def order(bucket):
    """The cells sorted stably by bucket (those without triangles left out), and each one's
    first triangle."""
    nb = len(B_START)
    sizes = np.zeros(nb + 1, dtype=np.int64)
    for c in range(len(bucket)):
        if bucket[c] >= 0:
            sizes[bucket[c] + 1] += 1
    for b in range(nb):
        sizes[b + 1] += sizes[b]
    cells = np.empty(sizes[nb], dtype=np.int64)
    for c in range(len(bucket)):
        b = bucket[c]
        if b >= 0:
            cells[sizes[b]] = c
            sizes[b] += 1
    first = np.empty(len(cells) + 1, dtype=np.int64)
    first[0] = 0
    for i in range(len(cells)):
        first[i + 1] = first[i] + B_NTRI[bucket[cells[i]]]
    return cells, first


@kernel
def rows_of(bucket, row, index, cell):
    """Where cell's triangles start in PACKED, and how many it has."""
    b = bucket[cell]
    return B_START[b] + CONFIG_OF[index[cell]] * B_CFG[b] + row[cell] * B_ROW[b], B_NTRI[b]


@kernel
def emit(bucket, row, index):
    """cubes.triangulate's (cell of each triangle, its three edges wound as there)."""
    cells, first = order(bucket)
    total = first[len(cells)]
    cell_of = np.empty(total, dtype=np.int64)
    edges = np.empty((total, 3), dtype=np.int16)
    for i in range(len(cells)):
        start, ntri = rows_of(bucket, row, index, cells[i])
        for t in range(ntri):
            out = first[i] + t
            cell_of[out] = cells[i]
            for e in range(3):  # cubes.triangulate reverses each row's winding
                edges[out, e] = PACKED[start + 3 * t + 2 - e]
    return cell_of, edges


def triangulate(corners: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cubes.triangulate`` compiled: the same cells and edges (contiguous) in the same order."""
    corners, index = np.ascontiguousarray(corners), np.ascontiguousarray(index)
    base = np.arange(0, corners.size, 8, dtype=np.int64)
    bucket, row = classify(corners.reshape(-1), base, index, np.arange(8, dtype=np.int64))
    return emit(bucket, row, index)
