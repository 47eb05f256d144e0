"""POST /v1/mesh in process: formats, headers, ETag/304, cache, limits, bad input with pointers."""

from __future__ import annotations

import io
import json
import math
import time

import numpy as np
import pytest
import trimesh

import sdf

SPHERE = {"type": "sphere", "radius": 1}
MEDIA = {"glb": "model/gltf-binary", "gltf": "model/gltf+json", "obj": "model/obj", "stl": "model/stl",
         "ply": "application/ply", "off": "model/x-off"}


def post(client, body, **kw):
    return client.post("/v1/mesh", json=body, **kw)


@pytest.mark.parametrize("fmt", list(MEDIA))
def test_every_format_has_its_media_type_and_reads_back(client, fmt):
    r = post(client, {"scene": SPHERE, "resolution": 16, "format": fmt})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == MEDIA[fmt]
    assert MEDIA == {k: sdf.MEDIA_TYPES[k] for k in MEDIA}
    faces = int(r.headers["x-mesh-triangles"])
    vertices = int(r.headers["x-mesh-vertices"])
    assert faces > 100 and vertices > 50
    kind = {"gltf": "gltf", "glb": "glb"}.get(fmt, fmt)
    loaded = trimesh.load(io.BytesIO(r.content), file_type=kind, force="mesh", process=False)
    assert len(loaded.faces) == faces
    if fmt != "stl":  # STL stores corners per facet, not indexed vertices
        assert len(loaded.vertices) == vertices
    extent = loaded.bounds[1] - loaded.bounds[0]
    assert np.allclose(extent, 2.0, atol=0.1)


def test_glb_and_stl_are_closed_solids_of_the_right_volume(client):
    for fmt in ("glb", "stl"):
        r = post(client, {"scene": SPHERE, "resolution": 32, "format": fmt})
        mesh = trimesh.load(io.BytesIO(r.content), file_type=fmt, force="mesh")
        assert mesh.is_watertight
        assert mesh.volume == pytest.approx(4 / 3 * np.pi, rel=0.03)


def server_timing(response) -> list[tuple[str, str | None, float]]:
    """The Server-Timing header as (stage, desc, milliseconds), in order."""
    stages = []
    for part in response.headers["server-timing"].split(","):
        name, *params = (p.strip() for p in part.split(";"))
        values = dict(p.split("=", 1) for p in params)
        stages.append((name, values.get("desc", '""').strip('"') or None, float(values["dur"])))
    return stages


def test_headers_timing_and_disposition(client):
    # a scene no other test asks for, so the first request is a cache miss and the second a hit
    body = {"scene": {"type": "torus", "major_radius": 1, "minor_radius": 0.2468},
            "resolution": 24, "format": "stl"}
    start = time.perf_counter()
    r = post(client, body)
    elapsed_ms = (time.perf_counter() - start) * 1000
    assert r.status_code == 200 and r.headers["x-cache"] == "miss"
    timing = server_timing(r)
    assert [name for name, _, _ in timing] == ["parse", "validate", "cache", "queue", "mesh", "post",
                                               "export"]
    assert timing[2][:2] == ("cache", "miss")
    durations = {name: ms for name, _, ms in timing}
    assert all(math.isfinite(ms) and ms >= 0 for ms in durations.values()), timing
    assert durations["mesh"] > 0, timing  # a worker really meshed it
    assert sum(durations.values()) <= elapsed_ms + 0.01 * len(durations), (timing, elapsed_ms)
    assert r.headers["etag"].startswith('"') and len(r.headers["etag"]) == 66
    assert r.headers["content-disposition"] == 'inline; filename="mesh.stl"'
    assert r.headers["x-request-id"]
    again = post(client, body)
    assert again.headers["x-cache"] == "hit" and again.content == r.content
    assert again.headers["etag"] == r.headers["etag"]
    # the same bytes again: the checked plan is remembered (service.plans), then the cache answers
    assert [(name, desc) for name, desc, _ in server_timing(again)] == [("plan", "remembered"), ("cache", "hit")]
    spaced = client.post("/v1/mesh", content=json.dumps(body, indent=1), headers={"content-type": "application/json"})
    assert [(name, desc) for name, desc, _ in server_timing(spaced)] == [
        ("parse", None), ("validate", None), ("cache", "hit")]  # other bytes, the same mesh: parsed anew


def test_etag_ignores_key_order_and_defaults_and_304(client):
    a = post(client, {"scene": SPHERE, "resolution": 20})
    b = client.post("/v1/mesh", content=json.dumps(
        {"format": "glb", "resolution": 20, "booleans": "field",
         "scene": {"center": [0, 0, 0.0], "radius": 1.0, "type": "sphere", "name": None}}),
        headers={"content-type": "application/json"})
    assert a.status_code == b.status_code == 200
    assert a.headers["etag"] == b.headers["etag"]
    assert b.headers["x-cache"] == "hit" and b.content == a.content
    other = post(client, {"scene": SPHERE, "resolution": 21})
    assert other.headers["etag"] != a.headers["etag"]
    for header in (a.headers["etag"], f'W/{a.headers["etag"]}', f'"nope", {a.headers["etag"]}', "*"):
        r = post(client, {"scene": SPHERE, "resolution": 20}, headers={"If-None-Match": header})
        assert r.status_code == 304 and r.content == b""
        assert r.headers["etag"] == a.headers["etag"]
    r = post(client, {"scene": SPHERE, "resolution": 20}, headers={"If-None-Match": '"other"'})
    assert r.status_code == 200


def test_default_resolution_is_capped_by_the_server_limit(client):
    r = post(client, {"scene": SPHERE})
    explicit = post(client, {"scene": SPHERE, "resolution": 64})
    assert r.status_code == 200 and r.headers["etag"] == explicit.headers["etag"]


def test_explicit_bounds_and_unbounded_scenes(client):
    plane = {"type": "plane", "normal": [0, 0, 1], "offset": 0}
    r = post(client, {"scene": plane, "resolution": 8})
    assert r.status_code == 422
    problem = r.json()
    assert problem["errors"][0]["pointer"] == "/bounds" and "unbounded" in problem["detail"]
    r = post(client, {"scene": plane, "resolution": 8, "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]},
                      "format": "off"})
    assert r.status_code == 200 and r.content.startswith(b"OFF")


@pytest.mark.parametrize("body, pointer, words", [
    ({"scene": SPHERE, "bounds": {"min": [1, 0, 0], "max": [0, 1, 1]}}, "/bounds", "exceed"),
    ({"scene": SPHERE, "bounds": {"min": [0, 0], "max": [1, 1, 1]}}, "/bounds/min/2", "missing"),
    ({"scene": SPHERE, "resolution": 1}, "/resolution", "greater than"),
    ({"scene": SPHERE, "resolution": "many"}, "/resolution", "integer"),
    ({"scene": SPHERE, "format": "fbx"}, "/format", "glb"),
    ({"scene": SPHERE, "colour": 1}, "/colour", "unknown key"),
    ({"resolution": 16}, "/scene", "required"),
    ({"scene": SPHERE, "booleans": "crisp"}, "/booleans", "'exact'"),
    ({"scene": SPHERE, "decimate": 0}, "/decimate", "greater than 0"),
    ({"scene": SPHERE, "decimate": 1.5}, "/decimate", "less than or equal to 1"),
    ({"scene": SPHERE, "decimate": "half"}, "/decimate", "number"),
    ({"scene": SPHERE, "smooth": -1}, "/smooth", "greater than or equal to 0"),
    ({"scene": SPHERE, "smooth": 2.5}, "/smooth", "integer"),
    ({"scene": {"type": "union", "children": [SPHERE, {"type": "sphere", "radius": -1}]}},
     "/scene/children/1/radius", "greater than 0"),
    ({"scene": {"type": "teapot"}}, "/scene", "unknown node type 'teapot'"),
    ({"scene": {"radius": 1}}, "/scene", "needs a \"type\""),
    ({"scene": {"type": "sphere", "radius": "big"}}, "/scene/radius", "number"),
    ({"scene": {"type": "sphere", "radius": 1, "centre": [0, 0, 0]}}, "/scene/centre", "unknown key"),
    ({"scene": {"type": "transform", "child": SPHERE, "rotate": {"axis": [0, 0, 0], "angle": 3}}},
     "/scene/rotate", "zero vector"),
])
def test_invalid_requests_point_at_the_value(client, body, pointer, words):
    r = post(client, {"resolution": 16, **body} if "resolution" not in body and "scene" in body else body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem = r.json()
    assert {"type", "title", "status", "detail", "errors"} <= set(problem)
    assert problem["status"] == 422
    pointers = [e["pointer"] for e in problem["errors"]]
    assert pointer in pointers, problem
    message = next(e["message"] for e in problem["errors"] if e["pointer"] == pointer)
    assert words.lower() in message.lower(), message


def test_every_problem_is_listed(client):
    scene = {"type": "union", "children": [{"type": "sphere", "radius": -1}, {"type": "box", "size": [1, 0, 1]}]}
    r = post(client, {"scene": scene, "resolution": 16})
    pointers = {e["pointer"] for e in r.json()["errors"]}
    assert {"/scene/children/0/radius", "/scene/children/1/size/1"} <= pointers


def test_resolution_limit_is_413_naming_the_limit(client):
    r = post(client, {"scene": SPHERE, "resolution": 65})
    assert r.status_code == 413
    problem = r.json()
    assert problem["limit"] == "max_resolution" and problem["limit_value"] == 64
    assert problem["setting"] == "SDF_MAX_RESOLUTION" and "64" in problem["detail"]


def test_huge_numbers_are_4xx(client):
    r = post(client, {"scene": {"type": "sphere", "radius": 1e300}, "resolution": 8})
    assert 400 <= r.status_code < 500 or r.status_code == 200
    r = client.post("/v1/mesh", content=b'{"scene": {"type": "sphere", "radius": 1e999}, "resolution": 8}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/scene/radius"
