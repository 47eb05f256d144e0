"""POST /v1/verify (booleans cross-checked against manifold3d) and booleans "exact" on /v1/mesh
and /v1/jobs, in process (the shared client: 1 worker, max resolution 64)."""

from __future__ import annotations

import io
import json

import pytest
import trimesh
from test_service_jobs import job_and_direct

from sdf.bench import DEFAULT_SCENES

SPHERE = {"type": "sphere", "radius": 1}
CSG = {"type": "intersection", "children": [
    {"type": "difference", "children": [{"type": "box", "size": [2, 2, 2]}, {"type": "sphere", "radius": 1.25}]},
    {"type": "union", "children": [
        {"type": "cylinder", "radius": 0.9, "height": 3},
        {"type": "transform", "translate": [0.5, 0, 0], "child": {"type": "sphere", "radius": 0.6}}]}]}


def s2() -> dict:
    return json.loads((DEFAULT_SCENES / "S2_csg.json").read_text())


def s2_reference_volume(segments: int = 256) -> float:
    """The S2 solid built by manifold3d from its own primitives."""
    import manifold3d

    cylinder = manifold3d.Manifold.cylinder(4.0, 0.5, 0.5, segments, True)
    solid = ((manifold3d.Manifold.cube([1.5] * 3, True) ^ manifold3d.Manifold.sphere(1.0, segments))
             - (cylinder + cylinder.rotate([90, 0, 0]) + cylinder.rotate([0, 90, 0])))
    return solid.volume()


def verify(client, body):
    return client.post("/v1/verify", json=body)


def test_verify_a_csg_scene_every_boolean_agrees(client):
    r = verify(client, {"scene": CSG, "resolution": 40})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json"
    report = r.json()
    assert report["resolution"] == 40
    assert [e["pointer"] for e in report["booleans"]] == ["/scene", "/scene/children/0", "/scene/children/1"]
    assert [e["type"] for e in report["booleans"]] == ["intersection", "difference", "union"]
    assert report["checked"] == 3 and report["agrees"] is True
    for entry in report["booleans"]:
        assert entry["comparable"] is True and entry["agrees"] is True, entry
        assert entry["field_volume"] > 0 and entry["exact_volume"] > 0
        assert entry["distance"]["p99"] <= entry["tolerance"]["distance"]
        assert entry["symmetric_difference_volume"] <= entry["tolerance"]["volume"]
    again = verify(client, {"resolution": 40, "scene": CSG})
    assert again.headers["x-cache"] == "hit" and again.json() == report


def test_verify_default_resolution_is_capped_by_the_server_limit(client):
    r = verify(client, {"scene": {"type": "union", "children": [SPHERE, {"type": "box", "size": [1, 1, 3]}]}})
    assert r.status_code == 200, r.text
    assert r.json()["resolution"] == 64


def test_smooth_union_is_reported_not_comparable(client):
    scene = {"type": "union", "smooth": 0.2, "children": [
        SPHERE, {"type": "difference", "children": [{"type": "box", "size": [1, 1, 1]}, SPHERE]}]}
    r = verify(client, {"scene": scene, "resolution": 32})
    assert r.status_code == 200, r.text
    report = r.json()
    smooth, sharp = report["booleans"]
    assert smooth["pointer"] == "/scene" and smooth["comparable"] is False and smooth["agrees"] is None
    assert "smooth" in smooth["reason"]
    assert sharp["pointer"] == "/scene/children/1" and sharp["comparable"] is True
    assert report["checked"] == 1


def test_verify_bad_scene_is_422_with_a_pointer(client):
    scene = {"type": "union", "children": [SPHERE, {"type": "sphere", "radius": -1}]}
    r = verify(client, {"scene": scene, "resolution": 16})
    assert r.status_code == 422
    assert r.headers["content-type"] == "application/problem+json"
    assert "/scene/children/1/radius" in [e["pointer"] for e in r.json()["errors"]]
    r = verify(client, {"scene": SPHERE, "resolution": 16, "format": "stl"})
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/format"


def test_verify_over_the_resolution_limit_is_413(client):
    r = verify(client, {"scene": SPHERE, "resolution": 65})
    assert r.status_code == 413
    problem = r.json()
    assert problem["limit"] == "max_resolution" and problem["limit_value"] == 64
    assert problem["setting"] == "SDF_MAX_RESOLUTION"


def _read(r) -> trimesh.Trimesh:
    return trimesh.load(io.BytesIO(r.content), file_type="stl", force="mesh")


def test_exact_booleans_on_the_s2_scene(client):
    request = s2()
    body = {"scene": request["scene"], "bounds": request["bounds"], "resolution": 48, "format": "stl"}
    field = client.post("/v1/mesh", json=body)
    exact = client.post("/v1/mesh", json={**body, "booleans": "exact"})
    assert field.status_code == exact.status_code == 200, exact.text
    assert exact.headers["etag"] != field.headers["etag"]
    assert exact.content != field.content
    field_mesh, exact_mesh = _read(field), _read(exact)
    assert exact_mesh.is_watertight and exact_mesh.is_winding_consistent
    # the field mesh rounds the sharp edges: ~1 % under at resolution 48; the exact one is ~0.1 %
    # off manifold3d's own CSG of the same solids
    reference = s2_reference_volume()
    assert exact_mesh.volume == pytest.approx(reference, rel=0.005)
    assert exact_mesh.volume == pytest.approx(field_mesh.volume, rel=0.02)
    assert abs(exact_mesh.volume - reference) < abs(field_mesh.volume - reference)
    assert int(exact.headers["x-mesh-triangles"]) == len(exact_mesh.faces)
    again = client.post("/v1/mesh", json={**body, "booleans": "exact"})
    assert again.headers["etag"] == exact.headers["etag"] and again.headers["x-cache"] == "hit"


def test_exact_booleans_as_a_job_match_the_direct_answer(client):
    body = {"scene": CSG, "resolution": 32, "format": "ply", "booleans": "exact"}
    result, direct = job_and_direct(client, body)
    assert result.headers["etag"] == direct.headers["etag"]
    assert result.content == direct.content
