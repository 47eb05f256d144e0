"""The vectorized Lewiner port against scikit-image itself: same triangles, same winding."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.measure import marching_cubes

from sdf.mesh import cubes


def _volume(rng: np.random.Generator, shape, kind: str) -> np.ndarray:
    """Values kept away from zero (|v| ≥ 0.5), so no vertex rounds onto a sample."""
    if kind == "noise":  # independent signs: every case, most subcases
        sign = rng.choice([-1.0, 1.0], size=shape)
    else:  # a smooth random field: the cases real surfaces make
        k = rng.normal(size=(4, 3)) * 0.7
        grid = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), axis=-1)
        sign = np.sign(sum(np.sin(grid @ k[i] + i) for i in range(4)) + 0.3)
        sign[sign == 0] = 1.0
    return sign * rng.uniform(0.5, 1.5, size=shape)


def _our_faces(volume: np.ndarray) -> set:
    shape = np.asarray(volume.shape)
    cells = np.stack(np.meshgrid(*[np.arange(s - 1) for s in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    corners = volume[tuple((cells[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    cell_of, edges = cubes.triangulate(corners)
    keys = []
    for e in range(3):
        ids = edges[:, e]
        centre = ids == cubes.CENTRE
        safe = np.where(centre, 0, ids)
        low = cells[cell_of] + np.where(centre[:, None], 0, cubes.EDGE_LOW[safe])
        axis = np.where(centre, 3, cubes.EDGE_AXIS[safe])
        keys.append(list(zip(axis.tolist(), map(tuple, low.tolist()))))
    return {_rotated(tri) for tri in zip(*keys)}


def _skimage_faces(volume: np.ndarray, positions: dict | None = None) -> set:
    """scikit-image's triangles as edge keys (and, into ``positions``, each key's vertex)."""
    verts, faces, _, _ = marching_cubes(volume, level=0.0, allow_degenerate=True)
    frac = np.abs(verts - np.round(verts)) > 1e-4
    keys = []
    for v, f in zip(verts, frac):
        if f.sum() == 1:  # on the edge along the fractional axis
            axis = int(np.argmax(f))
            low = np.round(v).astype(int)
            low[axis] = int(np.floor(v[axis]))
            keys.append((axis, tuple(low.tolist())))
        else:  # Lewiner's cell-centre vertex
            keys.append((3, tuple(np.floor(v).astype(int).tolist())))
    if positions is not None:
        positions.update(zip(keys, verts.astype(np.float64)))
    return {_rotated(tuple(keys[i] for i in face)) for face in faces}


def _rotated(tri: tuple) -> tuple:
    """The triangle started at its smallest vertex: the same key for the same winding."""
    i = min(range(3), key=lambda k: tri[k])
    return tri[i:] + tri[:i]


def test_vendored_tables_equal_scikit_images():
    """sdf.mesh.lewiner_tables is a copy of scikit-image's private tables: every table cubes.py
    reads (all of scikit-image's but the classic one), with the same shape and entries."""
    try:
        from skimage.measure import _marching_cubes_lewiner_luts as luts
        from skimage.measure._marching_cubes_lewiner import _to_array
    except ImportError:
        pytest.skip("this scikit-image has no skimage.measure._marching_cubes_lewiner_luts "
                    "(or _to_array) to compare the vendored tables with")
    from sdf.mesh.lewiner_tables import TABLES

    theirs = {name: _to_array(getattr(luts, name)) for name in dir(luts) if name.isupper()}
    assert set(TABLES) == set(theirs) - {"CASESCLASSIC"}
    for name, table in TABLES.items():
        assert table.dtype == np.int8 and not table.flags.writeable, name
        assert table.shape == theirs[name].shape, name
        assert np.array_equal(table, theirs[name]), name
    assert set(cubes.T) == set(TABLES)


@pytest.mark.parametrize("kind", ["noise", "smooth"])
@pytest.mark.parametrize("seed", range(4))
def test_triangles_equal_scikit_images(kind, seed):
    """Every cell as scikit-image triangulates it, except the saddle cells where its interior
    test falls off the end of its function (patterns 5 and 10, see cubes.VERDICT): there ours
    has the trilinear interpolant's number of surface pieces and scikit-image's has not."""
    volume = _volume(np.random.default_rng(seed), (18, 17, 16), kind)
    ours, theirs = _our_faces(volume), _skimage_faces(volume)
    assert len(theirs) > 100
    _assert_same_but_saddles(volume, ours, theirs)


def _assert_same_but_saddles(volume: np.ndarray, ours: set, theirs: set) -> int:
    """The two sets of triangles differ only in a few cells, and in each of those ours has the
    trilinear interpolant's number of pieces and scikit-image's has not. Returns that count."""
    by_cell = {}
    for name, triangles in (("ours", ours - theirs), ("theirs", theirs - ours), ("both", ours & theirs)):
        for tri in triangles:
            by_cell.setdefault(_cell_of(tri), {}).setdefault(name, []).append(tri)
    disputed = [cell for cell, parts in by_cell.items() if set(parts) != {"both"}]
    assert len(disputed) <= 0.01 * np.prod(np.subtract(volume.shape, 1))
    for cell in disputed:
        corners = volume[tuple((np.array(cell)[None] + cubes.CORNERS).T)]
        parts = by_cell[cell]
        mine = parts.get("ours", []) + parts.get("both", [])
        skimage = parts.get("theirs", []) + parts.get("both", [])
        assert _pieces(mine) == _trilinear_pieces(corners) != _pieces(skimage), cell
    return len(disputed)


def _cell_of(tri: tuple) -> tuple:
    """The cell of a triangle given by edge keys (its centroid of edge midpoints lies inside)."""
    mid = [np.add(low, 0.5) if axis == 3 else np.add(low, np.eye(3)[axis] * 0.5) for axis, low in tri]
    return tuple(np.floor(np.mean(mid, axis=0)).astype(int).tolist())


def _pieces(triangles: list) -> int:
    """Connected pieces of triangles given by vertex keys (joined through shared vertices)."""
    parent = {}

    def find(x):
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    for tri in triangles:
        for other in tri[1:]:
            parent[find(other)] = find(tri[0])
    return len({find(tri[0]) for tri in triangles})


def _trilinear_pieces(corners: np.ndarray, samples: int = 40) -> int:
    """Surface pieces of the cell's trilinear interpolant, from scikit-image's marching cubes of
    it sampled finely (an independent count of what the cell's triangles should have)."""
    t = np.linspace(0.0, 1.0, samples)
    axes = np.meshgrid(t, t, t, indexing="ij")
    field = sum(value * np.prod([ax if bit else 1 - ax for ax, bit in zip(axes, corner)], axis=0)
                for value, corner in zip(corners.astype(np.float32).astype(np.float64), cubes.CORNERS))
    verts, faces, _, _ = marching_cubes(field, 0.0)
    return _pieces([tuple(face) for face in faces.tolist()])


def test_noise_reaches_every_case_and_ambiguous_subcase():
    """The comparison above is only as good as the cases it meets: count them."""
    volume = _volume(np.random.default_rng(0), (18, 17, 16), "noise")
    cells = np.stack(np.meshgrid(*[np.arange(s - 1) for s in volume.shape], indexing="ij"), axis=-1).reshape(-1, 3)
    corners = volume[tuple((cells[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    case = cubes.T["CASES"][cubes.cube_index(corners), 0]
    assert set(case.tolist()) >= set(range(1, 15))
    _, edges = cubes.triangulate(corners)
    assert np.any(edges == cubes.CENTRE)  # the subcases with a centre vertex were taken too
    # and scikit-image's saddle fall-through, where we differ from it on purpose
    assert _assert_same_but_saddles(volume, _our_faces(volume), _skimage_faces(volume)) > 0


def test_centre_vertex_matches_scikit_image_position():
    rng = np.random.default_rng(5)
    volume = _volume(rng, (18, 17, 16), "noise")
    verts, _, _, _ = marching_cubes(volume, level=0.0, allow_degenerate=True)
    centres = verts[np.sum(np.abs(verts - np.round(verts)) > 1e-4, axis=1) > 1]
    cells = np.floor(centres).astype(int)
    corners = volume[tuple((cells[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
    assert len(centres) > 10
    np.testing.assert_allclose(cells + cubes.centre_offsets(corners), centres, atol=1e-5)


@pytest.mark.parametrize("name, resolution", [("THIN_CHAIN", 48), ("FINE_GYROID", 24)])
def test_dense_grid_extracts_as_scikit_image_does(name, resolution):
    """End to end on real fields: one extraction of a whole sampled grid against scikit-image's
    marching cubes of the same array (faces by edge but in scikit-image's wrong saddle cells,
    vertices within float32 rounding)."""
    import test_examples

    import sdf
    from sdf.mesh.dense import sample_grid
    from sdf.mesh.extract import extract_blocks
    from sdf.mesh.grid import make_grid, mesh_bounds

    node = sdf.load(getattr(test_examples, name))
    grid = make_grid(*mesh_bounds(node, resolution), resolution)
    values = sample_grid(node, grid)
    surface, _ = extract_blocks(values[None], np.zeros((1, 3), dtype=np.int64), grid, grid.axes())
    n = np.asarray(values.shape)
    edge = surface.keys < 3 * n.prod()
    axis = np.where(edge, surface.keys // n.prod(), 3)
    low = np.stack(np.unravel_index(surface.keys % n.prod(), tuple(n)), axis=1)
    keys = list(zip(axis.tolist(), map(tuple, low.tolist())))
    ours = {_rotated(tuple(keys[i] for i in face)) for face in surface.faces}
    theirs = {}
    _assert_same_but_saddles(values, ours, _skimage_faces(values, theirs))
    index = (surface.positions - [axis[0] for axis in grid.axes()]) / grid.step  # in sample units
    shared = [i for i, key in enumerate(keys) if key in theirs]
    assert len(shared) > 0.99 * len(keys)
    np.testing.assert_allclose(index[shared], [theirs[keys[i]] for i in shared], atol=2e-4)


@pytest.mark.parametrize("shape", [(40, 5, 5, 5), (3, 6, 5, 7), (2, 3, 4, 2), (2, 9, 9, 8), (1, 4, 5, 12)])
def test_block_case_indices_match_each_cells_own(shape):
    """Both ways of indexing whole blocks (the row-pair table for short rows, slices otherwise)
    give every cell the index of its own eight corners."""
    values = np.random.default_rng(len(shape) + sum(shape)).normal(size=shape)
    index = cubes.cube_indices(values)
    cells = np.stack(np.meshgrid(*[np.arange(s - 1) for s in shape[1:]], indexing="ij"), axis=-1).reshape(-1, 3)
    for block in range(shape[0]):
        corners = values[block][tuple((cells[:, None, :] + cubes.CORNERS[None]).transpose(2, 0, 1))]
        assert np.array_equal(index[block].reshape(-1), cubes.cube_index(corners))
