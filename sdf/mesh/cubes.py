"""Lewiner's marching cubes, vectorized over any set of cells: the triangles scikit-image makes.

scikit-image (the reference extractor) walks every cell of a volume in Cython, about 0.8 µs per
crossing cell, and it cannot take a list of scattered cells. This module applies the same case
tables (Lewiner et al. 2003, as scikit-image ships them in a private module, vendored here as
sdf.mesh.lewiner_tables so that nothing private of scikit-image is imported) and the same face
and interior tests, in the same double arithmetic on the same float32-rounded corner values, to
whole arrays of cells at once. tests/test_cubes.py checks that it gives scikit-image's triangles,
edge for edge and with the same winding, on noise volumes that reach every case and subcase, and
that the vendored tables still equal scikit-image's.

Cells are described by their eight corner values in Lewiner's order; ``CORNERS`` gives each
corner's offset on our (x, y, z) axes, ``EDGE_LOW`` and ``EDGE_AXIS`` each edge's lower corner
and axis. Edge 12 is Lewiner's cell-centre vertex, used by some ambiguous subcases. At 256³ this
triangulates 0.26 M crossing cells of the sphere in 14 ms (scikit-image: 0.2 s for the same
cells in 64³ regions).
"""

from __future__ import annotations

import numpy as np

from sdf.jit import ENABLED
from sdf.mesh.lewiner_tables import TABLES

# Corner offsets on our axes. scikit-image indexes a volume [z, y, x] with x the last axis, so its
# x is our third axis: v1 is one step along our z, v3 one along y, v4 one along x.
CORNERS = np.array([(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0),
                    (1, 0, 0), (1, 0, 1), (1, 1, 1), (1, 1, 0)])
# Edge e joins corners EDGE_CORNERS[e]; its axis and its lower corner's offset follow from them.
EDGE_CORNERS = np.array([(0, 1), (1, 2), (3, 2), (0, 3), (4, 5), (5, 6), (7, 6), (4, 7),
                         (0, 4), (1, 5), (2, 6), (3, 7)])
EDGE_AXIS = np.argmax(CORNERS[EDGE_CORNERS[:, 1]] != CORNERS[EDGE_CORNERS[:, 0]], axis=1)
EDGE_LOW = np.minimum(CORNERS[EDGE_CORNERS[:, 0]], CORNERS[EDGE_CORNERS[:, 1]])
CENTRE = 12  # the edge id of the cell-centre vertex
# Per edge id 0–12: the corner at the edge's lower end (0 for the centre) and its axis (3 for
# the centre), so that (cell, edge) → (sample, axis) is two table look-ups.
EDGE_LOW_OF = np.array([int(np.flatnonzero((CORNERS == low).all(axis=1))[0]) for low in EDGE_LOW] + [0])
EDGE_AXIS_OF = np.append(EDGE_AXIS, 3)

EPS = float(np.spacing(1.0))  # scikit-image's FLT_EPSILON (a double epsilon despite the name)
T = {name: table.astype(np.int16) for name, table in TABLES.items()}  # 16 bits: radix sorts
BITS = 1 << np.arange(8)
CASE_OF, CONFIG_OF = (np.ascontiguousarray(column) for column in T["CASES"].T)  # by cube index

# Corners A, B, C, D of each cube face (1-6) for the face test.
FACE_CORNERS = np.array([(0, 0, 0, 0), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0),
                         (0, 3, 2, 1), (4, 7, 6, 5)])
# Interior test along a reference edge: t = v[p] / (v[p] − v[q]); B, C, D interpolate these
# corner pairs at t (A is zero at the edge's own crossing).
INTERNAL_EDGE = np.array([
    (0, 1, 3, 2, 7, 6, 4, 5), (1, 2, 0, 3, 4, 7, 5, 6), (2, 3, 1, 0, 5, 4, 6, 7),
    (3, 0, 2, 1, 6, 5, 7, 4), (4, 5, 7, 6, 3, 2, 0, 1), (5, 6, 4, 7, 0, 3, 1, 2),
    (6, 7, 5, 4, 1, 0, 2, 3), (7, 4, 6, 5, 2, 1, 3, 0), (0, 4, 3, 7, 2, 6, 1, 5),
    (1, 5, 0, 4, 3, 7, 2, 6), (2, 6, 1, 5, 0, 4, 3, 7), (3, 7, 2, 6, 1, 5, 0, 4)])
# The interior test's verdict for each sign pattern of At, Bt, Ct, Dt: +1 "s > 0", −1 "s < 0".
# Patterns 5 and 10 (a saddle) give "s > 0" when At·Ct − Bt·Dt is below (5) or above (10) the
# epsilon, and otherwise "s < 0", as Lewiner's C++ does (its function ends in ``return s<0``).
# scikit-image's Cython port falls off the end there and returns False; tests/test_cubes.py
# shows that this picks the wrong subcase (against the trilinear interpolant's own components),
# so these cells (about 1 in 300 of uniform noise cells) are the one place we differ from it.
VERDICT = np.array([1, 1, 1, 1, 1, 0, 1, -1, 1, 1, 0, -1, 1, -1, -1, -1])


def cube_index(corners: np.ndarray) -> np.ndarray:
    """Lewiner's 8-bit case index: bit i set where corner i is above the level (> 0)."""
    return ((corners > 0) @ BITS).astype(np.int64)


def cube_indices(values: np.ndarray) -> np.ndarray:
    """The case index of every cell of sample blocks (B, m0, m1, m2) → (B, m0−1, m1−1, m2−1),
    built axis by axis: pairs along z, then faces along y, then cubes along x. Blocks of at most
    8 samples along z (the sparse mesher's leaves) take a table of row pairs instead."""
    if values.shape[-1] <= 8:
        return _small_cube_indices(values)
    above = (values > 0).view(np.uint8)
    low, high = above[..., :-1], above[..., 1:]
    pair_near = low | (high << 1)  # corners 0, 1 (and 4, 5 shifted by 4)
    pair_far = (low << 3) | (high << 2)  # corners 3, 2 (and 7, 6)
    face = pair_near[:, :, :-1] | pair_far[:, :, 1:]
    return face[:, :-1] | (face[:, 1:] << 4)


_ROW_PAIRS: dict[int, np.ndarray] = {}


def _row_pair_table(m: int) -> np.ndarray:
    """For rows of m samples along z as bit masks (bit k: sample k above), the low four bits of
    every cell's index from a row (y) and the next one (y + 1): cell k in byte k of a word."""
    if m not in _ROW_PAIRS:
        word = np.uint32 if m <= 5 else np.uint64
        rows = np.arange(1 << m, dtype=np.uint64)
        near, far = rows[:, None], rows[None, :]
        table = np.zeros((1 << m, 1 << m), dtype=np.uint64)
        for k in range(m - 1):
            bit = lambda r, i: (r >> np.uint64(k + i)) & np.uint64(1)
            code = (bit(near, 0) | bit(near, 1) << np.uint64(1)  # corners 0, 1 from the row
                    | bit(far, 1) << np.uint64(2) | bit(far, 0) << np.uint64(3))  # 2, 3 from the next
            table |= code << np.uint64(8 * k)
        _ROW_PAIRS[m] = table.reshape(-1).astype(word)
    return _ROW_PAIRS[m]


def _small_cube_indices(values: np.ndarray) -> np.ndarray:
    m = values.shape[-1]
    above = (values > 0).reshape(-1, m).view(np.uint8)
    rows = (above @ (1 << np.arange(m)).astype(np.uint16)).reshape(values.shape[:-1])  # (B, m0, m1)
    table = _row_pair_table(m)
    face = table[(rows[:, :, :-1] << m) | rows[:, :, 1:]]  # (B, m0, m1 − 1)
    cube = face[:, :-1] | (face[:, 1:] << table.dtype.type(4))  # the next x layer: corners 4–7
    return cube.view(np.uint8).reshape(*cube.shape, table.itemsize)[..., : m - 1]


def _face_test(v: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Does the surface cross face |face| (the sign of ``face`` says which side counts)?"""
    a, b, c, d = (np.take_along_axis(v, FACE_CORNERS[np.abs(face)][:, i : i + 1], axis=1)[:, 0]
                  for i in range(4))
    ac_bd = a * c - b * d
    flat = (ac_bd > -EPS) & (ac_bd < EPS)
    return np.where(flat, face >= 0, face * a * ac_bd >= 0)


def _at(v: np.ndarray, corner: np.ndarray) -> np.ndarray:
    return np.take_along_axis(v, corner[:, None], axis=1)[:, 0]


def _internal_test(v: np.ndarray, case: int, s: np.ndarray, edge: np.ndarray | None) -> np.ndarray:
    """Lewiner's interior test: does the cell's inside (of the ambiguous pair) connect through
    the cube's interior? ``edge`` is the reference edge (cases 6, 7, 12, 13) or None (4, 10)."""
    v0, v1, v2, v3, v4, v5, v6, v7 = v.T
    if edge is None:
        a = (v4 - v0) * (v6 - v2) - (v7 - v3) * (v5 - v1)
        b = v2 * (v4 - v0) + v0 * (v6 - v2) - v1 * (v7 - v3) - v3 * (v5 - v1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -b / (2 * a + EPS)
        outside = (t < 0) | (t > 1)
        at = v0 + (v4 - v0) * t
        bt = v3 + (v7 - v3) * t
        ct = v2 + (v6 - v2) * t
        dt = v1 + (v5 - v1) * t
    else:
        p, q, b0, b1, c0, c1, d0, d1 = INTERNAL_EDGE[edge].T
        vp = _at(v, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = vp / (vp - _at(v, q) + EPS)
        outside = np.zeros(len(v), dtype=bool)
        at = np.zeros(len(v))
        bt = _at(v, b0) + (_at(v, b1) - _at(v, b0)) * t
        ct = _at(v, c0) + (_at(v, c1) - _at(v, c0)) * t
        dt = _at(v, d0) + (_at(v, d1) - _at(v, d0)) * t
    pattern = (at >= 0) * 1 + (bt >= 0) * 2 + (ct >= 0) * 4 + (dt >= 0) * 8
    verdict = VERDICT[pattern]
    saddle = at * ct - bt * dt
    verdict = np.where(pattern == 5, np.where(saddle < EPS, 1, -1), verdict)
    verdict = np.where(pattern == 10, np.where(saddle >= EPS, 1, -1), verdict)
    verdict = np.where(outside, 1, verdict)
    return np.where(verdict > 0, s > 0, (verdict < 0) & (s < 0))


class _Triangles:
    """Collects (cells, triangles) pairs: each cell's rows of a tiling table, 3 edges a row."""

    def __init__(self):
        self.cells, self.edges = [], []

    def add(self, cells: np.ndarray, rows: np.ndarray) -> None:
        if len(cells):
            count = rows.shape[1] // 3
            self.cells.append(np.repeat(cells, count))
            self.edges.append(rows.reshape(-1, 3))

    def pick(self, cells: np.ndarray, choice: np.ndarray, table: str, fallback: str,
             config: np.ndarray, sub: np.ndarray | None = None) -> None:
        """Cells where ``choice`` holds take ``table``, the others ``fallback``."""
        for mask, name in ((choice, table), (~choice, fallback)):
            rows = T[name][config[mask]] if sub is None else T[name][config[mask], sub[mask]]
            self.add(cells[mask], rows)

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.cells:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
        return np.concatenate(self.cells), np.concatenate(self.edges)


def triangulate(corners: np.ndarray, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of cells given their corner values (C, 8) in Lewiner's corner order (and their
    ``cube_index``, when the caller has it already).

    Returns, per triangle, its cell (an index into ``corners``) and its three edge ids (0–11,
    or 12 for the cell centre), wound as scikit-image winds them with its default
    ``gradient_direction`` (outward for a field negative inside). The tests run on the values
    rounded to float32, as scikit-image sees them. Where ``sdf.jit.ENABLED`` a kernel
    (``sdf.mesh.cubes_kernels``) gives the same cells and edges; ``triangulate_numpy`` is the
    reference."""
    index = cube_index(corners) if index is None else index
    if ENABLED:
        from sdf.mesh import cubes_kernels  # it imports this module's tables

        return cubes_kernels.triangulate(corners, index)
    return triangulate_numpy(corners, index)


def triangulate_numpy(corners: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``triangulate`` in numpy: the reference that defines the order of the triangles."""
    case, config = CASE_OF[index], CONFIG_OF[index]
    out = _Triangles()
    order = np.argsort(case, kind="stable")  # cells grouped by case, in order within each
    bounds = np.searchsorted(case[order], np.arange(16))
    for c in range(1, 15):
        cells = order[bounds[c] : bounds[c + 1]]
        if not len(cells):
            continue
        if c in AMBIGUOUS:
            v = corners[cells].astype(np.float32).astype(np.float64)
            AMBIGUOUS[c](out, cells, v, config[cells])
        else:
            out.add(cells, T[f"TILING{c}"][config[cells]])
    cells, edges = out.result()
    return cells, edges[:, ::-1]  # scikit-image flips the LUT's winding for 'descent'


def _case3(out, cells, v, cfg):
    out.pick(cells, _face_test(v, T["TEST3"][cfg]), "TILING3_2", "TILING3_1", cfg)


def _case4(out, cells, v, cfg):
    out.pick(cells, _internal_test(v, 4, T["TEST4"][cfg], None), "TILING4_1", "TILING4_2", cfg)


def _case6(out, cells, v, cfg):
    test = T["TEST6"][cfg]
    face = _face_test(v, test[:, 0])
    out.add(cells[face], T["TILING6_2"][cfg[face]])
    rest = ~face
    inner = _internal_test(v[rest], 6, test[rest, 1], test[rest, 2])
    out.pick(cells[rest], inner, "TILING6_1_1", "TILING6_1_2", cfg[rest])


def _case7(out, cells, v, cfg):
    test = T["TEST7"][cfg]
    sub = sum(_face_test(v, test[:, k]) * (1 << k) for k in range(3))
    out.add(cells[sub == 0], T["TILING7_1"][cfg[sub == 0]])
    for subs, name in (((1, 2, 4), "TILING7_2"), ((3, 5, 6), "TILING7_3")):
        for row, value in enumerate(subs):
            m = sub == value
            out.add(cells[m], T[name][cfg[m], row])
    m = sub == 7
    inner = _internal_test(v[m], 7, test[m, 3], test[m, 4])
    out.pick(cells[m], inner, "TILING7_4_2", "TILING7_4_1", cfg[m])


def _two_faces(case: int):
    """Cases 10 and 12: two face tests, then the interior test when neither face separates."""
    name = f"TILING{case}_"

    def handle(out, cells, v, cfg):
        test = T[f"TEST{case}"][cfg]
        f0, f1 = _face_test(v, test[:, 0]), _face_test(v, test[:, 1])
        for mask, table in ((f0 & f1, name + "1_1_"), (f0 & ~f1, name + "2"), (~f0 & f1, name + "2_")):
            out.add(cells[mask], T[table][cfg[mask]])
        m = ~f0 & ~f1
        edge = None if case == 10 else test[m, 3]
        inner = _internal_test(v[m], case, test[m, 2], edge)
        out.pick(cells[m], inner, name + "1_1", name + "1_2", cfg[m])

    return handle


# Case 13's 46 subconfigurations (SUBCONFIG13 of its six face tests): ranges of a table's rows.
SUB13 = [(0, 1, "TILING13_1"), (1, 7, "TILING13_2"), (7, 19, "TILING13_3"), (19, 23, "TILING13_4"),
         (27, 39, "TILING13_3_"), (39, 45, "TILING13_2_"), (45, 46, "TILING13_1_")]


def _case13(out, cells, v, cfg):
    test = T["TEST13"][cfg]
    faces = sum(_face_test(v, test[:, k]) * (1 << k) for k in range(6))
    sub = T["SUBCONFIG13"][faces]
    for first, stop, name in SUB13:
        m = (sub >= first) & (sub < stop)
        table = T[name]
        out.add(cells[m], table[cfg[m]] if table.ndim == 2 else table[cfg[m], sub[m] - first])
    m = (sub >= 23) & (sub < 27)
    row = sub[m] - 23
    edge = T["TILING13_5_1"][cfg[m], row, 0]
    inner = _internal_test(v[m], 13, test[m, 6], edge)
    out.pick(cells[m], inner, "TILING13_5_1", "TILING13_5_2", cfg[m], row)


AMBIGUOUS = {3: _case3, 4: _case4, 6: _case6, 7: _case7, 10: _two_faces(10), 12: _two_faces(12),
             13: _case13}


def centre_offsets(corners: np.ndarray) -> np.ndarray:
    """Position of the cell-centre vertex in cell units (C, 3) on our axes: scikit-image's
    centre of mass of the corners weighted by 1 / |value| (on the float32-rounded values)."""
    v = corners.astype(np.float32).astype(np.float64)
    weight = 1.0 / (EPS + np.abs(v))
    return (weight @ CORNERS) / weight.sum(axis=1, keepdims=True)
