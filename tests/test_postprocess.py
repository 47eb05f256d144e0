"""sdf.post: decimation to 10 % on every example and benchmark scene keeps the mesh closed,
manifold (manifold3d), of the same genus and components and within 1 % of its volume; smoothing
keeps the volume and lowers the roughness; the mesh report against analytic values."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import sdf
import sdf.post.decimators as dec
from sdf.bench import DEFAULT_SCENES
from sdf.mesh.grid import make_grid, mesh_bounds
from sdf.mesh.indexed import Mesh
from sdf.post import decimate, postprocess, smooth
from sdf.post.volume import vertex_normals

ROOT = Path(__file__).parent.parent
EXAMPLES = sorted((ROOT / "openapi" / "examples").glob("*.json"))
BENCH = sorted(DEFAULT_SCENES.glob("S*.json"))
RESOLUTION = 48  # the examples' own is 64: 48 keeps this file at a few seconds
SPHERE = {"type": "sphere", "radius": 1}
TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


def _roughness(mesh: Mesh) -> float:
    """Mean 1 − cos of the angle between the normals of the two faces at each edge."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    face = np.repeat(np.arange(len(mesh.faces)), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort(key.T)
    pairs = face[order].reshape(-1, 2)  # closed mesh: every edge twice, adjacent after sorting
    return float(np.mean(1 - np.einsum("ij,ij->i", n[pairs[:, 0]], n[pairs[:, 1]])))


def _field_deviation(node, mesh: Mesh, step: float) -> float:
    """Mean |f| at face centroids, in grid steps: how far the surface strays from the zero set."""
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    return float(np.mean(np.abs(sdf.evaluate(node, centroids)))) / step


def _load(path: Path):
    body = json.loads(path.read_text())
    return sdf.load(body["scene"]), body.get("bounds")


@pytest.mark.parametrize("path", EXAMPLES + BENCH, ids=[p.stem for p in EXAMPLES + BENCH])
def test_decimate_to_a_tenth_keeps_the_mesh_sound(path):
    node, box = _load(path)
    grid = make_grid(*mesh_bounds(node, RESOLUTION, box), RESOLUTION)
    full = sdf.mesh(node, resolution=RESOLUTION, bounds=box)
    small = decimate(full, 0.1, node=node, eps=grid.normal_eps)
    assert len(small.faces) == pytest.approx(0.1 * len(full.faces), rel=0.02, abs=2)
    assert small.is_closed(), "each directed edge once, and its reverse once"
    small.check_manifold3d()
    assert (small.genus, small.components) == (full.genus, full.components)
    assert small.degenerate_faces() == 0
    assert abs(small.volume / full.volume - 1) < 0.01
    np.testing.assert_allclose(np.linalg.norm(small.normals, axis=1), 1.0, rtol=1e-9)
    # still the same surface: the mean distance from the field's zero set grows by under h/4
    assert _field_deviation(node, small, grid.step) < _field_deviation(node, full, grid.step) + 0.25


def test_sdf_mesh_decimate_is_decimate_with_field_normals():
    node = sdf.load(TORUS)
    grid = make_grid(*mesh_bounds(node, 40), 40)
    direct = decimate(sdf.mesh(node, resolution=40), 0.1, node=node, eps=grid.normal_eps)
    option = sdf.mesh(node, resolution=40, decimate=0.1)
    np.testing.assert_array_equal(option.faces, direct.faces)
    np.testing.assert_allclose(option.normals, direct.normals)
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", option.normals, vertex_normals(
        option.vertices, option.faces)), -1, 1))).mean() < 10  # field and mesh normals agree


@pytest.fixture(scope="module")
def torus():
    return sdf.mesh(sdf.load(TORUS), resolution=48)


def test_decimate_without_the_field_takes_normals_from_the_mesh(torus):
    small = decimate(torus, 0.2)
    assert small.is_closed() and small.genus == 1
    np.testing.assert_allclose(small.normals, vertex_normals(small.vertices, small.faces))
    # outward: away from the tube's centre circle
    rho = np.hypot(small.vertices[:, 0], small.vertices[:, 1])
    ring = np.stack([small.vertices[:, 0] / rho, small.vertices[:, 1] / rho, 0 * rho], axis=1)
    assert np.all(np.einsum("ij,ij->i", small.normals, small.vertices - ring) > 0)


def test_decimate_1_is_the_mesh_itself(torus):
    assert decimate(torus, 1) is torus and postprocess(torus) is torus


def test_a_broken_decimator_result_is_never_returned(torus, monkeypatch):
    def pinched(vertices, faces, target):  # flips one triangle: not closed any more
        out = faces[: max(target, 4)].copy()
        out[0] = out[0, ::-1]
        return vertices, out

    monkeypatch.setattr(dec, "DECIMATORS", {"broken": pinched, **dec.DECIMATORS})
    mesh, name = dec.collapse(torus, len(torus.faces) // 10)
    assert name == "pymeshlab" and mesh.is_closed()
    monkeypatch.setattr(dec, "DECIMATORS", {"broken": pinched})
    assert dec.collapse(torus, len(torus.faces) // 10) == (torus, "none")
    assert decimate(torus, 0.1) is torus


@pytest.mark.parametrize("name", ["fast-simplification", "manifold3d"])
def test_fallback_decimators_are_checked_too(torus, name):
    vertices, faces = dec.DECIMATORS[name](torus.vertices, torus.faces, len(torus.faces) // 4)
    candidate = Mesh(*dec._compact(vertices, faces), np.zeros((len(np.unique(faces)), 3)))
    assert dec.sound(candidate, torus) == (candidate.is_closed() and candidate.genus == 1)


def test_smooth_keeps_the_volume_and_lowers_the_roughness():
    base = sdf.mesh(sdf.load(SPHERE), resolution=32)
    rng = np.random.default_rng(5)
    noisy_v = base.vertices * (1 + 0.02 * rng.standard_normal((len(base.vertices), 1)))
    noisy = Mesh(noisy_v, base.faces, base.normals)
    soft = smooth(noisy, 20)
    assert soft.is_closed() and np.array_equal(soft.faces, noisy.faces)
    soft.check_manifold3d()
    assert soft.volume == pytest.approx(noisy.volume, rel=1e-8)
    assert _roughness(soft) < 0.3 * _roughness(noisy)
    radius = np.linalg.norm(soft.vertices, axis=1)
    assert radius.std() < 0.5 * np.linalg.norm(noisy.vertices, axis=1).std()  # rounder again


def test_smooth_brings_a_noisy_torus_back_towards_the_true_surface(torus):
    node = sdf.load(TORUS)
    rng = np.random.default_rng(7)
    noisy = Mesh(torus.vertices + 0.01 * rng.standard_normal(torus.vertices.shape), torus.faces,
                 torus.normals)
    soft = smooth(noisy, 20)
    assert soft.volume == pytest.approx(noisy.volume, rel=1e-8)
    assert soft.genus == 1 and soft.is_closed()
    off = [float(np.mean(np.abs(sdf.evaluate(node, m.vertices)))) for m in (noisy, soft)]
    assert off[1] < 0.5 * off[0]
    assert _roughness(soft) < 0.5 * _roughness(noisy)


def test_smooth_then_decimate():
    node = sdf.load(TORUS)
    out = sdf.mesh(node, resolution=48, smooth=5, decimate=0.1)
    plain = sdf.mesh(node, resolution=48)
    assert out.is_closed() and out.genus == 1
    assert len(out.faces) == pytest.approx(0.1 * len(plain.faces), rel=0.02)
    assert out.volume == pytest.approx(plain.volume, rel=1e-6)


@pytest.mark.parametrize("kw, words", [
    ({"decimate": 0}, "decimate"), ({"decimate": 1.5}, "decimate"), ({"decimate": float("nan")}, "decimate"),
    ({"decimate": "0.5"}, "decimate"), ({"smooth": -1}, "smooth"), ({"smooth": 2.5}, "smooth"),
    ({"smooth": True}, "smooth"),
])
def test_bad_options_are_value_errors_naming_the_value(kw, words):
    with pytest.raises(ValueError, match=words):
        sdf.mesh(sdf.load(SPHERE), resolution=8, **kw)


# --- the report -------------------------------------------------------------------------------


def test_report_of_a_sphere_against_analytic_values():
    mesh = sdf.mesh(sdf.load(SPHERE), resolution=64)
    report = mesh.report()
    json.dumps(report, allow_nan=False)
    assert report["area"] == pytest.approx(4 * np.pi, rel=0.01)
    assert report["volume"] == pytest.approx(4 / 3 * np.pi, rel=0.01)
    assert (report["genus"], report["components"], report["closed"], report["manifold"]) == (0, 1, True, True)
    np.testing.assert_allclose(report["bounds"]["min"], -1, atol=0.01)
    np.testing.assert_allclose(report["bounds"]["max"], 1, atol=0.01)
    step = 2.2 / 64  # about: the bounds carry a margin of a few cells
    assert 0 < report["min_edge_length"] < report["max_edge_length"] < 2 * step


def test_report_of_a_torus_and_of_two_spheres():
    torus = sdf.mesh(sdf.load(TORUS), resolution=48).report()
    assert torus["genus"] == 1 and torus["components"] == 1
    assert torus["volume"] == pytest.approx(2 * np.pi**2 * 1 * 0.3**2, rel=0.02)
    two = sdf.load({"type": "union", "children": [{**SPHERE, "center": [-2, 0, 0]}, {**SPHERE, "center": [2, 0, 0]}]})
    report = sdf.mesh(two, resolution=64, decimate=0.1).report()
    assert report["components"] == 2 and report["genus"] == 0 and report["manifold"]
    assert report["volume"] == pytest.approx(2 * 4 / 3 * np.pi, rel=0.02)


def test_report_of_a_decimated_mesh_matches_trimesh(torus):
    small = decimate(torus, 0.1)
    check = trimesh.Trimesh(small.vertices, small.faces, process=False)
    report = small.report()
    assert report["area"] == pytest.approx(check.area) and report["volume"] == pytest.approx(check.volume)
    assert check.is_watertight and check.euler_number == report["euler_characteristic"]
    np.testing.assert_allclose(report["max_edge_length"], check.edges_unique_length.max())


# --- the command line ---------------------------------------------------------------------------


def test_cli_decimate_and_smooth(tmp_path):
    scene = tmp_path / "torus.json"
    scene.write_text(json.dumps({"scene": TORUS, "resolution": 40, "decimate": 0.5}))
    full, half, tenth = (tmp_path / f"{n}.ply" for n in ("full", "half", "tenth"))
    run = [sys.executable, "-m", "sdf", "mesh", str(scene), "-q"]
    env = {"PYTHONPATH": str(ROOT)}
    subprocess.run(run + ["-o", str(full), "--decimate", "1"], check=True, env=env, cwd=tmp_path)
    subprocess.run(run + ["-o", str(half)], check=True, env=env, cwd=tmp_path)  # from the request
    subprocess.run(run + ["-o", str(tenth), "--decimate", "0.1", "--smooth", "3"], check=True, env=env,
                   cwd=tmp_path)
    meshes = [trimesh.load(p, process=False) for p in (full, half, tenth)]
    counts = [len(m.faces) for m in meshes]
    assert counts[1] == pytest.approx(counts[0] / 2, rel=0.02)
    assert counts[2] == pytest.approx(counts[0] / 10, rel=0.02)
    assert all(m.is_watertight for m in meshes)
    bad = subprocess.run(run + ["-o", str(full), "--decimate", "1.5"], env=env, cwd=tmp_path,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "decimate" in bad.stderr
