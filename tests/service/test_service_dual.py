"""``extractor`` on /v1/mesh, jobs and the CLI (SPEC 6.4): dual meshes come back sharp and sound."""

from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys
import time

import pytest
import trimesh

import sdf
from sdf.mesh.budget import sparse_peak_bytes
from service.models import MeshRequest
from service.problems import Problem
from service.scenes import check_memory, plan_mesh
from service.settings import Settings

BOX = {"type": "box", "size": [1.0, 0.8, 0.6], "center": [0.013, -0.021, 0.037]}


def _box_of(data: bytes) -> trimesh.Trimesh:
    return trimesh.load(io.BytesIO(data), file_type="stl", force="mesh")


def test_mesh_with_dual_is_a_sharp_closed_box(client):
    r = client.post("/v1/mesh", json={"scene": BOX, "resolution": 24, "format": "stl", "extractor": "dual"})
    assert r.status_code == 200, r.text
    mesh = _box_of(r.content)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert abs(mesh.volume / 0.48 - 1) < 1e-4  # marching cubes at 24: about -1.4 %
    marching = _box_of(client.post("/v1/mesh", json={"scene": BOX, "resolution": 24, "format": "stl"}).content)
    assert abs(marching.volume / 0.48 - 1) > 5e-3
    assert r.headers["etag"] != client.post("/v1/mesh", json={"scene": BOX, "resolution": 24,
                                                              "format": "stl"}).headers["etag"]


def test_an_unknown_extractor_is_a_422_at_its_pointer(client):
    r = client.post("/v1/mesh", json={"scene": BOX, "extractor": "dc"})
    assert r.status_code == 422
    assert [e["pointer"] for e in r.json()["errors"]] == ["/extractor"]


def test_jobs_take_the_extractor(client):
    r = client.post("/v1/jobs", json={"scene": BOX, "resolution": 16, "format": "stl", "extractor": "dual"})
    assert r.status_code == 202, r.text
    job = r.json()["id"]
    for _ in range(200):
        status = client.get(f"/v1/jobs/{job}").json()["status"]
        if status in ("done", "failed"):
            break
        time.sleep(0.05)
    assert status == "done"
    mesh = _box_of(client.get(f"/v1/jobs/{job}/result").content)
    assert abs(mesh.volume / 0.48 - 1) < 1e-3  # marching cubes at 16: about -2 %


def test_the_command_line_takes_the_extractor(tmp_path):
    request = tmp_path / "box.json"
    request.write_text(json.dumps({"scene": BOX, "resolution": 16, "extractor": "dual"}))
    out = tmp_path / "box.stl"
    subprocess.run([sys.executable, "-m", "sdf", "mesh", str(request), "-o", str(out), "-q"], check=True)
    assert abs(_box_of(out.read_bytes()).volume / 0.48 - 1) < 1e-3
    subprocess.run([sys.executable, "-m", "sdf", "mesh", str(request), "-o", str(out), "-q",
                    "--extractor", "marching_cubes"], check=True)
    assert abs(_box_of(out.read_bytes()).volume / 0.48 - 1) > 5e-3


def test_simplify_through_the_service(client):
    full = client.post("/v1/mesh", json={"scene": BOX, "resolution": 24, "format": "stl", "extractor": "dual"})
    light = client.post("/v1/mesh", json={"scene": BOX, "resolution": 24, "format": "stl", "extractor": "dual",
                                          "simplify": 0.1})
    assert light.status_code == 200, light.text
    assert int(light.headers["x-mesh-triangles"]) < int(full.headers["x-mesh-triangles"]) / 10
    assert abs(_box_of(light.content).volume / 0.48 - 1) < 1e-3
    r = client.post("/v1/mesh", json={"scene": BOX, "simplify": 0.1})
    assert r.status_code == 422
    assert [e["pointer"] for e in r.json()["errors"]] == ["/simplify"]
    r = client.post("/v1/mesh", json={"scene": BOX, "extractor": "dual", "simplify": -1})
    assert r.status_code == 422 and [e["pointer"] for e in r.json()["errors"]] == ["/simplify"]


CUT = {"type": "difference", "children": [{"type": "box", "size": [1.0, 0.8, 0.6], "center": [0.013, -0.021, 0.037]},
                                          {"type": "sphere", "radius": 0.45, "center": [0.5, 0.4, 0.3]}]}
RENDER = {"scene": BOX, "resolution": 16, "width": 64, "height": 48}


def test_render_takes_the_extractor_and_simplify_as_mesh_does(client):
    """Both values, each its own picture (ETag) from its own mesh; simplify needs dual."""
    answers = {name: client.post("/v1/render", json={**RENDER, **extra}) for name, extra in (
        ("default", {}), ("marching_cubes", {"extractor": "marching_cubes"}), ("dual", {"extractor": "dual"}),
        ("simplified", {"extractor": "dual", "simplify": 0.1}))}
    for name, r in answers.items():
        assert r.status_code == 200 and r.headers["content-type"] == "image/png", (name, r.text)
    triangles = {name: int(r.headers["x-mesh-triangles"]) for name, r in answers.items()}
    assert answers["default"].headers["etag"] == answers["marching_cubes"].headers["etag"]  # the default
    assert len({answers[k].headers["etag"] for k in ("default", "dual", "simplified")}) == 3
    mesh = {k: client.post("/v1/mesh", json={"scene": BOX, "resolution": 16, "format": "stl", **extra})
            for k, extra in (("marching_cubes", {}), ("dual", {"extractor": "dual"}))}
    for k, r in mesh.items():  # the picture's mesh is /v1/mesh's
        assert triangles[k] == int(r.headers["x-mesh-triangles"])
    assert triangles["dual"] > triangles["marching_cubes"] and triangles["simplified"] < triangles["dual"] / 10


@pytest.mark.parametrize("route", ["/v1/mesh", "/v1/render", "/v1/verify"])
def test_a_bad_extractor_is_the_same_422_everywhere_naming_the_value(client, route):
    r = client.post(route, json={"scene": BOX, "extractor": "dc"})
    assert r.status_code == 422
    (error,) = r.json()["errors"]
    assert error["pointer"] == "/extractor" and error["kind"] == "literal_error"
    assert "'dc'" in error["message"] and "'dual'" in error["message"], error


@pytest.mark.parametrize("route", ["/v1/mesh", "/v1/render"])
def test_simplify_is_checked_the_same_on_mesh_and_render(client, route):
    for body, message in (({"simplify": 0.1}, "needs extractor 'dual'"),
                          ({"extractor": "dual", "simplify": -1}, "(got -1)")):
        r = client.post(route, json={"scene": BOX, **body})
        assert r.status_code == 422
        assert [(e["pointer"], message in e["message"]) for e in r.json()["errors"]] == [("/simplify", True)], r.text


def test_verify_takes_the_extractor_and_agrees_with_both(client):
    reports = {}
    for extractor in ("marching_cubes", "dual"):
        r = client.post("/v1/verify", json={"scene": CUT, "resolution": 24, "extractor": extractor})
        assert r.status_code == 200, r.text
        reports[extractor] = r.json()
        assert reports[extractor]["checked"] == 1 and reports[extractor]["agrees"] is True, r.text
    dual, marching = reports["dual"]["booleans"][0], reports["marching_cubes"]["booleans"][0]
    assert dual["relative_difference"] < marching["relative_difference"]  # sharp meshes of both sides
    default = client.post("/v1/verify", json={"scene": CUT, "resolution": 24}).json()
    assert default == reports["marching_cubes"]
    r = client.post("/v1/verify", json={"scene": CUT, "extractor": "dual", "simplify": 0.1})
    assert r.status_code == 422 and [e["pointer"] for e in r.json()["errors"]] == ["/simplify"]


def test_the_memory_estimate_counts_dual_and_holds_with_a_cluster():
    """Under a ceiling that marching cubes' estimate fits, dual's (12× a crossing cell) is a 413, also
    with a Dask scheduler: dual's pass after the blocks runs in the worker itself."""
    node = sdf.load(BOX)
    ceiling = (sparse_peak_bytes(node, 64) + sparse_peak_bytes(node, 64, extractor="dual")) // 2
    settings = Settings(worker_memory_bytes=ceiling, max_resolution=64, dask_scheduler="tcp://127.0.0.1:9",
                        dask_min_resolution=32)
    check_memory(node, 64, None, settings)
    with pytest.raises(Problem) as refused:
        check_memory(node, 64, None, settings, "dual")
    assert refused.value.status == 413 and "SDF_WORKER_MEMORY_BYTES" in refused.value.detail
    asyncio.run(plan_mesh(MeshRequest(scene=BOX, resolution=64), settings))  # on the cluster: not checked here
    with pytest.raises(Problem) as refused:
        asyncio.run(plan_mesh(MeshRequest(scene=BOX, resolution=64, extractor="dual"), settings))
    assert refused.value.status == 413


def test_a_traced_picture_does_not_depend_on_the_extractor(client):
    body = {**RENDER, "method": "trace", "width": 32, "height": 24}
    plain = client.post("/v1/render", json=body)
    dual = client.post("/v1/render", json={**body, "extractor": "dual"})
    assert plain.status_code == dual.status_code == 200
    assert plain.headers["etag"] == dual.headers["etag"] and dual.headers["x-cache"] == "hit"
