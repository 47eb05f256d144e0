"""Colour over HTTP (SPEC §6.3): /v1/evaluate with "color", a coloured mesh in every format
(3mf among them), /v1/render drawing the scene's colours, and a bad colour named by its pointer."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
import trimesh

PAIR = {"type": "union", "children": [
    {"type": "sphere", "radius": 1, "center": [-1.2, 0, 0], "color": "#ff0000"},
    {"type": "sphere", "radius": 1, "center": [1.2, 0, 0], "color": [0, 0, 1]}]}


def test_evaluate_answers_colours_when_asked(client):
    points = [[-2.2, 0, 0], [2.2, 0, 0], [0, 0, 0]]
    r = client.post("/v1/evaluate", json={"scene": PAIR, "points": points, "color": True})
    assert r.status_code == 200, r.text
    body = r.json()
    assert len(body["values"]) == 3 and "gradients" not in body
    np.testing.assert_allclose(body["colors"][:2], [[1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert "colors" not in client.post("/v1/evaluate", json={"scene": PAIR, "points": points}).json()
    plain = client.post("/v1/evaluate", json={"scene": {"type": "sphere", "radius": 1}, "points": points,
                                              "color": True}).json()
    np.testing.assert_allclose(plain["colors"], [[0xD9 / 255, 0xA4 / 255, 0x41 / 255]] * 3)  # the default
    empty = client.post("/v1/evaluate", json={"scene": PAIR, "points": [], "color": True}).json()
    assert empty == {"values": [], "colors": []}


def test_a_bad_colour_is_named_by_its_pointer(client):
    scene = {"type": "union", "children": [{"type": "sphere", "radius": 1, "color": "#ff00zz"}]}
    r = client.post("/v1/evaluate", json={"scene": scene, "points": [[0, 0, 0]], "color": True})
    assert r.status_code == 422
    assert any(e["pointer"].startswith("/scene/children/0/color") for e in r.json()["errors"]), r.text
    assert "#ff00zz" in r.text


def test_mesh_as_3mf(client):
    r = client.post("/v1/mesh", json={"scene": PAIR, "resolution": 24, "format": "3mf"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "model/3mf"
    assert r.headers["content-disposition"].endswith('filename="mesh.3mf"')
    model = zipfile.ZipFile(io.BytesIO(r.content)).read("3D/3dmodel.model").decode()
    assert 'unit="millimeter"' in model and '<m:color color="#FF0000"/>' in model
    assert '<m:color color="#0000FF"/>' in model
    pytest.importorskip("lxml")
    loaded = trimesh.load(io.BytesIO(r.content), file_type="3mf", process=False)
    (geometry,) = loaded.geometry.values()
    assert len(geometry.faces) == int(r.headers["x-mesh-triangles"])


@pytest.mark.parametrize("fmt", ["ply", "obj", "glb"])
def test_mesh_files_carry_the_colours(client, fmt):
    r = client.post("/v1/mesh", json={"scene": PAIR, "resolution": 24, "format": fmt})
    assert r.status_code == 200, r.text
    loaded = trimesh.load(io.BytesIO(r.content), file_type=fmt, process=False)
    mesh = next(iter(loaded.geometry.values())) if isinstance(loaded, trimesh.Scene) else loaded
    colours = mesh.visual.vertex_colors[:, :3].astype(int)
    left, right = mesh.vertices[:, 0] < -0.5, mesh.vertices[:, 0] > 0.5
    assert (colours[left] == [255, 0, 0]).all() and (colours[right] == [0, 0, 255]).all()


def test_render_draws_the_scenes_colours(client):
    Image = pytest.importorskip("PIL.Image")
    body = {"scene": PAIR, "resolution": 32, "width": 160, "height": 120, "azimuth": 0, "elevation": 0}
    r = client.post("/v1/render", json=body)
    assert r.status_code == 200, r.text
    image = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB")).astype(int)
    left, right = image[:, :80], image[:, 80:]
    reddish = lambda part: (part[..., 0] > part[..., 2] + 60).sum()  # noqa: E731
    bluish = lambda part: (part[..., 2] > part[..., 0] + 60).sum()  # noqa: E731
    assert reddish(left) > 500 and bluish(right) > 500 and reddish(right) == 0 and bluish(left) == 0
    green = client.post("/v1/render", json={**body, "color": "#00ff00"})
    one = np.asarray(Image.open(io.BytesIO(green.content)).convert("RGB")).astype(int)
    assert reddish(one) == 0 and bluish(one) == 0  # an explicit colour paints the whole mesh


def test_the_schema_accepts_hex_colours(client):
    spec = client.get("/openapi.json").json()
    sphere = spec["components"]["schemas"]["Sphere"]["properties"]["color"]
    forms = sphere.get("anyOf", [])
    assert {"pattern": "^#[0-9a-fA-F]{6}$", "type": "string"} in forms, forms
    assert any(f.get("type") == "array" for f in forms)
