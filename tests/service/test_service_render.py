"""POST /v1/render in process: a PNG from a worker, its size and pixels, camera, cache, limits."""

from __future__ import annotations

import io

import numpy as np
import pytest

Image = pytest.importorskip("PIL.Image")
BODY = {"scene": {"type": "torus", "major_radius": 1, "minor_radius": 0.35}, "resolution": 32,
        "width": 160, "height": 120}


def picture(response) -> np.ndarray:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    return np.asarray(Image.open(io.BytesIO(response.content)).convert("RGB")).astype(int)


def test_png_has_the_size_asked_for_and_shows_the_shape(client):
    r = client.post("/v1/render", json={**BODY, "azimuth": 13})  # asked by no other test: a miss
    image = picture(r)
    assert image.shape == (120, 160, 3)
    shape = np.abs(image - 255).sum(axis=2) > 30  # default background is white
    assert 0.05 < shape.mean() < 0.8
    assert int(r.headers["x-mesh-triangles"]) > 500 and int(r.headers["x-mesh-vertices"]) > 250
    assert r.headers["x-cache"] == "miss"
    stages = {part.split(";")[0].strip() for part in r.headers["server-timing"].split(",")}
    assert {"parse", "validate", "cache", "queue", "mesh", "render"} <= stages


def test_camera_and_colours_change_the_picture(client):
    top = picture(client.post("/v1/render", json={**BODY, "elevation": 90}))
    side = picture(client.post("/v1/render", json={**BODY, "elevation": 0}))
    top_shape = np.abs(top - 255).sum(axis=2) > 30
    side_shape = np.abs(side - 255).sum(axis=2) > 30
    assert top_shape.mean() > 1.5 * side_shape.mean()  # a torus seen from above is a ring, edge-on a band
    dark = picture(client.post("/v1/render", json={**BODY, "background": "#000000", "color": [0, 1, 0]}))
    assert (dark[0, 0] == 0).all()
    lit = dark[np.abs(dark).sum(axis=2) > 30]
    assert (lit[:, 1] >= lit[:, 0]).all() and lit[:, 1].mean() > 100  # green surface
    # without a colour in the request, the scene root's own colour is used
    red_scene = {**BODY, "background": "#000000", "scene": {**BODY["scene"], "color": "#ff0000"}}
    red = picture(client.post("/v1/render", json=red_scene))
    lit = red[np.abs(red).sum(axis=2) > 30]
    assert (lit[:, 0] >= lit[:, 1]).all() and lit[:, 0].mean() > 100


def test_etag_and_cache(client):
    first = client.post("/v1/render", json={**BODY, "azimuth": 71})
    assert first.status_code == 200
    again = client.post("/v1/render", json={**BODY, "azimuth": 71})
    assert again.headers["x-cache"] == "hit" and again.content == first.content
    assert client.post("/v1/render", json={**BODY, "azimuth": 71},
                       headers={"If-None-Match": first.headers["etag"]}).status_code == 304
    other = client.post("/v1/render", json={**BODY, "azimuth": 72})
    assert other.headers["etag"] != first.headers["etag"]


def test_limits_and_bad_input_name_the_value(client):
    r = client.post("/v1/render", json={**BODY, "width": 100_000})
    assert r.status_code == 413
    problem = r.json()
    assert problem["setting"] == "SDF_MAX_IMAGE_SIZE" and problem["limit_value"] == 2048
    assert problem["errors"][0]["pointer"] == "/width"
    r = client.post("/v1/render", json={**BODY, "resolution": 10_000})
    assert r.status_code == 413 and r.json()["setting"] == "SDF_MAX_RESOLUTION"
    r = client.post("/v1/render", json={**BODY, "scene": {"type": "union", "children": [
        {"type": "sphere", "radius": 1}, {"type": "sphere", "radius": -2}]}})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["errors"][0]["pointer"] == "/scene/children/1/radius"
    for key, value in (("color", "red"), ("zoom", 0), ("elevation", 91), ("height", 4)):
        r = client.post("/v1/render", json={**BODY, key: value})
        assert r.status_code == 422, (key, r.text)
        assert r.json()["errors"][0]["pointer"].startswith(f"/{key}")
    r = client.post("/v1/render", json={"scene": {"type": "plane", "normal": [0, 0, 1]}})
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/bounds"


def test_trace_draws_the_field_with_no_mesh(client):
    """method "trace" (SPEC §6.5): the mesh picture's silhouette, no mesh headers, its own ETag."""
    body = {**BODY, "azimuth": 41, "elevation": 30}
    meshed = client.post("/v1/render", json=body)
    traced = client.post("/v1/render", json={**body, "method": "trace"})
    a, b = picture(meshed), picture(traced)
    assert a.shape == b.shape == (120, 160, 3)
    sa, sb = np.abs(a - 255).sum(axis=2) > 30, np.abs(b - 255).sum(axis=2) > 30
    assert (sa & sb).sum() / (sa | sb).sum() >= 0.95  # a 32-cell mesh against the exact field
    assert "x-mesh-triangles" not in traced.headers and "x-mesh-vertices" not in traced.headers
    assert "trace" in traced.headers["server-timing"] and "mesh" not in traced.headers["server-timing"]
    assert traced.headers["etag"] != meshed.headers["etag"]
    again = client.post("/v1/render", json={**body, "method": "trace"})
    assert again.headers["x-cache"] == "hit" and again.content == traced.content


def test_trace_needs_a_slope_bound_and_a_known_method(client):
    scene = {"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [3, 3]}
    r = client.post("/v1/render", json={**BODY, "scene": scene, "method": "trace"})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["pointer"] == "/method" and "slope bound" in r.json()["errors"][0]["message"]
    r = client.post("/v1/render", json={**BODY, "method": "raytrace"})
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/method"
