"""Mesh measures against analytic values and hand-broken meshes."""

import json
import math

import meshkit
import numpy as np
import pytest

from sdf.mesh.indexed import Mesh


@pytest.fixture(scope="module")
def sphere():
    return meshkit.sphere(radius=1.0, n=40)


@pytest.fixture(scope="module")
def torus():
    return meshkit.torus(major=1.0, minor=0.35, n=48)


def _with_faces(mesh: Mesh, faces) -> Mesh:
    return Mesh(mesh.vertices, faces, mesh.normals)


def test_sphere_volume_and_area(sphere):
    assert sphere.volume == pytest.approx(4 / 3 * math.pi, rel=0.01)
    assert sphere.area == pytest.approx(4 * math.pi, rel=0.01)


def test_sphere_topology(sphere):
    assert sphere.euler_characteristic == 2
    assert sphere.genus == 0
    assert sphere.components == 1
    assert sphere.is_closed()
    assert sphere.degenerate_faces() == 0


def test_torus_topology_and_volume(torus):
    assert torus.euler_characteristic == 0
    assert torus.genus == 1
    assert torus.is_closed()
    assert torus.volume == pytest.approx(2 * math.pi**2 * 1.0 * 0.35**2, rel=0.01)


def test_volume_is_negative_when_inside_out(sphere):
    flipped = _with_faces(sphere, sphere.faces[:, ::-1])
    assert flipped.volume == pytest.approx(-sphere.volume)
    assert flipped.is_closed()  # consistently oriented, just inward


def test_translated_sphere_keeps_volume():
    moved = meshkit.sphere(radius=0.5, center=(3.0, -2.0, 1.0), n=24)
    assert moved.volume == pytest.approx(4 / 3 * math.pi * 0.125, rel=0.01)
    lo, hi = moved.bounds
    np.testing.assert_allclose(lo, [2.5, -2.5, 0.5], atol=1e-3)
    np.testing.assert_allclose(hi, [3.5, -1.5, 1.5], atol=1e-3)


def test_icosphere_is_closed():
    ico = meshkit.icosphere(subdivisions=2)
    assert ico.is_closed() and ico.euler_characteristic == 2 and ico.genus == 0
    ico.check_manifold3d()


def test_face_removed_is_not_closed(sphere):
    assert not _with_faces(sphere, sphere.faces[1:]).is_closed()


def test_face_flipped_is_not_closed(sphere):
    faces = sphere.faces.copy()
    faces[7] = faces[7, ::-1]
    assert not _with_faces(sphere, faces).is_closed()


def test_duplicated_face_is_not_closed(sphere):
    assert not _with_faces(sphere, np.vstack([sphere.faces, sphere.faces[:1]])).is_closed()


def test_degenerate_faces_are_counted(sphere):
    v = np.vstack([sphere.vertices, [[5, 0, 0], [6, 0, 0], [7, 0, 0]]])
    n = len(sphere.vertices)
    extra = [[0, 0, 1], [2, 3, 3], [n, n + 1, n + 2]]  # two repeated indices, one collinear
    mesh = Mesh(v, np.vstack([sphere.faces, extra]), np.vstack([sphere.normals, np.eye(3)]))
    assert mesh.degenerate_faces() == 3


def test_manifold3d_accepts_sphere_and_rejects_open_mesh(sphere):
    sphere.check_manifold3d()
    assert sphere.to_manifold().volume() == pytest.approx(sphere.volume, rel=1e-5)
    with pytest.raises(ValueError, match="NotManifold"):
        _with_faces(sphere, sphere.faces[1:]).check_manifold3d()


def test_two_disjoint_spheres():
    a = meshkit.sphere(radius=0.5, center=(-1, 0, 0), n=20)
    b = meshkit.sphere(radius=0.5, center=(1, 0, 0), n=20)
    both = meshkit.union(a, b)
    assert both.components == 2
    assert both.euler_characteristic == 4
    assert both.genus == 0
    assert both.volume == pytest.approx(a.volume + b.volume)


def test_report(torus):
    report = torus.report()
    json.dumps(report, allow_nan=False)
    assert report["vertices"] == len(torus.vertices)
    assert report["triangles"] == len(torus.faces)
    assert report["closed"] is True
    assert report["genus"] == 1 and report["components"] == 1
    assert 0 < report["min_edge_length"] <= report["max_edge_length"]
    assert report["bounds"]["max"][2] == pytest.approx(0.35, abs=1e-3)


def test_empty_mesh():
    empty = Mesh.empty()
    assert empty.vertices.shape == (0, 3) and empty.faces.shape == (0, 3)
    assert empty.volume == 0 and empty.area == 0
    assert empty.components == 0 and empty.euler_characteristic == 0
    assert not empty.is_closed()
    assert empty.degenerate_faces() == 0
    json.dumps(empty.report(), allow_nan=False)


def test_dtypes_and_validation():
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [[0, 0, 1]] * 3)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    with pytest.raises(ValueError, match="normals"):
        Mesh(mesh.vertices, mesh.faces, mesh.normals[:2])
    with pytest.raises(ValueError, match="face indices"):
        Mesh(mesh.vertices, [[0, 1, 3]], mesh.normals)
