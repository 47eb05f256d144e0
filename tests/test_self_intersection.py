"""No mesh intersects itself (SPEC 6.4): the exact test (sdf.mesh.crossing) against known answers
and pymeshlab, then marching cubes over random sharp CSG trees, lattices and blends."""

from __future__ import annotations

import numpy as np
import pytest

import sdf
from sdf.mesh.crossing import pairs_intersect, self_intersections

pymeshlab = pytest.importorskip("pymeshlab")


def _meshlab_faces(vertices, faces) -> set:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices, float), np.asarray(faces)))
    ms.compute_selection_by_self_intersections_per_face()
    return set(np.flatnonzero(ms.current_mesh().face_selection_array()).tolist())


@pytest.mark.parametrize("second, crossing", [
    ([[0.2, 0.2, -1], [0.3, 0.2, 1], [0.2, 0.4, 1]], True),  # pierces the first
    ([[0.2, 0.2, 0], [0.3, 0.2, 0], [0.2, 0.3, 0]], True),  # coplanar, inside it
    ([[1, 1, 0], [2, 1, 0], [1, 2, 0]], False),  # coplanar, apart
    ([[0.5, 0.5, 0], [1, 1, 1], [1, 1, -1]], True),  # touches its edge with a vertex
    ([[0.2, 0.2, 1e-300], [0.3, 0.2, 1], [0.2, 0.4, 1]], False),  # a hair above it
])
def test_pairs_without_shared_vertices(second, crossing):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]] + second, dtype=float)
    assert pairs_intersect(vertices, np.array([[0, 1, 2], [3, 4, 5]]), [[0, 1]])[0] == crossing


@pytest.mark.parametrize("apex, crossing", [([0.5, 0.5, 1], False), ([0.3, 0.2, 0], True),
                                            ([0.3, -0.2, 0], False)])
def test_pairs_sharing_an_edge_cross_only_when_folded(apex, crossing):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], apex], dtype=float)
    assert pairs_intersect(vertices, np.array([[0, 1, 2], [1, 0, 3]]), [[0, 1]])[0] == crossing


@pytest.mark.parametrize("others, crossing", [
    ([[0.3, 0.3, -1], [0.3, 0.3, 1]], True),  # its far edge passes through the first
    ([[1, 1, 1], [1, 1, 2]], False),
    ([[0.2, 0.5, 0], [0.5, 0.2, 0]], True),  # coplanar, overlapping beyond the shared vertex
    ([[-1, 0.2, 0], [-0.2, 1, 0]], False),  # coplanar, another sector
])
def test_pairs_sharing_a_vertex(others, crossing):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]] + others, dtype=float)
    assert pairs_intersect(vertices, np.array([[0, 1, 2], [0, 3, 4]]), [[0, 1]])[0] == crossing


def test_agrees_with_pymeshlab_on_meshes_that_cross():
    """Two closed meshes laid over each other: the same crossing faces as pymeshlab's test."""
    trimesh = pytest.importorskip("trimesh")
    rng = np.random.default_rng(3)
    for _ in range(4):
        a = trimesh.creation.icosphere(3)
        b = trimesh.creation.box(rng.uniform(0.8, 1.6, 3))
        b.apply_transform(trimesh.transformations.random_rotation_matrix(rng.uniform(size=3)))
        b.apply_translation(rng.uniform(-0.7, 0.7, 3))
        both = trimesh.util.concatenate([a, b])
        ours = set(np.unique(self_intersections(both.vertices, both.faces)).tolist())
        assert ours and ours == _meshlab_faces(both.vertices, both.faces)


def _rotated(rng, child):
    return {"type": "transform", "child": child, "translate": rng.uniform(-0.5, 0.5, 3).round(3).tolist(),
            "rotate": {"axis": rng.normal(size=3).round(3).tolist(), "angle": float(rng.uniform(-180, 180))}}


def _primitive(rng):
    kind = rng.integers(5)
    if kind < 2:
        child = {"type": "box", "size": rng.uniform(0.3, 1.2, 3).round(3).tolist()}
    elif kind == 2:
        child = {"type": "cylinder", "radius": float(rng.uniform(0.15, 0.5)), "height": float(rng.uniform(0.3, 1.2))}
    elif kind == 3:
        child = {"type": "cone", "radius": float(rng.uniform(0.2, 0.6)), "height": float(rng.uniform(0.3, 1.2))}
    else:
        child = {"type": "sphere", "radius": float(rng.uniform(0.2, 0.6))}
    return _rotated(rng, child)


def _sharp_tree(rng, depth=0):
    if depth > 2 or rng.uniform() < 0.3 * depth:
        return _primitive(rng)
    kind = ["union", "intersection", "difference"][rng.integers(3)]
    return {"type": kind, "children": [_sharp_tree(rng, depth + 1), _sharp_tree(rng, depth + 1)]}


def _lattice(rng):
    lattice = {"type": ["gyroid", "schwarz_p", "diamond"][rng.integers(3)], "period": float(rng.uniform(0.4, 1.0)),
               "thickness": float(rng.choice([0.0, 0.05, 0.2])), "offset": float(rng.uniform(-0.4, 0.4))}
    return {"type": "intersection", "children": [lattice, _primitive(rng)]}


def _blend(rng):
    bones = [{"type": "skeleton", "shape": "segment", "points": rng.uniform(-0.6, 0.6, (2, 3)).round(3).tolist(),
              "radius": float(rng.uniform(0.1, 0.3)), "kernel": "wyvill"} for _ in range(3)]
    return {"type": "blend", "children": bones + [_primitive(rng)], "iso": 0.5, "kernel": "wyvill", "reach": 0.3}


def sharp_scene(seed: int) -> dict:
    """Seeded scenes with sharp edges and saddles: CSG trees of rotated boxes, cylinders, cones and
    spheres (half the seeds), lattices cut by a primitive, blends of bones and a primitive."""
    rng = np.random.default_rng(seed)
    return [_sharp_tree, _sharp_tree, _lattice, _blend][seed % 4](rng)


def _surfaces(seeds, resolution, **settings):
    for seed in seeds:
        mesh = sdf.mesh(sdf.load(sharp_scene(seed)), resolution, **settings)
        if len(mesh.faces):
            yield seed, mesh


def test_marching_cubes_never_intersects_itself():
    """Over 60 seeded scenes (at least 50 with a surface): no two triangles cross or touch."""
    meshed = 0
    for seed, mesh in _surfaces(range(60), 40):
        meshed += 1
        crossing = self_intersections(mesh.vertices, mesh.faces)
        assert not len(crossing), (seed, crossing[:5])
    assert meshed >= 50


def test_marching_cubes_of_a_saddle_lattice_with_caps():
    """The Schwarz P cube of the examples, cut by explicit bounds through its struts."""
    node = sdf.load({"type": "intersection", "children": [
        {"type": "schwarz_p", "period": 1, "offset": 0.4}, {"type": "box", "size": [2, 2, 2]}]})
    mesh = sdf.mesh(node, 64, bounds={"min": [-0.9, -1.1, -0.7], "max": [0.8, 1.1, 0.6]})
    assert not len(self_intersections(mesh.vertices, mesh.faces))


def test_embedded_stars_prove_flat_fans_and_not_folded_ones():
    """The star test that spares the exact test its adjacent pairs: a flat fan around a vertex is
    proven; one whose faces overlap in projection (a fold) is not, and the exact test then finds
    the crossing."""
    from sdf.mesh.crossing import embedded_stars

    ring = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 7)[:-1]])
    vertices = np.vstack([[0, 0, 0.0], ring])
    faces = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    assert embedded_stars(vertices, faces)[0]
    folded = vertices.copy()
    folded[2] = [-0.5, -0.2, 0.0]  # vertex 2 pulled across: its faces overlap their neighbours'
    assert not embedded_stars(folded, faces)[0]
    assert len(self_intersections(folded, faces))
