"""The feature-preserving extractor (``extractor="dual"``): marching cubes' patches, each given a
vertex from Hermite data, joined dually across the cells' faces.

Marching cubes (sdf.mesh.cubes) cuts every crossing cell's surface into patches, polygons whose
sides lie on the cell's faces. Here every patch that is a disk gets one vertex placed by the
quadric error function of its edge crossings and the field's gradients there (the minimiser
within the cell, small singular values truncated, Lindstrom 2000; clamped strictly inside the
cell), and is fanned from it. What the gradients leave free (along a smooth surface, along an
edge) comes from the mass point of the patch's own crossings: one that took its neighbours'
too could lie outside the cell, and the vertex, clamped onto the cell's box away from its patch,
then fold the faces around it (1 % of a sphere's at 128³). A clamped vertex with a face that
still turns against the field (its normal against the gradient at its centroid: beside a sharp
edge, where the neighbours' crossings pull towards it, or in a corner cut thinner than the box's
margin) takes the QEF of its own crossings alone where that lies inside, or else its patch keeps
marching cubes' triangles. Then every side a–b that two fanned patches p, q share (a segment on
the face between their cells) is flipped to the edge p–q: the triangles (a, q, p) and (q, b, p).
Around a crossing grid edge this gives the four triangles of dual contouring's quad split at the
crossing, so a sharp edge of the field becomes a chain of mesh edges p–q on it and a corner gets a
vertex on it (Kobbelt et al. 2001's feature flips, applied everywhere).

Why this and not plain dual contouring (Ju et al. 2002): its guarantees follow from the patches.

- Closed, oriented 2-manifold: the fans re-triangulate marching cubes' closed, oriented polygons;
  a flip replaces two triangles by two with the same boundary and is only made when its new edge
  p–q is not an edge already (two patches sharing two sides keep both unflipped). Patches that are
  not disks (Lewiner's tunnels) keep marching cubes' own triangles.
- No self-intersection: a fan from a point strictly inside its cell meets its cell's boundary
  only along the patch's sides, so fans of different cells cannot cross and the fan of a cell's
  only patch cannot cross itself. What remains (fans of a cell with several patches, flips, which
  leave their cell) is checked exactly (sdf.mesh.crossing) and undone where it crosses or is
  degenerate, down to marching cubes' own triangles for a cell, until nothing crosses.

Everything is a function of the crossing cells (their padded index and corner values) in their
canonical order, so the sparse mesher, which finds the same cells in its blocks, gives the same
mesh as the dense one.

Each round of the undo loop tests only the faces it changed (the others keep their flags and
crossing pairs). The numpy code here is the reference; sdf.mesh.dual_kernels compiles its heavy
passes to the same bits (SDF_JIT=0 runs the reference).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sdf import nodes as n
from sdf.eval.gradient import gradient, value_gradient
from sdf.eval.point import evaluate
from sdf.jit import ENABLED
from sdf.mesh import cubes, dual_kernels
from sdf.mesh.caps import snap_to_bounds
from sdf.mesh.crossing import embedded_stars, pairs_intersect
from sdf.mesh.grid import Grid, mesh_bounds

SINGULAR_CUTOFF = 0.1  # QEF singular values below this share of the largest are dropped
ZERO_STEPS = 4  # regula falsi steps refining each edge crossing on the field
REGULARISE = 1e-3  # the box-constrained QEF's pull to the mass point, relative to its largest eigenvalue
DESCENT_SWEEPS = 24  # coordinate-descent sweeps of the box-constrained QEF
JACOBI_SWEEPS = 6  # cyclic Jacobi sweeps of the QEF's 3×3 eigenproblem (converged well before)
OPPOSED = -0.5  # a neighbour's crossing whose normal is below this cosine to a patch's is left out
INSIDE = 1e-3  # patch vertices are kept this far (in cells) inside their cell's faces
MAX_PATCHES = 4  # a cell holds at most four patches (Lewiner's tables)
# The corner at the upper end of each cell edge (0–11), beside cubes.EDGE_LOW_OF's lower one.
EDGE_HIGH_OF = np.array([int(np.flatnonzero((cubes.CORNERS == cubes.CORNERS[lo] + np.eye(3, dtype=int)[ax])
                                            .all(axis=1))[0]) for lo, ax in zip(cubes.EDGE_LOW_OF[:12],
                                                                                 cubes.EDGE_AXIS)])


class NoDualSurface(RuntimeError):
    """The checks could not be met (never seen): the caller meshes with marching cubes instead."""


@dataclass(frozen=True)
class Layout:
    """One cell triangulation (a tuple of edge-id triangles) cut into patches."""
    patches: int
    tri_patch: np.ndarray  # (T,) patch of each triangle
    disk: np.ndarray  # (P,) whether the patch is a disk (it may be fanned)
    sides: np.ndarray  # (S, 3): patch, edge a, edge b: the patch's boundary a → b, as wound
    members: np.ndarray  # (P, 12) bool: the cell edges whose crossing belongs to the patch


@lru_cache(maxsize=4096)
def layout(triangles: tuple) -> Layout:
    """Patches of one cell's triangles (connected through shared vertices), their sides and
    whether each is a disk (Euler characteristic 1, one boundary cycle)."""
    tris = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    parent = list(range(13))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b, c in tris:
        parent[find(b)] = find(a)
        parent[find(c)] = find(a)
    roots = sorted({find(int(t[0])) for t in tris})
    tri_patch = np.array([roots.index(find(int(t[0]))) for t in tris], dtype=np.int64)
    disk, sides, members = [], [], np.zeros((len(roots), 12), dtype=bool)
    for k in range(len(roots)):
        mine = tris[tri_patch == k]
        directed = {(int(a), int(b)) for t in mine for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
        boundary = [(a, b) for a, b in directed if (b, a) not in directed]
        verts = set(mine.ravel().tolist())
        edges = {(min(a, b), max(a, b)) for a, b in directed}
        chi = len(verts) - len(edges) + len(mine)
        nxt = dict(boundary)
        one_cycle = len(nxt) == len(boundary) and _cycle_length(nxt) == len(boundary)
        disk.append(chi == 1 and one_cycle and all(12 not in s for s in boundary))
        sides += [(k, a, b) for a, b in sorted(boundary)]
        members[k, [v for v in verts if v < 12]] = True
    return Layout(len(roots), tri_patch, np.array(disk), np.array(sides, dtype=np.int64).reshape(-1, 3),
                  members)


@dataclass(frozen=True)
class LayoutTable:
    """The distinct cell triangulations' layouts as padded arrays, indexed by triangulation."""
    patches: np.ndarray  # (K,)
    tri_patch: np.ndarray  # (K, max triangles)
    disk: np.ndarray  # (K, MAX_PATCHES)
    side_count: np.ndarray  # (K,)
    sides: np.ndarray  # (K, max sides, 3)
    members: np.ndarray  # (K, MAX_PATCHES, 12)


def _cell_layouts(edges: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, LayoutTable]:
    """Each cell's triangulation (its rows ``edges[starts[c]:starts[c + 1]]``) as an index into
    the table of the distinct ones' layouts (a few hundred, where cells are many)."""
    n_tri = np.diff(starts)
    width = int(n_tri.max(initial=1))
    cell = np.repeat(np.arange(len(n_tri)), n_tri)
    padded = np.full((len(n_tri), width * 3), 255, dtype=np.uint8)
    local = np.arange(len(cell)) - starts[cell]
    for k in range(3):
        padded[cell, local * 3 + k] = edges[:, k]
    words = np.zeros((len(n_tri), -(-padded.shape[1] // 8) * 8), dtype=np.uint8)
    words[:, : padded.shape[1]] = padded
    words = words.view(np.uint64)
    digest = np.zeros(len(n_tri), dtype=np.uint64)
    for w in range(words.shape[1]):  # a hash of the row, then checked row by row
        digest = (digest ^ words[:, w]) * np.uint64(0x100000001B3)
    _, first, kind = np.unique(digest, return_index=True, return_inverse=True)
    if not np.array_equal(padded, padded[first[kind]]):  # a collision: sort the rows themselves
        _, first, kind = np.unique(padded, axis=0, return_index=True, return_inverse=True)
    lays = [layout(tuple(map(tuple, edges[starts[c] : starts[c + 1]].tolist()))) for c in first]
    most_sides = max([len(lay.sides) for lay in lays], default=1)
    tri_patch = np.zeros((len(lays), width), dtype=np.int64)
    disk = np.zeros((len(lays), MAX_PATCHES), dtype=bool)
    sides = np.zeros((len(lays), most_sides, 3), dtype=np.int64)
    members = np.zeros((len(lays), MAX_PATCHES, 12), dtype=bool)
    for u, lay in enumerate(lays):
        tri_patch[u, : len(lay.tri_patch)] = lay.tri_patch
        disk[u, : lay.patches] = lay.disk
        sides[u, : len(lay.sides)] = lay.sides
        members[u, : lay.patches] = lay.members
    table = LayoutTable(np.array([lay.patches for lay in lays], dtype=np.int64), tri_patch, disk,
                        np.array([len(lay.sides) for lay in lays], dtype=np.int64), sides, members)
    return kind.ravel(), table


def _cycle_length(nxt: dict) -> int:
    if not nxt:
        return 0
    start = next(iter(nxt))
    length, at = 1, nxt[start]
    while at != start and at in nxt and length <= len(nxt):
        at, length = nxt[at], length + 1
    return length if at == start else -1


def qef_points(points: np.ndarray, normals: np.ndarray, group: np.ndarray, groups: int,
               low=INSIDE, high=1 - INSIDE, own: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Minimisers of Σ (n·(x − p))² per group (rows of cell-local points, unit normals, group
    ids) within the box [low, high] (numbers, or (groups, 3) arrays): the truncated-SVD solution
    from the mass point where it falls inside (Lindstrom 2000), else the quadric (slightly
    regularised towards the mass point) minimised over the box by coordinate descent, so a sharp
    edge that crosses the box gives a point on it inside the box. The mass point is that of the
    rows ``own`` (all by default): it fixes the position along what the normals leave free.
    Returns the points and whether each group's free solution fell outside its box (clamped)."""
    own = np.ones(len(group), dtype=bool) if own is None else own
    if ENABLED:
        mass, ata, atb = dual_kernels.qef_sums(points, normals, group, groups, own)
    else:
        count = np.bincount(group[own], minlength=groups).astype(np.float64)
        mass = np.stack([np.bincount(group[own], points[own, a], groups) for a in range(3)], axis=1)
        mass = mass / count[:, None]
        ata = np.zeros((groups, 3, 3))
        np.add.at(ata, group, normals[:, :, None] * normals[:, None, :])
        d = points - mass[group]
        offset = normals[:, 0] * d[:, 0] + normals[:, 1] * d[:, 1] + normals[:, 2] * d[:, 2]
        atb = np.zeros((groups, 3))
        np.add.at(atb, group, normals * offset[:, None])
    return qef_solve(mass, ata, atb, low, high)


def qef_solve(mass: np.ndarray, ata: np.ndarray, atb: np.ndarray, low, high) -> tuple[np.ndarray, np.ndarray]:
    """``qef_points`` from its sums: per group the mass point, AᵀA and Aᵀb about it."""
    low = np.ascontiguousarray(np.broadcast_to(low, mass.shape), dtype=np.float64)
    high = np.ascontiguousarray(np.broadcast_to(high, mass.shape), dtype=np.float64)
    if ENABLED:
        return dual_kernels.qef_solve(mass, ata, atb, low, high, SINGULAR_CUTOFF ** 2, REGULARISE, JACOBI_SWEEPS,
                                      DESCENT_SWEEPS)
    w, v = eigen_sym3(ata)  # ascending eigenvalues of AᵀA: squared singular values
    keep = w > (SINGULAR_CUTOFF ** 2) * w[:, -1:]
    inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    z = (v[:, 0, :] * atb[:, :1] + v[:, 1, :] * atb[:, 1:2] + v[:, 2, :] * atb[:, 2:]) * inv  # Vᵀb / w
    free = mass + (v[:, :, 0] * z[:, :1] + v[:, :, 1] * z[:, 1:2] + v[:, :, 2] * z[:, 2:])
    out = np.clip(free, low, high)
    clamped = np.any((free < low) | (free > high), axis=1)
    outside = np.flatnonzero(clamped)
    if len(outside):
        h = ata[outside] + REGULARISE * w[outside, -1:, None] * np.eye(3)
        c, m = atb[outside], mass[outside]
        y = out[outside] - m
        lo, hi = low[outside] - m, high[outside] - m
        for _ in range(DESCENT_SWEEPS):
            for i in range(3):
                rest = h[:, i, 0] * y[:, 0] + h[:, i, 1] * y[:, 1] + h[:, i, 2] * y[:, 2] - h[:, i, i] * y[:, i]
                y[:, i] = np.clip((c[:, i] - rest) / h[:, i, i], lo[:, i], hi[:, i])
        out[outside] = m + y
    return out, clamped


def eigen_sym3(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors (columns) of symmetric 3×3 matrices (G, 3, 3) by
    cyclic Jacobi rotations (Numerical Recipes 11.1), a fixed number of sweeps: elementwise
    arithmetic that the compiled path repeats to the last bit (LAPACK's would not)."""
    a = np.array(matrices, dtype=np.float64)
    v = np.zeros_like(a)
    v[:, 0, 0] = v[:, 1, 1] = v[:, 2, 2] = 1.0
    for _ in range(JACOBI_SWEEPS):
        for p, q in ((0, 1), (0, 2), (1, 2)):
            r = 3 - p - q
            apq, app, aqq, arp, arq = a[:, p, q].copy(), a[:, p, p].copy(), a[:, q, q].copy(), a[:, r, p].copy(), \
                a[:, r, q].copy()
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                theta = (aqq - app) / (2 * apq)
                t = np.where(theta >= 0, 1.0, -1.0) / (np.abs(theta) + np.sqrt(theta * theta + 1))
            t = np.where(apq != 0, t, 0.0)
            c = 1 / np.sqrt(t * t + 1)
            s = t * c
            a[:, p, p], a[:, q, q] = app - t * apq, aqq + t * apq
            a[:, p, q] = a[:, q, p] = 0.0
            a[:, r, p] = a[:, p, r] = c * arp - s * arq
            a[:, r, q] = a[:, q, r] = s * arp + c * arq
            vp, vq = v[:, :, p].copy(), v[:, :, q].copy()
            v[:, :, p], v[:, :, q] = c[:, None] * vp - s[:, None] * vq, s[:, None] * vp + c[:, None] * vq
    w = np.stack([a[:, 0, 0], a[:, 1, 1], a[:, 2, 2]], axis=1)
    for i, j in ((0, 1), (1, 2), (0, 1)):  # a stable sort of three
        swap = w[:, i] > w[:, j]
        w[swap, i], w[swap, j] = w[swap, j], w[swap, i].copy()
        v[swap, :, i], v[swap, :, j] = v[swap, :, j], v[swap, :, i].copy()
    return w, v


def mesh_dual(node: n.Node, grid: Grid, cells: np.ndarray, corners: np.ndarray, bounds=None):
    """Vertices and faces of the dual surface of the crossing cells ``cells`` (C, 3: padded index
    of corner 0, in canonical order, as ``canonical_cells`` gives them) with corner values
    ``corners`` (C, 8); ``node`` gives the Hermite data (the crossings' zeros and gradients).
    ``bounds`` (lo, hi): the vertices are snapped onto them and clamped inside before the checks."""
    shape = np.asarray(grid.padded_shape, dtype=np.int64)
    total = int(np.prod(shape))
    linear = (cells[:, 0] * shape[1] + cells[:, 1]) * shape[2] + cells[:, 2]
    cell_of, edges = cubes.triangulate(corners)
    order = np.argsort(cell_of, kind="stable")
    cell_of, edges = cell_of[order], edges[order]
    starts = np.searchsorted(cell_of, np.arange(len(cells) + 1))
    kind, table = _cell_layouts(edges, starts)
    counts = table.patches[kind]
    first_patch = np.concatenate([[0], np.cumsum(counts)])
    patches = int(first_patch[-1])
    patch_cell = np.repeat(np.arange(len(cells)), counts)
    local_patch = np.arange(patches) - first_patch[patch_cell]
    tri_patch = first_patch[cell_of] + table.tri_patch[kind[cell_of], np.arange(len(cell_of)) - starts[cell_of]]
    disk = table.disk[kind[patch_cell], local_patch]
    side_count = table.side_count[kind]
    side_cell = np.repeat(np.arange(len(cells)), side_count)
    sides = table.sides[kind[side_cell], np.arange(len(side_cell)) - np.repeat(np.cumsum(side_count) - side_count,
                                                                                side_count)]
    side_patch = first_patch[side_cell] + sides[:, 0]
    members = table.members[kind[patch_cell], local_patch]  # (P, 12)

    # Marching cubes' vertices, keyed and placed exactly as sdf.mesh.extract places them.
    axes = grid.axes()
    step = grid.step

    # A grid edge's key, as extract keys it: axis · N + the linear index of its lower sample.
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    edge_offset = cubes.EDGE_AXIS * total + cubes.EDGE_LOW @ strides  # per cell edge 0–11

    # Every crossing grid edge (sorted by key) and, per cell, the index of each of its edges.
    real = np.flatnonzero(edges.ravel() != cubes.CENTRE)  # marching cubes' corners on edges
    corner_cell, corner_edge = cell_of[real // 3], edges.ravel()[real]
    edge_keys, pick, corner_id = _unique_first(linear[corner_cell] + edge_offset[corner_edge])
    cell_edge = np.full((len(cells), 12), -1, dtype=np.int64)
    cell_edge[corner_cell, corner_edge] = corner_id.ravel()

    # Every crossing grid edge's zero, found on the field itself (Illinois' regula falsi from the
    # linear guess): Hermite data on the surface, where the gradient is the surface's normal.
    sel_cell, sel_edge = corner_cell[pick], corner_edge[pick]
    g = cells[sel_cell] + cubes.EDGE_LOW[sel_edge]
    edge_pos = np.stack([axes[a][g[:, a]] for a in range(3)], axis=1)
    refined = _zeros_on_edges(node, sel_cell, sel_edge, corners, edge_pos, step)
    edge_pos[np.arange(len(edge_pos)), cubes.EDGE_AXIS[sel_edge]] += refined * step

    # Vertices: the crossing grid edges (in key order, as extract keys them: 4 per sample), the
    # centres of the cells with one (3·N + cell), the patches' (after), each with its id.
    tri_cell = cell_of
    centre_at = np.flatnonzero(edges.ravel() == cubes.CENTRE)  # (triangle, corner), row-major
    centre_pos = np.empty((len(centre_at), 3))
    for k in range(3):  # placed as before: one batch per triangle corner
        rows_k = centre_at[centre_at % 3 == k] // 3
        offs = cubes.centre_offsets(corners[tri_cell[rows_k]])
        base = np.stack([axes[a][cells[tri_cell[rows_k], a]] for a in range(3)], axis=1)
        centre_pos[centre_at % 3 == k] = base + offs * step
    centre_cells, first_centre = np.unique(tri_cell[centre_at // 3], return_index=True)
    centre_pos = centre_pos[first_centre]
    mc_faces = np.empty(edges.size, dtype=np.int64)
    mc_faces[real] = corner_id.ravel()
    mc_faces[centre_at] = len(edge_keys) + np.searchsorted(centre_cells, tri_cell[centre_at // 3])
    mc_faces = mc_faces.reshape(edges.shape)
    a_id, b_id = cell_edge[side_cell, sides[:, 1]], cell_edge[side_cell, sides[:, 2]]

    # Flips: a side shared by two fanned patches (its undirected key appears twice).
    und = np.minimum(a_id, b_id) * len(edge_keys) + np.maximum(a_id, b_id)
    s_order = np.argsort(und, kind="stable")
    und_sorted = und[s_order]
    pair_start = np.flatnonzero(np.r_[True, und_sorted[1:] != und_sorted[:-1]])
    assert np.all(np.diff(np.r_[pair_start, len(und)]) == 2), "every side is shared by two patches"
    s1, s2 = s_order[pair_start], s_order[pair_start + 1]
    q1, q2 = side_patch[s1], side_patch[s2]
    dual_key = np.minimum(q1, q2) * patches + np.maximum(q1, q2)
    _, inverse, dual_count = np.unique(dual_key, return_inverse=True, return_counts=True)

    # Patch vertices: the QEF of each disk patch's crossings and its neighbours' (the patches
    # across its sides), so a corner near a cell face is seen from the cell that holds it.
    p_rows, e_cols = np.nonzero(members)  # sorted by patch
    crossing_edge = cell_edge[patch_cell[p_rows], e_cols]
    _, edge_normals = _threaded(lambda q: value_gradient(node, q, grid.normal_eps), edge_pos)  # once per grid edge
    length = np.linalg.norm(edge_normals, axis=1, keepdims=True)
    edge_normals = np.where(length > 0, edge_normals / np.where(length > 0, length, 1.0), 0.0)
    normals = edge_normals[crossing_edge]
    row_start = np.searchsorted(p_rows, np.arange(patches + 1))
    # not the far side of a thin wall: a neighbour's normal must not face against the patch's own
    mean = np.stack([np.bincount(p_rows, normals[:, a], patches) for a in range(3)], axis=1)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-300)
    # (and whether each row is one of the patch's own crossings: its grid edge one of its members)
    if ENABLED:
        to, rows, own = dual_kernels.neighbour_rows(patches, q1, q2, row_start, crossing_edge, normals, mean, p_rows,
                                                    OPPOSED)
    else:
        dst, src = np.concatenate([q1, q2, np.arange(patches)]), np.concatenate([q2, q1, np.arange(patches)])
        size = row_start[src + 1] - row_start[src]
        to = np.repeat(dst, size)
        rows = np.repeat(row_start[src] - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
        _, unique_rows = np.unique(to * len(edge_keys) + crossing_edge[rows], return_index=True)
        to, rows = to[unique_rows], rows[unique_rows]
        n, m = normals[rows], mean[to]
        facing = n[:, 0] * m[:, 0] + n[:, 1] * m[:, 1] + n[:, 2] * m[:, 2] >= OPPOSED
        to, rows = to[facing | (p_rows[rows] == to)], rows[facing | (p_rows[rows] == to)]
        own = _present(np.sort(p_rows * len(edge_keys) + crossing_edge), to * len(edge_keys) + crossing_edge[rows])
    cell_origin = np.stack([axes[a][cells[patch_cell, a]] for a in range(3)], axis=1)
    # A vertex may leave its cell into a face neighbour that has no crossing: a sharp edge or
    # corner that passes through such a cell has no patch of its own to carry it.
    low, high = np.full((len(cells), 3), INSIDE), np.full((len(cells), 3), 1 - INSIDE)
    for a in range(3):
        low[(cells[:, a] > 0) & ~_present(linear, linear - strides[a]), a] = INSIDE - 1
        high[(cells[:, a] < shape[a] - 2) & ~_present(linear, linear + strides[a]), a] = 2 - INSIDE
    inside, spare, has_spare, clamped = _patch_points(edge_pos, edge_normals, crossing_edge, rows, to, own,
                                                      cell_origin, step, low[patch_cell], high[patch_cell])
    p_id = len(edge_keys) + len(centre_cells) + np.arange(patches)
    use_fan = disk.copy()  # per patch
    flip_ok = dual_count[inverse] == 1  # per side pair

    def assembled():
        """The faces of the current choices (``_assemble``, ``_face_cells``)."""
        if ENABLED:
            return dual_kernels.assemble(use_fan, flip_ok, tri_patch, mc_faces, side_patch, a_id, b_id, p_id, s1, s2,
                                         q1, q2, patch_cell)
        out = _assemble(use_fan, flip_ok, tri_patch, mc_faces, side_patch, a_id, b_id, p_id, s1, s2, q1, q2)
        return *out, _face_cells(use_fan, flip_ok, tri_patch, side_patch, s1, s2, q1, q2, patch_cell)

    # All vertices (on the bounds' planes, as sdf.mesh.caps puts them, before the checks: the
    # mesher's own snap afterwards then moves nothing), clamped ones unfolded.
    def place(points):
        return _placed(edge_pos, centre_pos, cell_origin + points * step, bounds, step)

    first = assembled()
    vertices, still = _unfold(node, grid.normal_eps, place, first[1], p_id, inside, spare, has_spare, clamped)
    use_fan &= ~still
    moved = np.any((inside < INSIDE) | (inside > 1 - INSIDE), axis=1)  # per patch
    held = cell_origin + np.clip(inside, INSIDE, 1 - INSIDE) * step  # where a moved vertex goes back

    last = None  # the previous round's faces: what stays unchanged is not tested again
    for attempt in range(32):
        # (the first round's faces are those assembled above unless a patch went back to marching cubes)
        fan_side, faces, flip_of, origin, face_cells = first if attempt == 0 and not still.any() else assembled()
        changed, degenerate, kept_pairs = _changes(last, vertices, faces, origin)
        degenerate[changed] = _degenerate(vertices, faces[changed])
        proven = (counts == 1) & (np.bincount(patch_cell, ~use_fan, len(cells)) == 0)  # one fanned patch
        moved_vertex = np.zeros(len(vertices), dtype=bool)
        moved_vertex[p_id[moved & use_fan]] = True
        crossing_pairs = np.concatenate([kept_pairs, _crossings(vertices, faces, face_cells, linear, ~proven,
                                                                moved_vertex, grid, changed)])
        last = (vertices.copy(), origin, degenerate, crossing_pairs)
        bad_faces = np.unique(np.concatenate([np.flatnonzero(degenerate), crossing_pairs.ravel()]))
        if not len(bad_faces):
            break
        back = np.flatnonzero(moved & np.isin(p_id, faces[bad_faces]))
        if len(back):  # first, moved vertices go back into their cells
            moved[back] = False
            before = vertices[p_id[back]]
            vertices[p_id[back]] = held[back]
            if bounds is not None:
                snap_to_bounds(vertices, *bounds, step)
            if not np.array_equal(vertices[p_id[back]], before):
                continue
            # none moved (held where they were): the next round would find the same faces
            # bad and go on to their flips, so that is done now
        flips = flip_of[bad_faces]
        undone = np.unique(flips[flips >= 0])
        if len(undone):
            flip_ok[undone] = False
            continue
        # only fans (of cells with several patches) cross: those cells go back to marching cubes
        sides_bad = fan_side[bad_faces]
        culprit = np.unique(patch_cell[side_patch[sides_bad[sides_bad >= 0]]])
        if not len(culprit):
            raise NoDualSurface("marching cubes' own triangles cross: no fallback left")
        use_fan[np.isin(patch_cell, culprit)] = False
    else:
        raise NoDualSurface("the dual extractor did not converge to a surface without crossings")
    used = np.zeros(len(vertices), dtype=bool)
    used[faces] = True
    used = np.flatnonzero(used)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def _patch_points(edge_pos, edge_normals, crossing_edge, rows, to, own, cell_origin, step, low, high):
    """Cell-local patch vertices: the QEF of each patch's crossings and its neighbours' (``rows``
    of ``crossing_edge`` for patch ``to``), from the mass point of its ``own`` crossings, within
    its box [low, high]. Where that clamps (the neighbours' crossings pull towards a corner or
    edge beyond the box, which is how a sharp edge near the box is kept), also the QEF of its own
    crossings alone: where that stays inside it is the ``spare`` point, for where the clamped one
    folds the triangles around it (the vertex then sits on the box, away from its patch).
    Returns (points, spare points (the points where there is none), whether there is one,
    whether the first was clamped)."""
    patches = len(cell_origin)
    inside, clamped = _qef_rows(edge_pos, edge_normals, crossing_edge, rows, to, own, cell_origin, step, patches,
                                low, high)
    again = np.flatnonzero(clamped)
    pick = np.flatnonzero(own & clamped[to])  # ascending: the same row order as above
    group = np.searchsorted(again, to[pick])
    alone, still = _qef_rows(edge_pos, edge_normals, crossing_edge, rows[pick], group, np.ones(len(pick), bool),
                             cell_origin[again], step, len(again), low[again], high[again])
    spare, has_spare = inside.copy(), np.zeros(patches, dtype=bool)
    spare[again[~still]] = alone[~still]
    has_spare[again[~still]] = True
    return inside, spare, has_spare, clamped


def _unfold(node, eps, place, faces, p_id, inside, spare, has_spare, clamped):
    """The vertices (``place(inside)``) once each clamped patch vertex with a face that turns
    against the field (``_folded``) has taken its spare point where it has one (``inside`` is
    updated), and the patches whose vertex still has such a face (for marching cubes' own)."""
    vertices = place(inside)
    mine = np.zeros(len(vertices), dtype=bool)
    mine[p_id[clamped]] = True
    folded = _folded(node, vertices, faces, mine, eps)[p_id]
    if not folded.any():
        return vertices, folded
    swap = folded & has_spare
    if swap.any():
        inside[swap] = spare[swap]
        vertices = place(inside)
    mine[:] = False
    mine[p_id[folded]] = True
    return vertices, _folded(node, vertices, faces, mine, eps)[p_id]


def _folded(node, vertices, faces, mine, eps) -> np.ndarray:
    """Whether each vertex in ``mine`` (bool per vertex) has a face that turns its back on the
    field: its normal (cross product) against the field's gradient at its centroid."""
    f = faces[np.flatnonzero(mine[faces].any(axis=1))]
    v0, v1, v2 = vertices[f[:, 0]], vertices[f[:, 1]], vertices[f[:, 2]]
    normal = np.cross(v1 - v0, v2 - v0)
    toward = _threaded(lambda q: gradient(node, q, eps), (v0 + v1 + v2) / 3)
    back = normal[:, 0] * toward[:, 0] + normal[:, 1] * toward[:, 1] + normal[:, 2] * toward[:, 2] < 0
    out = np.zeros(len(vertices), dtype=bool)
    out[f[back].ravel()] = True
    return out & mine


def _qef_rows(edge_pos, edge_normals, crossing_edge, rows, to, own, cell_origin, step, groups, low, high):
    """``qef_points`` of the cell-local crossings ``crossing_edge[rows]`` per group ``to`` (the
    compiled sums read them in place, without the (rows, 3) arrays)."""
    if ENABLED:
        sums = dual_kernels.qef_sums_at(edge_pos, edge_normals, crossing_edge, rows, to, cell_origin, step, groups,
                                        own)
        return qef_solve(*sums, low, high)
    edge = crossing_edge[rows]
    return qef_points((edge_pos[edge] - cell_origin[to]) / step, edge_normals[edge], to, groups, low, high, own)


def _placed(edge_pos, centre_pos, patch_position, bounds, step) -> np.ndarray:
    """All vertices, in id order (crossings, centres, patches), snapped onto the bounds' planes."""
    vertices = np.concatenate([edge_pos, centre_pos, patch_position])
    if bounds is not None:
        snap_to_bounds(vertices, *bounds, step)
    return vertices


def _assemble(use_fan, flip_ok, tri_patch, mc_faces, side_patch, a_id, b_id, p_id, s1, s2, q1, q2):
    """Faces from the current choices: marching cubes' triangles of unfanned patches, fans of the
    others, flipped where both sides of a shared side are fanned and the flip is allowed.
    Returns (fan side of each face or −1, faces, flip (side pair) of each face or −1)."""
    mc = mc_faces[~use_fan[tri_patch]]
    fanned_side = use_fan[side_patch]
    flip = flip_ok & use_fan[q1] & use_fan[q2]
    flipped_sides = np.zeros(len(side_patch), dtype=bool)
    flipped_sides[s1[flip]] = True
    flipped_sides[s2[flip]] = True
    fan_sides = np.flatnonzero(fanned_side & ~flipped_sides)
    fan = np.stack([a_id[fan_sides], b_id[fan_sides], p_id[side_patch[fan_sides]]], axis=1)
    pairs = np.flatnonzero(flip)
    a, b = a_id[s1[pairs]], b_id[s1[pairs]]  # side a → b in patch q1, b → a in q2
    p, q = p_id[q1[pairs]], p_id[q2[pairs]]
    flipped = np.concatenate([np.stack([a, q, p], axis=1), np.stack([q, b, p], axis=1)])
    faces = np.concatenate([mc, fan, flipped])
    fan_side = np.concatenate([np.full(len(mc), -1), fan_sides, np.full(len(flipped), -1)])
    flip_of = np.concatenate([np.full(len(mc) + len(fan), -1), pairs, pairs])
    mc_at, sides = len(tri_patch), len(side_patch)
    origin = np.concatenate([np.flatnonzero(~use_fan[tri_patch]), mc_at + fan_sides, mc_at + sides + pairs,
                             mc_at + sides + len(q1) + pairs])
    return fan_side, faces, flip_of, origin


def _changes(last, vertices, faces, origin):
    """What the previous round (None, or its vertices, origins, degenerate flags and crossing
    pairs) settled for the faces of this one (``origin``: a face's source, which fixes its
    vertices): the faces that are new or have a vertex that moved (to be checked), the degenerate
    flags and the crossing pairs of the unchanged ones (the same triangles as before)."""
    if last is None:
        return np.ones(len(faces), dtype=bool), np.zeros(len(faces), dtype=bool), np.zeros((0, 2), np.int64)
    if ENABLED:
        return dual_kernels.changes(*last, vertices, faces, origin)
    old_vertices, old_origin, old_degenerate, old_pairs = last
    size = int(max(origin.max(initial=-1), old_origin.max(initial=-1))) + 1
    old_face = np.full(size, -1, dtype=np.int64)
    old_face[old_origin] = np.arange(len(old_origin))
    before = old_face[origin]
    moved = np.any(vertices != old_vertices, axis=1)
    changed = (before < 0) | moved[faces].any(axis=1)
    degenerate = np.zeros(len(faces), dtype=bool)
    degenerate[~changed] = old_degenerate[before[~changed]]
    now = np.full(len(old_origin), -1, dtype=np.int64)
    now[before[~changed]] = np.flatnonzero(~changed)
    pairs = now[old_pairs]
    return changed, degenerate, pairs[np.all(pairs >= 0, axis=1)]


def _face_cells(use_fan, flip_ok, tri_patch, side_patch, s1, s2, q1, q2, patch_cell) -> np.ndarray:
    """The cell(s) each face of ``_assemble`` lies in (F, 2; −1 for a face within one cell)."""
    mc = patch_cell[tri_patch[~use_fan[tri_patch]]]
    flip = flip_ok & use_fan[q1] & use_fan[q2]
    flipped_sides = np.zeros(len(side_patch), dtype=bool)
    flipped_sides[s1[flip]] = flipped_sides[s2[flip]] = True
    fan = patch_cell[side_patch[np.flatnonzero(use_fan[side_patch] & ~flipped_sides)]]
    pairs = np.flatnonzero(flip)
    two = np.stack([patch_cell[q1[pairs]], patch_cell[q2[pairs]]], axis=1)
    single = np.concatenate([mc, fan])
    return np.concatenate([np.stack([single, np.full(len(single), -1)], axis=1), two, two])


def _unique_first(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(keys, return_index=True, return_inverse=True)`` for keys ≥ 0 with
    max(keys) · len(keys) < 2⁶³: one plain sort of key · n + position (no stable argsort)."""
    n = len(keys)
    if not n or int(keys.max()) >= np.iinfo(np.int64).max // max(n, 1):
        return np.unique(keys, return_index=True, return_inverse=True)
    both = np.sort(keys * n + np.arange(n))
    sorted_keys, position = both // n, both % n
    new = np.r_[True, sorted_keys[1:] != sorted_keys[:-1]]
    inverse = np.empty(n, dtype=np.int64)
    inverse[position] = np.cumsum(new) - 1
    return sorted_keys[new], position[new], inverse


def _present(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    if not len(sorted_keys):
        return np.zeros(len(keys), dtype=bool)
    at = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[at] == keys


def _crossings(vertices, faces, face_cells, linear, unproven, moved_vertex, grid, changed) -> np.ndarray:
    """The pairs of faces that cross, of those with at least one ``changed`` face (the others
    were settled in an earlier round). Faces that share a vertex are settled by the vertex's star
    (crossing.embedded_stars, exactly pair by pair where it is not proven). Faces that share none
    can only meet inside a cell that both pass through (on a cell face they would share a crossing
    or a patch vertex: a face meets a cell face only along a patch side, or from the crossing at
    its end when it straddles the cell face), and every face through a cell with one fanned patch
    holds that patch's vertex: so faces are tested pair by pair, exactly, only in cells with several
    patches or with marching cubes' own triangles (``unproven``, per crossing cell) and in every
    cell that a face with a vertex moved out of its cell (``moved_vertex``) may reach (its box)."""
    stars = np.ones(len(vertices), dtype=bool)  # only the stars of touched vertices matter
    if ENABLED:  # on threads: each chunk of vertices writes its own flags
        touched = dual_kernels.vertices_of(faces, changed, len(vertices))
        start, face, corner = dual_kernels._corners_of(faces, touched, len(vertices))
        dual_kernels.in_parallel(dual_kernels.stars_in_range, len(vertices), vertices, faces, touched, start, face,
                                 corner, stars)
    else:
        touched = np.zeros(len(vertices), dtype=bool)
        touched[faces[changed]] = True
        stars[touched] = embedded_stars(vertices, faces[touched[faces].any(axis=1)])[touched]
    corner_face = np.flatnonzero((~stars)[faces.ravel()])  # corners at unproven vertices
    corner_vertex = faces.ravel()[corner_face]
    order = np.argsort(corner_vertex, kind="stable")
    corner_face, corner_vertex = corner_face[order] // 3, corner_vertex[order]
    bounds = np.flatnonzero(np.r_[True, corner_vertex[1:] != corner_vertex[:-1], True])
    pairs = [_group_pairs(corner_face, bounds[:-1], bounds[1:], changed, changed, np.zeros(len(bounds) - 1, bool))]
    # faces with a vertex moved out of its cell
    reaching = dual_kernels.faces_at(faces, moved_vertex) if ENABLED else moved_vertex[faces].any(axis=1)
    # in a cell with one fanned patch all its own faces hold the patch's vertex (settled by its
    # star): there only pairs with a face that reached in from a moved vertex are new
    if ENABLED:
        shape = np.asarray(grid.padded_shape, dtype=np.int64)
        origin = np.array([ax[0] for ax in grid.axes()])
        hot, start, stop, face, proven_cell = dual_kernels.hot_registry(
            faces, face_cells, linear, unproven, reaching, vertices, origin, grid.step, shape, changed,
            not changed.all())
        pairs.append(_group_pairs(face, start, stop, changed, reaching, proven_cell))
    else:
        pairs.append(_hot_pairs(vertices, faces, face_cells, linear, unproven, reaching, grid, changed))
    pairs = np.concatenate(pairs)
    if not len(pairs):
        return pairs.reshape(0, 2)
    key = np.sort(np.minimum(pairs[:, 0], pairs[:, 1]) * len(faces) + np.maximum(pairs[:, 0], pairs[:, 1]))
    if ENABLED:
        pairs = dual_kernels.pairs_to_test(key, len(faces), faces, stars)
    else:
        key = key[np.r_[True, key[1:] != key[:-1]]]  # (a sort, not np.unique's hash: faster here)
        pairs = np.stack([key // len(faces), key % len(faces)], axis=1)
        f1, f2 = faces[pairs[:, 0]], faces[pairs[:, 1]]
        shares = (f1[:, :, None] == f2[:, None, :]).any(axis=(1, 2))
        unproven_star = ~stars[faces].all(axis=1)
        pairs = pairs[~shares | unproven_star[pairs[:, 0]] | unproven_star[pairs[:, 1]]]
    return pairs[pairs_intersect(vertices, faces, pairs)]


def _hot_pairs(vertices, faces, face_cells, linear, unproven, reaching, grid, changed) -> np.ndarray:
    """``_crossings``' pairs within hot cells (the numpy reference of ``dual_kernels.hot_registry``)."""
    two = face_cells[:, 1] >= 0
    keys = [linear[face_cells[:, 0]], linear[face_cells[two, 1]]]
    members = [np.arange(len(faces)), np.flatnonzero(two)]
    hot = [linear[unproven]]
    reach = np.flatnonzero(reaching)
    if len(reach):  # such a face is registered in every cell its bounding box meets
        shape = np.asarray(grid.padded_shape, dtype=np.int64)
        origin = np.array([ax[0] for ax in grid.axes()])
        corners = (vertices[faces[reach]] - origin) / grid.step
        lo = np.floor(corners.min(axis=1) - 1e-6).astype(np.int64)
        hi = np.floor(corners.max(axis=1) + 1e-6).astype(np.int64)
        for offset in np.ndindex(4, 4, 4):
            cell = lo + np.array(offset)
            ok = np.all((cell <= hi) & (cell >= 0) & (cell < shape - 1), axis=1)
            cell_key = (cell[ok, 0] * shape[1] + cell[ok, 1]) * shape[2] + cell[ok, 2]
            keys.append(cell_key)
            members.append(reach[ok])
            hot.append(cell_key)
    hot = np.unique(np.concatenate(hot))
    key, face = np.concatenate(keys), np.concatenate(members)
    if len(hot) and not changed.all():  # only cells that hold a changed face
        hot = hot[_present(np.unique(key[changed[face]]), hot)]
    if len(hot):  # the faces registered in hot cells, by cell
        keep = np.flatnonzero(_present(hot, key))
        key, face = key[keep], face[keep]
        order = np.argsort(key, kind="stable")
        key, face = key[order], face[order]
        start, stop = np.searchsorted(key, hot), np.searchsorted(key, hot, side="right")
        proven_cell = ~_present(np.sort(linear[unproven]), hot)
        return _group_pairs(face, start, stop, changed, reaching, proven_cell)
    return np.zeros((0, 2), dtype=np.int64)


def _group_pairs(member, start, stop, changed, required, only_required) -> np.ndarray:
    """Every pair (i < j) of the distinct faces ``member[start[g]:stop[g]]`` of each group g
    with at least one ``changed`` face, and, in groups ``only_required``, one ``required`` face."""
    if ENABLED:
        return dual_kernels.group_pairs(member, start, stop, changed, required, only_required)
    pairs = [np.zeros((0, 2), dtype=np.int64)]
    for g, (lo, hi) in enumerate(zip(start, stop)):
        if changed[member[lo:hi]].any():
            own = np.unique(member[lo:hi])
            i, j = np.triu_indices(len(own), 1)
            i, j = own[i], own[j]
            keep = (changed[i] | changed[j]) & (~only_required[g] | required[i] | required[j])
            pairs.append(np.stack([i[keep], j[keep]], axis=1))
    return np.concatenate(pairs)


def _degenerate(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces with repeated vertices or (near) zero area."""
    if ENABLED:
        return dual_kernels.degenerate(vertices, faces)
    v = vertices[faces]
    area2 = np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    scale = np.max(np.abs(v[:, 1:] - v[:, :1]), axis=(1, 2)) ** 2
    same = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    return same | (area2 <= 1e-9 * scale)


def crossing_cells(values: np.ndarray, origins: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The crossing cells of sample blocks (B, m0, m1, m2) whose first samples have the padded
    indices ``origins`` (B, 3) (or of one padded grid (m0, m1, m2)): their corner-0 index (C, 3)
    and their corner values (C, 8) in Lewiner's order, in no particular order."""
    if values.ndim == 3:
        values, origins = values[None], np.zeros((1, 3), dtype=np.int64)
    if ENABLED:
        return dual_kernels.crossing_cells(values, np.asarray(origins, dtype=np.int64), cubes.CORNERS)
    index = cubes.cube_indices(values)
    blk, i, j, k = np.nonzero((index != 0) & (index != 255))
    local = np.stack([i, j, k], axis=1)
    corners = values[(blk[:, None],) + tuple((local[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    return origins[blk] + local, corners


def canonical_cells(grid: Grid, parts: list) -> tuple[np.ndarray, np.ndarray]:
    """The crossing cells of ``parts`` [(cells, corners)] as one list in C order of the padded grid
    (each cell once: blocks own disjoint cells)."""
    parts = [p for p in parts if p is not None and len(p[0])]
    if not parts:
        return np.zeros((0, 3), dtype=np.int64), np.zeros((0, 8))
    cells = np.concatenate([c for c, _ in parts])
    corners = np.concatenate([v for _, v in parts]).astype(np.float64)
    shape = np.asarray(grid.padded_shape, dtype=np.int64)
    order = np.argsort((cells[:, 0] * shape[1] + cells[:, 1]) * shape[2] + cells[:, 2], kind="stable")
    return cells[order], corners[order]


def dense_cells(node: n.Node, grid: Grid, dtype=np.float64, progress=None):
    """The crossing cells of the dense grid (every sample evaluated, as sdf.mesh.dense does)."""
    from sdf.mesh.dense import sample_grid

    return canonical_cells(grid, [crossing_cells(sample_grid(node, grid, dtype, progress))])


def _block_cells(root: n.Node, start: np.ndarray, size: int, grid: Grid, dtype):
    """One top block of the sparse mesher: its leaves' crossing cells and corner values."""
    from sdf.mesh.leaves import sample_leaves
    from sdf.mesh.sparse import SparseStats, find_leaves

    stats = SparseStats()
    groups = find_leaves(root, grid, stats, start[None, :], size)
    if not groups:
        return None
    values, leaves, _ = sample_leaves(groups, grid, grid.axes(), dtype, stats, start, size)
    cells, corners = crossing_cells(values, leaves.starts)
    inside = np.all(cells < np.asarray(grid.padded_shape) - 1, axis=1)  # past the grid: no cell
    return cells[inside], corners[inside]


def sparse_cells(node: n.Node, grid: Grid, dtype=np.float64, progress=None, executor=None):
    """The same crossing cells as ``dense_cells``, found on the sparse mesher's pruned leaves (its
    top blocks as tasks on ``executor``, by default the sparse mesher's own choice)."""
    from sdf.mesh.sparse import default_executor, flatten, top_blocks

    root = flatten(node)
    starts, size = top_blocks(grid)
    pool, own = (executor, False) if executor is not None else (default_executor(grid, root), True)
    try:
        futures = [pool.submit(_block_cells, root, start, size, grid, dtype) for start in starts]
        parts = []
        for done, future in enumerate(futures, 1):
            parts.append(future.result())
            if progress:
                progress(0.8 * done / len(futures))
        return canonical_cells(grid, parts)
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)


def _threaded(fn, points: np.ndarray):
    """``fn(points)`` (an array, or a tuple of arrays, per point) in chunks on threads
    (``dual_kernels.in_parallel``): a point's field and gradient depend on that point alone (as
    the sparse mesher relies on), so the chunks' answers are the whole call's, bit for bit."""
    parts: dict = {}

    def run(first, last):
        parts[first] = fn(points[first:last])

    dual_kernels.in_parallel(run, len(points))
    if len(parts) == 1:
        return parts[0]
    ordered = [parts[k] for k in sorted(parts)]
    if isinstance(ordered[0], tuple):
        return tuple(np.concatenate(column) for column in zip(*ordered))
    return np.concatenate(ordered)


def _zeros_on_edges(node, cell_index, edge, corners, start, step, iterations: int = ZERO_STEPS):
    """t in (0, 1) of the field's zero on each crossing edge: Illinois' regula falsi from the
    linear guess, from the edge's lower sample ``start`` (N, 3)."""
    v0 = corners[cell_index, cubes.EDGE_LOW_OF[edge]].astype(np.float64)
    v1 = corners[cell_index, EDGE_HIGH_OF[edge]].astype(np.float64)
    direction = np.zeros((len(edge), 3))
    direction[np.arange(len(edge)), cubes.EDGE_AXIS[edge]] = step
    a, b, fa, fb = np.zeros(len(edge)), np.ones(len(edge)), v0, v1
    last = np.zeros(len(edge), dtype=np.int8)
    t = v0 / (v0 - v1)
    for _ in range(iterations):
        f = _threaded(lambda q: evaluate(node, q), start + t[:, None] * direction)
        keep_b = np.sign(f) == np.sign(fa)  # the zero lies in (t, b): t replaces a
        a, fa = np.where(keep_b, t, a), np.where(keep_b, f, fa)
        b, fb = np.where(keep_b, b, t), np.where(keep_b, fb, f)
        fb = np.where(keep_b & (last == 1), fb / 2, fb)  # Illinois: an end kept twice is halved
        fa = np.where(~keep_b & (last == -1), fa / 2, fa)
        last = np.where(keep_b, 1, -1).astype(np.int8)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a * fb - b * fa) / (fb - fa)
        t = np.clip(np.where(np.isfinite(t), t, (a + b) / 2), a, b)
    return np.clip(t, 1e-6, 1 - 1e-6)


def dual_surface(node: n.Node, grid: Grid, settings, progress=None, executor=None):
    """Vertices and faces of ``node``'s zero set on ``grid`` by the dual extractor, its crossing
    cells found by the settings' method (dense or sparse: the same cells, so the same mesh);
    None if its checks could not be met (the caller then uses marching cubes)."""
    from sdf.eval.prune import flatten

    if settings.method == "dense":
        cells, corners = dense_cells(node, grid, settings.dtype, progress)
    else:
        cells, corners = sparse_cells(node, grid, settings.dtype, progress, executor)
    if not len(cells):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    try:
        bounds = mesh_bounds(node, settings.resolution, settings.bounds)
        vertices, faces = mesh_dual(flatten(node), grid, cells, corners, bounds)
    except NoDualSurface:
        logging.getLogger(__name__).warning("dual extraction failed its checks: marching cubes instead",
                                            exc_info=True)
        return None
    if progress:
        progress(1.0)
    return vertices, faces
