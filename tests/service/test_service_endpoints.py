"""/v1/evaluate, /v1/validate and /v1/nodes in process."""

from __future__ import annotations

import numpy as np
import pytest

import sdf
from sdf.scene import MODELS

SPHERE = {"type": "sphere", "radius": 1}


def test_evaluate_values_and_gradients(client):
    points = [[0, 0, 0], [2, 0, 0], [0, 0.5, 0], [0, 0, -3]]
    r = client.post("/v1/evaluate", json={"scene": SPHERE, "points": points, "gradient": True})
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    body = r.json()
    assert body["values"] == pytest.approx([-1, 1, -0.5, 2])
    assert np.allclose(body["gradients"][1:], [[1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-6)
    assert "evaluate" in r.headers["server-timing"]
    r = client.post("/v1/evaluate", json={"scene": SPHERE, "points": points})
    assert set(r.json()) == {"values"}


def test_evaluate_matches_the_library_on_a_csg_scene(client):
    scene = {"type": "difference", "smooth": 0.1, "children": [{"type": "box", "size": [2, 2, 2]}, SPHERE]}
    points = np.random.default_rng(1).uniform(-1.5, 1.5, (500, 3))
    r = client.post("/v1/evaluate", json={"scene": scene, "points": points.tolist()})
    expected = sdf.evaluate(sdf.load(scene), points)
    assert np.allclose(r.json()["values"], expected, atol=1e-9)


def test_evaluate_empty_points(client):
    r = client.post("/v1/evaluate", json={"scene": SPHERE, "points": [], "gradient": True})
    assert r.json() == {"values": [], "gradients": []}


def test_validate_reports_counts_depth_bounds(client):
    scene = {"type": "union", "children": [SPHERE, {"type": "transform", "translate": [2, 0, 0],
                                                    "child": SPHERE}]}
    r = client.post("/v1/validate", json={"scene": scene})
    body = r.json()
    assert r.status_code == 200 and body["valid"] is True
    assert body["node_count"] == 4 and body["depth"] == 3
    assert np.allclose(body["bounds"]["min"], [-1, -1, -1]) and np.allclose(body["bounds"]["max"], [3, 1, 1])
    assert body["warnings"] == []
    r = client.post("/v1/validate", json={"scene": {"type": "gyroid", "period": 1}})
    body = r.json()
    assert body["bounds"] is None and body["depth"] == 1 and "unbounded" in body["warnings"][0]


def test_validate_is_422_with_pointers(client):
    r = client.post("/v1/validate", json={"scene": {"type": "shell", "child": {"type": "box", "size": [1, 1]},
                                                    "thickness": 0}})
    assert r.status_code == 422
    pointers = {e["pointer"] for e in r.json()["errors"]}
    assert "/scene/thickness" in pointers and any(p.startswith("/scene/child/size") for p in pointers)


def test_catalogue_is_complete(client):
    r = client.get("/v1/nodes")
    assert r.status_code == 200
    body = r.json()
    types = [n["type"] for n in body["nodes"]]
    assert sorted(types) == sorted(MODELS) and body["count"] == len(MODELS)
    for node in body["nodes"]:
        assert node["description"], node["type"]
        assert node["example"] is not None, f"add openapi/examples/{node['type']}.json"
        assert node["schema"]["properties"]["type"]["const"] == node["type"]
        names = {k["name"] for k in node["keys"]}
        assert names == set(node["schema"]["properties"]) - {"type"}
        assert node["category"] != "other", node["type"]
        assert isinstance(node["used_in"], list)
    sphere = next(n for n in body["nodes"] if n["type"] == "sphere")
    keys = {k["name"]: k for k in sphere["keys"]}
    assert keys["radius"]["required"] and keys["center"]["default"] == [0, 0, 0]
    union = next(n for n in body["nodes"] if n["type"] == "union")
    assert union["used_in"] and union["example"]["type"] == "union"
    refs = {v.split("/")[-1] for v in _refs(body)}
    assert refs <= set(body["$defs"])


def _refs(value):
    if isinstance(value, dict):
        for k, v in value.items():
            if k == "$ref":
                yield v
            else:
                yield from _refs(v)
    elif isinstance(value, list):
        for v in value:
            yield from _refs(v)


def test_every_catalogue_example_validates_and_meshes(client):
    for node in client.get("/v1/nodes").json()["nodes"]:
        example = node["example"]
        assert node["type"] in str(example)
        r = client.post("/v1/validate", json={"scene": example})
        assert r.status_code == 200, (node["type"], r.text)
        r = client.post("/v1/mesh", json={"scene": example, "resolution": 32, "format": "stl"})
        assert r.status_code == 200, (node["type"], r.text)
        assert int(r.headers["x-mesh-triangles"]) > 0, node["type"]


def test_every_openapi_example_is_served(client):
    """The request examples shown in /docs work as they are (resolution capped for speed)."""
    from service.openapi import load_examples

    for name, example in load_examples().items():
        body = {**example["value"], "resolution": min(example["value"].get("resolution", 64), 32)}
        r = client.post("/v1/mesh", json=body)
        assert r.status_code == 200, (name, r.text)
        assert r.headers["content-type"] == sdf.MEDIA_TYPES[body.get("format", "glb")]
        assert int(r.headers["x-mesh-triangles"]) > 0, name


def test_a_large_scene_is_validated_off_the_event_loop(client):
    spheres = [{"type": "sphere", "radius": 0.1, "center": [i * 0.01, 0, 0]} for i in range(300)]
    r = client.post("/v1/validate", json={"scene": {"type": "union", "children": spheres}})
    assert r.status_code == 200 and r.json()["node_count"] == 301
    spheres[123]["radius"] = 0
    r = client.post("/v1/validate", json={"scene": {"type": "union", "children": spheres}})
    assert r.json()["errors"][0]["pointer"] == "/scene/children/123/radius"
