"""`compression` on /v1/mesh and the jobs (SPEC §6.5): the file, its ETag, and bad values."""

from __future__ import annotations

import json
import struct

import pytest
from test_service_jobs import job_and_direct

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}
REQUIRED = {"quantize": "KHR_mesh_quantization", "meshopt": "EXT_meshopt_compression",
            "draco": "KHR_draco_mesh_compression"}


def _doc(data: bytes) -> dict:
    if data[:4] == b"glTF":
        return json.loads(data[20:20 + struct.unpack_from("<I", data, 12)[0]])
    return json.loads(data)


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
@pytest.mark.parametrize("mode", list(REQUIRED))
def test_mesh_answers_compressed_gltf(client, mode, fmt):
    body = {"scene": TORUS, "resolution": 24, "format": fmt}
    plain = client.post("/v1/mesh", json=body)
    packed = client.post("/v1/mesh", json={**body, "compression": mode})
    assert plain.status_code == packed.status_code == 200, packed.text
    assert packed.headers["content-type"] == plain.headers["content-type"]
    assert packed.headers["x-mesh-triangles"] == plain.headers["x-mesh-triangles"]
    assert REQUIRED[mode] in _doc(packed.content)["extensionsRequired"]
    assert len(packed.content) < 0.75 * len(plain.content)
    assert packed.headers["etag"] != plain.headers["etag"]  # one ETag per representation


def test_default_compression_keeps_the_etag(client):
    body = {"scene": TORUS, "resolution": 20}
    assert (client.post("/v1/mesh", json=body).headers["etag"]
            == client.post("/v1/mesh", json={**body, "compression": "none"}).headers["etag"])


@pytest.mark.parametrize("body, words", [
    ({"format": "stl", "compression": "meshopt"}, "compression 'meshopt' is for glb and gltf, not stl"),
    ({"compression": "zip"}, "'none', 'quantize', 'meshopt' or 'draco'"),
])
def test_bad_compression_is_422_naming_it(client, body, words):
    r = client.post("/v1/mesh", json={"scene": TORUS, "resolution": 16, **body})
    assert r.status_code == 422, r.text
    (error,) = r.json()["errors"]
    assert error["pointer"] == "/compression" and words in error["message"], error


def test_jobs_compress_too(client):
    result, direct = job_and_direct(client, {"scene": TORUS, "resolution": 24, "compression": "meshopt"})
    assert result.content == direct.content
    assert result.headers["etag"] == direct.headers["etag"]
    assert "EXT_meshopt_compression" in _doc(result.content)["extensionsRequired"]
