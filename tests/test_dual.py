"""The dual extractor (SPEC 6.4): every guarantee of SPEC 4 plus no self-intersection, sharp
corners and edges, the same mesh sparse and dense, caps on the bounds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_self_intersection import sharp_scene
from test_sparse import assert_same_mesh

import sdf
from sdf.mesh import MeshSettings
from sdf.mesh.crossing import self_intersections
from sdf.mesh.grid import make_grid, mesh_bounds

S2 = Path(sdf.__file__).parent / "bench" / "scenes" / "S2_csg.json"


def _assert_guarantees(mesh: sdf.Mesh, label) -> None:
    assert mesh.is_closed(), label  # closed and consistently oriented
    mesh.check_manifold3d()
    assert mesh.volume > 0, label  # outward
    assert mesh.degenerate_faces() == 0, label
    crossing = self_intersections(mesh.vertices, mesh.faces)
    assert not len(crossing), (label, crossing[:5])


def test_guarantees_on_random_sharp_trees_lattices_and_blends():
    meshed = 0
    for seed in range(60):
        mesh = sdf.mesh(sdf.load(sharp_scene(seed)), 32, extractor="dual")
        if len(mesh.faces):
            meshed += 1
            _assert_guarantees(mesh, seed)
    assert meshed >= 50


@pytest.mark.parametrize("seed", [1, 2, 6, 14, 22])
def test_sparse_equals_dense(seed):
    node = sdf.load(sharp_scene(seed))
    dense, sparse = (sdf.mesh(node, 32, extractor="dual", method=m) for m in ("dense", "sparse"))
    assert len(sparse.faces)
    assert_same_mesh(dense, sparse)


def _distance_to_mesh(points: np.ndarray, mesh: sdf.Mesh, k: int = 24) -> np.ndarray:
    """Distance from each point to the mesh: the closest point on its k nearest faces (by
    centroid), from trimesh's point-triangle routine."""
    from scipy.spatial import cKDTree
    from trimesh.triangles import closest_point

    triangles = mesh.vertices[mesh.faces]
    _, nearest = cKDTree(triangles.mean(axis=1)).query(points, k=k)
    return np.min([np.linalg.norm(closest_point(triangles[nearest[:, j]], points) - points, axis=1)
                   for j in range(k)], axis=0)


def _box_corners(size, center):
    return np.asarray(center) + np.array(np.meshgrid(*[[-s / 2, s / 2] for s in size], indexing="ij")).reshape(3, -1).T


@pytest.mark.parametrize("resolution", [24, 48])
def test_box_corners_and_edges_are_sharp(resolution):
    """A box off the grid's samples: every corner has a vertex within 0.05 cells and the mesh
    every point of its edges is within 0.05 cells of the mesh (marching cubes: about a cell), and
    the volume is within 0.01 %."""
    size, center = [1.0, 0.8, 0.6], [0.013, -0.021, 0.037]
    node = sdf.load({"type": "box", "size": size, "center": center})
    mesh = sdf.mesh(node, resolution, extractor="dual")
    _assert_guarantees(mesh, "box")
    step = make_grid(*mesh_bounds(node, resolution), resolution).step
    corners = _box_corners(size, center)
    nearest = np.min(np.linalg.norm(mesh.vertices[None] - corners[:, None], axis=2), axis=1)
    assert np.all(nearest < 0.05 * step)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    points = np.concatenate([corners[i] + np.linspace(0, 1, 101)[:, None] * (corners[j] - corners[i])
                             for i, j in edges])
    assert np.all(_distance_to_mesh(points, mesh) < 0.05 * step)
    assert mesh.volume == pytest.approx(np.prod(size), rel=1e-4)


def test_rotated_box_corners_are_sharp():
    """Rotated, its corners still get vertices within 0.05 cells (its edges, where they pass
    through cells with no crossing, may stay up to about half a cell off: see the README)."""
    rotate = {"axis": [1, 2, 3], "angle": 30}
    node = sdf.load({"type": "transform", "rotate": rotate, "child": {"type": "box", "size": [1, 0.8, 0.6]}})
    mesh = sdf.mesh(node, 32, extractor="dual")
    _assert_guarantees(mesh, "rotated box")
    from scipy.spatial.transform import Rotation

    axis = np.array(rotate["axis"], float)
    matrix = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rotate["angle"])).as_matrix()
    corners = _box_corners([1, 0.8, 0.6], [0, 0, 0]) @ matrix.T
    step = make_grid(*mesh_bounds(node, 32), 32).step
    nearest = np.min(np.linalg.norm(mesh.vertices[None] - corners[:, None], axis=2), axis=1)
    assert np.all(nearest < 0.05 * step)


def test_s2_volume_against_manifold3ds_exact_csg():
    """The CSG part at 64: within 0.06 % of manifold3d's boolean of its exact primitives (marching
    cubes: about −0.9 %)."""
    import manifold3d

    request = json.loads(S2.read_text())
    node = sdf.load(request["scene"])
    cylinder = manifold3d.Manifold.cylinder(4.0, 0.5, 0.5, 512, True)
    exact = ((manifold3d.Manifold.cube([1.5] * 3, True) ^ manifold3d.Manifold.sphere(1.0, 512))
             - (cylinder + cylinder.rotate([90, 0, 0]) + cylinder.rotate([0, 90, 0]))).volume()
    dual = sdf.mesh(node, 64, request["bounds"], extractor="dual")
    marching = sdf.mesh(node, 64, request["bounds"])
    assert abs(dual.volume / exact - 1) < 6e-4
    assert abs(dual.volume / exact - 1) < abs(marching.volume / exact - 1) / 10


def test_caps_on_the_bounds_with_dual():
    lo, hi = np.array([-1.0, -0.7, -0.5]), np.array([1.0, 0.7, 0.5])
    mesh = sdf.mesh(sdf.load({"type": "gyroid", "period": 1}), 40, bounds={"min": lo.tolist(), "max": hi.tolist()},
                    extractor="dual")
    _assert_guarantees(mesh, "gyroid tile")
    assert np.all(mesh.vertices >= lo) and np.all(mesh.vertices <= hi)
    normals = np.cross(*(mesh.vertices[mesh.faces[:, k]] - mesh.vertices[mesh.faces[:, 0]] for k in (1, 2)))
    for axis in range(3):
        for side, value in ((-1, lo[axis]), (1, hi[axis])):
            flat = np.all(mesh.vertices[mesh.faces][:, :, axis] == value, axis=1)
            assert flat.sum() > 100 and np.all(np.sign(normals[flat, axis]) == side)


def test_exact_booleans_and_decimation_keep_working_with_dual():
    node = sdf.load(json.loads(S2.read_text())["scene"])
    mesh = sdf.mesh(node, 32, booleans="exact", decimate=0.5, extractor="dual")
    assert mesh.is_closed()
    mesh.check_manifold3d()


def test_an_unknown_extractor_is_named():
    with pytest.raises(ValueError, match="extractor must be one of marching_cubes, dual, got 'dc'"):
        MeshSettings(extractor="dc")


def test_a_surface_that_fails_its_checks_comes_from_marching_cubes(monkeypatch):
    """Never seen, but if undoing flips and fans could not remove a crossing, the mesh would be
    marching cubes' (a warning is logged), not an error and not a crossing mesh."""
    from sdf.mesh import dual

    def fail(*args, **kwargs):
        raise dual.NoDualSurface("forced")

    monkeypatch.setattr(dual, "mesh_dual", fail)
    node = sdf.load({"type": "box", "size": [1, 1, 1]})
    assert_same_mesh(sdf.mesh(node, 16, extractor="dual"), sdf.mesh(node, 16))


def _turned_faces(node, mesh: sdf.Mesh) -> int:
    """Faces whose normal (cross product) points against the field's gradient at their centroid:
    folds, which the exact crossing test lets pass (they cross nothing) but shading shows."""
    from sdf.eval.gradient import gradient

    corners = mesh.vertices[mesh.faces]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return int((np.einsum("ij,ij->i", normal, gradient(node, corners.mean(axis=1))) < 0).sum())


@pytest.mark.parametrize("resolution", [24, 32, 48, 64])
def test_no_face_of_a_sphere_turns_against_the_field(resolution):
    """Before: 192, 168, 960 and 624 of them (1 %), where a patch vertex sat clamped on its cell's
    box away from its patch (its mass point taken from its neighbours' crossings, or the patch a
    corner cut thinner than the box's margin)."""
    node = sdf.nodes.Sphere(radius=1.0)
    mesh = sdf.mesh(node, resolution, extractor="dual")
    assert len(mesh.faces) and _turned_faces(node, mesh) == 0


@pytest.mark.parametrize("resolution", [32, 64])
def test_no_face_of_sharp_csg_turns_against_the_field(resolution):
    """S2 (before: 720 and 2,304 of them, 4 %), where the patch vertices beside its sharp edges
    sat clamped on their boxes, pulled towards the edge by their neighbours' crossings."""
    request = json.loads(S2.read_text())
    node = sdf.load(request["scene"])
    mesh = sdf.mesh(node, resolution, request["bounds"], extractor="dual")
    assert len(mesh.faces) and _turned_faces(node, mesh) == 0


def test_simplify_keeps_few_triangles_on_flat_faces_and_every_guarantee():
    """S2 at 64: simplify 0.1 keeps under a sixth of marching cubes' triangles (13 %), within
    0.2 % of the unsimplified volume (+0.17 %, where a tolerance of 0.1 cells over S2's area
    allows 4 %: since the dual mesh's folds went, manifold3d collapses more, where 23 % of the
    triangles had stayed within +0.05 %; at 128 both are +0.05 %), its vertices a subset of the
    dual mesh's (sharp edges stay), and every guarantee; a box becomes a handful of triangles."""
    request = json.loads(S2.read_text())
    node = sdf.load(request["scene"])
    full = sdf.mesh(node, 64, request["bounds"], extractor="dual")
    light = sdf.mesh(node, 64, request["bounds"], extractor="dual", simplify=0.1)
    marching = sdf.mesh(node, 64, request["bounds"])
    _assert_guarantees(light, "simplified S2")
    assert len(light.faces) < len(marching.faces) / 6
    assert abs(light.volume / full.volume - 1) < 2e-3
    kept = {tuple(v) for v in full.vertices.tolist()}
    assert all(tuple(v) in kept for v in light.vertices.tolist())
    box = sdf.mesh(sdf.load({"type": "box", "size": [1, 0.8, 0.6], "center": [0.013, -0.021, 0.037]}), 32,
                   extractor="dual", simplify=0.05)
    _assert_guarantees(box, "simplified box")
    assert len(box.faces) <= 100 and box.volume == pytest.approx(0.48, rel=1e-4)


def test_simplify_is_checked():
    with pytest.raises(ValueError, match="simplify 0.1 needs extractor 'dual'"):
        MeshSettings(simplify=0.1)
    with pytest.raises(ValueError, match="simplify must be a tolerance in cells ≥ 0, got -1"):
        MeshSettings(extractor="dual", simplify=-1)
