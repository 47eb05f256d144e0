"""redistance through the service: it meshes its child, so its resolution is held to
SDF_MAX_RESOLUTION like a request's own; within it, the mesh equals the library's."""

from __future__ import annotations

import sdf

BLOB = {"type": "blend", "children": [
    {"type": "skeleton", "shape": "point", "points": [[0, 0, 0]], "radius": 0.6}]}


def _scene(resolution: int) -> dict:
    return {"type": "union", "children": [
        {"type": "sphere", "radius": 0.2, "center": [2, 0, 0]},
        {"type": "shell", "thickness": 0.1, "child": {"type": "redistance", "resolution": resolution,
                                                     "child": BLOB}}]}


def test_a_redistance_past_the_resolution_limit_is_413_at_its_pointer(client):
    # the shared client allows resolution 64
    for path in ("/v1/mesh", "/v1/validate", "/v1/evaluate"):
        body = {"scene": _scene(65), **{"/v1/mesh": {"resolution": 32}, "/v1/validate": {},
                                        "/v1/evaluate": {"points": [[0, 0, 0]]}}[path]}
        r = client.post(path, json=body)
        assert r.status_code == 413, (path, r.text)
        problem = r.json()
        assert problem["limit"] == "max_resolution" and "SDF_MAX_RESOLUTION" in problem["detail"]
        assert problem["errors"][0]["pointer"] == "/scene/children/1/child/resolution"


def test_a_redistance_within_the_limit_meshes_as_the_library_does(client):
    r = client.post("/v1/mesh", json={"scene": _scene(40), "resolution": 32, "format": "stl"})
    assert r.status_code == 200, r.text
    assert r.content == sdf.mesh(sdf.load(_scene(40)), 32).export("stl")
