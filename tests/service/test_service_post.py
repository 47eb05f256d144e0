"""decimate and smooth on /v1/mesh and /v1/jobs, in process (the shared client: 1 worker, max
resolution 64): the files read back by trimesh are closed, of the right size and volume."""

from __future__ import annotations

import io

import pytest
import trimesh

from test_service_jobs import job_and_direct

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}
CSG = {"type": "difference", "children": [{"type": "box", "size": [2, 2, 2]},
                                          {"type": "sphere", "radius": 1.2}]}


def _read(r) -> trimesh.Trimesh:
    return trimesh.load(io.BytesIO(r.content), file_type="ply", force="mesh", process=False)


def _mesh(client, **body):
    r = client.post("/v1/mesh", json={"scene": TORUS, "resolution": 48, "format": "ply", **body})
    assert r.status_code == 200, r.text
    return r


def test_decimate_keeps_a_tenth_closed_and_of_the_same_volume(client):
    plain, reduced = _mesh(client), _mesh(client, decimate=0.1)
    full, small = _read(plain), _read(reduced)
    assert len(small.faces) == int(reduced.headers["x-mesh-triangles"])
    assert len(small.faces) == pytest.approx(0.1 * len(full.faces), rel=0.02)
    assert small.is_watertight and small.is_winding_consistent and small.euler_number == 0  # a torus
    assert small.volume == pytest.approx(full.volume, rel=0.01)
    assert float(reduced.headers["x-mesh-volume"]) == pytest.approx(small.volume, rel=1e-5)
    assert float(reduced.headers["x-mesh-area"]) == pytest.approx(small.area, rel=1e-5)
    assert reduced.headers["etag"] != plain.headers["etag"]
    assert "post;dur=" in reduced.headers["server-timing"]


def test_decimate_1_and_smooth_0_are_the_plain_mesh(client):
    plain = _mesh(client)
    same = _mesh(client, decimate=1, smooth=0)
    assert same.headers["etag"] == plain.headers["etag"] and same.content == plain.content


def test_smooth_keeps_the_volume_and_moves_the_surface(client):
    plain, smoothed = _mesh(client), _mesh(client, smooth=10)
    full, soft = _read(plain), _read(smoothed)
    assert len(soft.faces) == len(full.faces) and soft.is_watertight
    assert soft.volume == pytest.approx(full.volume, rel=1e-6)
    assert abs(soft.vertices - full.vertices).max() > 1e-4  # it did move


def test_smooth_past_the_limit_is_413(client):
    r = client.post("/v1/mesh", json={"scene": TORUS, "resolution": 16, "smooth": 101})
    assert r.status_code == 413, r.text
    problem = r.json()
    assert problem["limit"] == "max_smooth_iterations" and problem["limit_value"] == 100
    assert problem["setting"] == "SDF_MAX_SMOOTH_ITERATIONS"
    assert problem["errors"][0]["pointer"] == "/smooth"


def test_exact_booleans_can_be_decimated(client):
    r = client.post("/v1/mesh", json={"scene": CSG, "resolution": 32, "format": "ply",
                                      "booleans": "exact", "decimate": 0.2})
    assert r.status_code == 200, r.text
    mesh = _read(r)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


def test_a_decimated_job_matches_the_direct_answer(client):
    body = {"scene": TORUS, "resolution": 32, "format": "ply", "decimate": 0.25, "smooth": 3}
    result, direct = job_and_direct(client, body)
    assert result.content == direct.content and result.headers["etag"] == direct.headers["etag"]
    assert result.headers["x-mesh-volume"] == direct.headers["x-mesh-volume"]
