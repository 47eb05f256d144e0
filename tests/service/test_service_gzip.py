"""gzip (SPEC §6.5): text meshes and static files, per Accept-Encoding, with Vary and their own ETags."""

from __future__ import annotations

import gzip
from pathlib import Path

import httpx
import pytest
from test_service_jobs import wait

import service

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}
STATIC = Path(service.__file__).parent / "static"
GZIP = {"Accept-Encoding": "gzip"}
IDENTITY = {"Accept-Encoding": "identity"}


def raw(client, method: str, url: str, **kw) -> httpx.Response:
    """The answer as sent: read without httpx's transparent decoding."""
    with client.stream(method, url, **kw) as r:
        r.raw_body = b"".join(r.iter_raw())
    return r


@pytest.mark.parametrize("fmt", ["obj", "off", "gltf"])
def test_text_meshes_are_gzipped_when_accepted(client, fmt):
    body = {"scene": TORUS, "resolution": 24, "format": fmt}
    plain = raw(client, "POST", "/v1/mesh", json=body, headers=IDENTITY)
    packed = raw(client, "POST", "/v1/mesh", json=body, headers=GZIP)
    assert plain.status_code == packed.status_code == 200
    assert "content-encoding" not in plain.headers and packed.headers["content-encoding"] == "gzip"
    assert gzip.decompress(packed.raw_body) == plain.raw_body
    assert len(packed.raw_body) < len(plain.raw_body) / 2
    assert int(packed.headers["content-length"]) == len(packed.raw_body)
    for r in (plain, packed):
        assert "accept-encoding" in r.headers["vary"].lower() and "accept" in r.headers["vary"].lower()
    assert packed.headers["etag"] == plain.headers["etag"][:-1] + '-gzip"'
    assert packed.headers["x-mesh-triangles"] == plain.headers["x-mesh-triangles"]


def test_each_representation_revalidates_with_its_own_etag(client):
    body = {"scene": TORUS, "resolution": 24, "format": "obj"}
    packed = raw(client, "POST", "/v1/mesh", json=body, headers=GZIP)
    same = client.post("/v1/mesh", json=body, headers={**GZIP, "If-None-Match": packed.headers["etag"]})
    assert same.status_code == 304 and same.headers["etag"] == packed.headers["etag"]
    other = raw(client, "POST", "/v1/mesh", json=body, headers={**IDENTITY, "If-None-Match": packed.headers["etag"]})
    assert other.status_code == 200 and "content-encoding" not in other.headers


@pytest.mark.parametrize("accept", ["br;q=1, gzip;q=0", "identity", ""])
def test_no_gzip_unless_accepted(client, accept):
    r = raw(client, "POST", "/v1/mesh", json={"scene": TORUS, "resolution": 16, "format": "obj"},
            headers={"Accept-Encoding": accept})
    assert r.status_code == 200 and "content-encoding" not in r.headers
    assert r.raw_body.startswith(b"# sdf-service")


def test_binary_meshes_are_not_gzipped(client):
    r = raw(client, "POST", "/v1/mesh", json={"scene": TORUS, "resolution": 16}, headers=GZIP)
    assert "content-encoding" not in r.headers and r.raw_body[:4] == b"glTF"


def test_job_results_are_gzipped(client):
    r = client.post("/v1/jobs", json={"scene": TORUS, "resolution": 24, "format": "off"})
    job, _ = wait(client, r.headers["location"])
    packed = raw(client, "GET", job["result"], headers=GZIP)
    plain = raw(client, "GET", job["result"], headers=IDENTITY)
    assert packed.headers["content-encoding"] == "gzip"
    assert gzip.decompress(packed.raw_body) == plain.raw_body


@pytest.mark.parametrize("path", ["three/build/three.module.js", "playground/main.js",
                                  "playground/playground.css"])
def test_static_text_is_gzipped_once_and_revalidates(client, path):
    url = f"/static/{path}"
    packed = raw(client, "GET", url, headers=GZIP)
    assert packed.status_code == 200 and packed.headers["content-encoding"] == "gzip"
    assert gzip.decompress(packed.raw_body) == (STATIC / path).read_bytes()
    assert "accept-encoding" in packed.headers["vary"].lower()
    plain = raw(client, "GET", url, headers=IDENTITY)
    assert plain.raw_body == (STATIC / path).read_bytes() and "content-encoding" not in plain.headers
    assert "accept-encoding" in plain.headers["vary"].lower()
    assert packed.headers["etag"] != plain.headers["etag"]
    again = client.get(url, headers={**GZIP, "If-None-Match": packed.headers["etag"]})
    assert again.status_code == 304 and again.headers["etag"] == packed.headers["etag"]
    assert client.get(url, headers={**IDENTITY, "If-None-Match": plain.headers["etag"]}).status_code == 304
    head = raw(client, "HEAD", url, headers=GZIP)
    assert head.status_code == 200 and head.headers["content-encoding"] == "gzip" and head.raw_body == b""


def test_the_three_js_module_shrinks_at_least_four_times(client):
    r = raw(client, "GET", "/static/three/build/three.core.js", headers=GZIP)
    assert len(r.raw_body) * 4 < (STATIC / "three/build/three.core.js").stat().st_size


def test_images_are_sent_as_they_are(client):
    pngs = sorted((STATIC / "swagger-ui").glob("*.png"))
    r = raw(client, "GET", f"/static/swagger-ui/{pngs[0].name}", headers=GZIP)
    assert r.status_code == 200 and "content-encoding" not in r.headers


def test_big_json_answers_are_gzipped(client):
    points = [[x / 100, 0, 0] for x in range(2000)]
    body = {"scene": TORUS, "points": points, "gradient": True}
    packed = raw(client, "POST", "/v1/evaluate", json=body, headers=GZIP)
    plain = raw(client, "POST", "/v1/evaluate", json=body, headers=IDENTITY)
    assert packed.headers["content-encoding"] == "gzip" and "content-encoding" not in plain.headers
    assert gzip.decompress(packed.raw_body) == plain.raw_body and len(packed.raw_body) < len(plain.raw_body) / 2
    assert "accept-encoding" in packed.headers["vary"].lower()


@pytest.mark.parametrize("url", ["/v1/nodes", "/playground/config.json"])
def test_the_big_json_documents_are_gzipped(client, url):
    packed = raw(client, "GET", url, headers=GZIP)
    plain = raw(client, "GET", url, headers=IDENTITY)
    assert packed.headers["content-encoding"] == "gzip" and "content-encoding" not in plain.headers
    assert gzip.decompress(packed.raw_body) == plain.raw_body  # (config.json holds base64 meshes: less)
    assert len(packed.raw_body) < 0.7 * len(plain.raw_body)
