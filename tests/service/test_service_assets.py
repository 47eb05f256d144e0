"""Assets (SPEC 6.1): POST /v1/assets takes a mesh file, GET /v1/assets/{id} its metadata, and a
scene names it as {"type": "mesh", "asset": id}. The files are made by sdf's own writers."""

from __future__ import annotations

import asyncio
import hashlib
import time
from functools import lru_cache

import numpy as np
import pytest

import sdf
from service.assets import Asset, MemoryAssetStore, RedisAssetStore, TooLarge, pack, unpack
from svc_helpers import make_client

MEDIA = {"stl": "model/stl", "obj": "model/obj", "ply": "application/ply", "off": "model/x-off",
         "glb": "model/gltf-binary"}
BOX = {"type": "box", "size": [1.6, 1.2, 1.0], "rounding": 0.2}
TORUS = {"type": "torus", "major_radius": 0.8, "minor_radius": 0.3}


@lru_cache
def source(scene_key: str = "box") -> sdf.Mesh:
    return sdf.mesh(sdf.load(BOX if scene_key == "box" else TORUS), 24)


@lru_cache
def file_of(fmt: str, scene_key: str = "box") -> bytes:
    return source(scene_key).export(fmt)


def upload(client, data: bytes, media: str = "model/stl", **headers):
    return client.post("/v1/assets", content=data, headers={"Content-Type": media, **headers})


def id_of(data: bytes) -> str:
    return "sha256:" + hashlib.sha256(data).hexdigest()


def problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/problem+json"
    return response.json()


@pytest.fixture(scope="module")
def small():
    """Small limits, a short time to live, an API key and CORS."""
    with make_client(max_asset_bytes=20_000, max_asset_triangles=200, asset_ttl_s=1, api_key="k",
                     cors_origins=["https://app.example"]) as c:
        yield c


KEY = {"X-API-Key": "k"}
SMALL_SPHERE = sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), 12)  # 296 triangles
TETRA = (b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
         b"3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")  # a closed, outward tetrahedron: volume 1/6


# --- uploads --------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", sorted(MEDIA))
def test_each_format_uploads_with_its_measures(client, fmt):
    data, mesh = file_of(fmt), source()
    r = upload(client, data, MEDIA[fmt])
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["id"] == id_of(data) and r.headers["location"] == f"/v1/assets/{body['id']}"
    assert body["format"] == fmt and body["bytes"] == len(data)
    assert body["triangles"] == len(mesh.faces)
    assert body["vertices"] == len(mesh.vertices)  # STL's corners are welded back into vertices
    assert body["closed"] is True
    assert body["volume"] == pytest.approx(mesh.volume, rel=1e-5)
    lo, hi = mesh.bounds
    np.testing.assert_allclose(body["bounds"]["min"], lo, atol=1e-6)
    np.testing.assert_allclose(body["bounds"]["max"], hi, atol=1e-6)
    assert client.get(r.headers["location"]).json() == body


def test_an_open_mesh_has_no_volume_and_a_closed_one_its_own(client):
    tetra = upload(client, TETRA, "model/x-off").json()
    assert tetra["closed"] is True and tetra["volume"] == pytest.approx(1 / 6)
    assert tetra["bounds"] == {"min": [0, 0, 0], "max": [1, 1, 1]}
    open_ = TETRA.replace(b"4 4 0", b"4 3 0").rsplit(b"3 1 2 3\n", 1)[0]
    body = upload(client, open_, "model/x-off").json()
    assert body["triangles"] == 3 and body["closed"] is False and body["volume"] is None


def test_the_same_bytes_are_the_same_asset(client):
    data = file_of("ply", "torus")
    first = upload(client, data, "application/ply")
    second = upload(client, data, "application/ply; charset=binary")  # parameters are ignored
    assert first.status_code == second.status_code == 201
    assert first.json() == second.json() and first.json()["id"] == id_of(data)
    assert 'store;desc="miss"' in first.headers["server-timing"]
    assert 'store;desc="hit"' in second.headers["server-timing"]  # not read again


def test_an_unknown_asset_is_a_404(client):
    missing = problem(client.get(f"/v1/assets/sha256:{'0' * 64}"), 404)
    assert missing["type"] == "/problems/asset-not-found" and "POST /v1/assets" in missing["detail"]
    assert "64 hex digits" in problem(client.get("/v1/assets/abc"), 404)["detail"]


@pytest.mark.parametrize("media", [None, "application/json", "text/plain", "model/gltf+json"])
def test_other_media_types_are_a_415(client, media):
    headers = {} if media is None else {"Content-Type": media}
    body = problem(client.post("/v1/assets", content=TETRA, headers=headers), 415)
    assert body["accepted"] == list(MEDIA.values()) and "model/stl" in body["detail"]


@pytest.mark.parametrize("data, media, says", [
    (b"", "model/stl", "empty"),
    (b"\x00" * 80 + b"\xff\xff\xff\x7f", "model/stl", "STL"),
    (b"these are not the vertices you are looking for", "model/obj", "OBJ"),
    (b"ply\nformat nonsense\n", "application/ply", "PLY"),
    (b"glTF garbage", "model/gltf-binary", "GLB"),
    (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "model/x-off", "range"),  # index 7 of 3
    (b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", "model/x-off", "no triangles"),
    (b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "model/obj", "finite"),
])
def test_a_file_that_is_not_a_mesh_is_a_422_saying_why(client, data, media, says):
    body = problem(upload(client, data, media), 422)
    assert body["type"] == "/problems/validation-error" and body["errors"][0]["pointer"] == ""
    assert says.lower() in body["detail"].lower(), body["detail"]
    assert client.get("/healthz").status_code == 200


# --- limits, key, CORS -------------------------------------------------------------------------------


def test_past_the_byte_limit_is_a_413_even_while_streaming(small):
    data = file_of("obj")
    assert len(data) > 20_000
    body = problem(upload(small, data, "model/obj", **KEY), 413)
    assert body["setting"] == "SDF_MAX_ASSET_BYTES" and body["limit_value"] == 20_000
    chunks = (data[i:i + 4096] for i in range(0, len(data), 4096))  # no Content-Length
    streamed = small.post("/v1/assets", content=chunks, headers={"Content-Type": "model/obj", **KEY})
    assert problem(streamed, 413)["setting"] == "SDF_MAX_ASSET_BYTES"


def test_past_the_triangle_limit_is_a_413(small):
    data = SMALL_SPHERE.export("stl")  # binary STL: 84 + 50 bytes a triangle, under the byte limit
    assert len(data) <= 20_000 and len(SMALL_SPHERE.faces) > 200
    body = problem(upload(small, data, "model/stl", **KEY), 413)
    assert body["setting"] == "SDF_MAX_ASSET_TRIANGLES" and body["limit_value"] == 200
    assert "triangles" in body["detail"]


def test_an_api_key_is_needed_and_cors_allows_uploads(small):
    assert problem(upload(small, TETRA, "model/x-off"), 401)["type"] == "/problems/unauthorized"
    assert problem(small.get(f"/v1/assets/{id_of(TETRA)}"), 401)
    preflight = small.options("/v1/assets", headers={
        "Origin": "https://app.example", "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type,x-api-key"})
    assert preflight.status_code == 200
    assert preflight.headers["access-control-allow-origin"] == "https://app.example"
    r = upload(small, TETRA, "model/x-off", Origin="https://app.example", **KEY)
    assert r.status_code == 201 and "Location" in r.headers["access-control-expose-headers"]


def test_an_asset_expires_after_its_time_to_live(small):
    data = TETRA.replace(b"0 0 1\n", b"0 0 2\n")
    asset_id = upload(small, data, "model/x-off", **KEY).json()["id"]
    assert small.get(f"/v1/assets/{asset_id}", headers=KEY).status_code == 200
    scene = {"scene": {"type": "mesh", "asset": asset_id}, "resolution": 8}
    assert small.post("/v1/mesh", json=scene, headers=KEY).status_code == 200
    time.sleep(1.1)
    assert problem(small.get(f"/v1/assets/{asset_id}", headers=KEY), 404)
    gone = problem(small.post("/v1/mesh", json=scene, headers=KEY), 422)
    assert gone["errors"][0]["pointer"] == "/scene/asset"


# --- scenes naming assets ------------------------------------------------------------------------------


def _inline(data: bytes, fmt: str) -> dict:
    from sdf.io.readers import read_mesh

    vertices, faces = read_mesh(data, fmt)
    return {"type": "mesh", "vertices": np.asarray(vertices).tolist(), "faces": np.asarray(faces).tolist()}


def test_a_scene_naming_an_asset_meshes_as_its_triangles_inline(client):
    data = file_of("off", "torus")
    asset_id = upload(client, data, "model/x-off").json()["id"]
    request = {"resolution": 40, "format": "stl"}
    by_asset = client.post("/v1/mesh", json={**request, "scene": {"type": "mesh", "asset": asset_id}})
    assert by_asset.status_code == 200, by_asset.text
    inline = client.post("/v1/mesh", json={**request, "scene": _inline(data, "off")})
    assert inline.status_code == 200, inline.text
    assert by_asset.content == inline.content
    assert int(by_asset.headers["x-mesh-triangles"]) > 1000
    torus = client.post("/v1/mesh", json={**request, "scene": TORUS})
    assert float(by_asset.headers["x-mesh-volume"]) == pytest.approx(float(torus.headers["x-mesh-volume"]),
                                                                     rel=0.05)
    # the ETag is the content address: another file, another ETag; the same file, the same one
    other = upload(client, file_of("off"), "model/x-off").json()["id"]
    boxed = client.post("/v1/mesh", json={**request, "scene": {"type": "mesh", "asset": other}})
    assert boxed.headers["etag"] != by_asset.headers["etag"]
    again = client.post("/v1/mesh", json={**request, "scene": {"type": "mesh", "asset": asset_id}},
                        headers={"If-None-Match": by_asset.headers["etag"]})
    assert again.status_code == 304
    valid = client.post("/v1/validate", json={"scene": {"type": "mesh", "asset": asset_id}})
    assert valid.status_code == 200 and valid.json()["valid"] is True
    values = client.post("/v1/evaluate", json={"scene": {"type": "mesh", "asset": asset_id},
                                               "points": [[0.8, 0, 0], [0, 0, 0]]}).json()["values"]
    assert values[0] < 0 < values[1]


def test_an_unknown_asset_in_a_scene_is_a_422_at_its_pointer(client):
    scene = {"type": "union", "children": [{"type": "sphere", "radius": 1},
                                           {"type": "mesh", "asset": f"sha256:{'1' * 64}"}]}
    body = problem(client.post("/v1/mesh", json={"scene": scene, "resolution": 16}), 422)
    assert body["errors"][0]["pointer"] == "/scene/children/1/asset"
    assert "POST /v1/assets" in body["errors"][0]["message"] and "first" in body["errors"][0]["message"]
    job = problem(client.post("/v1/jobs", json={"scene": scene, "resolution": 16}), 422)
    assert job["errors"][0]["pointer"] == "/scene/children/1/asset"


def test_a_path_is_a_422_the_service_never_reads_its_files(client, tmp_path):
    path = tmp_path / "t.off"
    path.write_bytes(TETRA)
    body = problem(client.post("/v1/mesh", json={"scene": {"type": "mesh", "path": str(path)},
                                                 "resolution": 16}), 422)
    assert body["errors"][0]["pointer"].startswith("/scene")
    assert "never reads its own files" in body["errors"][0]["message"]


def test_inline_triangles_past_the_limit_are_a_413(small):
    data = SMALL_SPHERE.export("off")
    body = problem(small.post("/v1/mesh", json={"scene": _inline(data, "off"), "resolution": 8},
                              headers=KEY), 413)
    assert body["setting"] == "SDF_MAX_ASSET_TRIANGLES"


# --- two replicas on one Redis -----------------------------------------------------------------------


def test_replicas_on_one_redis_share_assets_and_they_expire(redis_url):
    data = file_of("glb", "torus")
    with make_client(redis_url=redis_url, asset_ttl_s=2) as a, make_client(redis_url=redis_url,
                                                                           asset_ttl_s=2) as b:
        created = upload(a, data, "model/gltf-binary")
        assert created.status_code == 201, created.text
        location = created.headers["location"]
        assert b.get(location).json() == created.json()
        request = {"scene": {"type": "mesh", "asset": created.json()["id"]}, "resolution": 24, "format": "stl"}
        on_b = b.post("/v1/mesh", json=request)
        assert on_b.status_code == 200, on_b.text
        on_a = a.post("/v1/mesh", json={**request, "resolution": 20})  # a miss: reads it from Redis
        assert on_a.status_code == 200 and on_a.headers["x-cache"] == "miss"
        again = upload(b, data, "model/gltf-binary")
        assert again.json() == created.json() and 'store;desc="hit"' in again.headers["server-timing"]
        time.sleep(2.2)
        assert problem(a.get(location), 404) and problem(b.get(location), 404)
        gone = problem(b.post("/v1/mesh", json={**request, "resolution": 16}), 422)  # b had it cached
        assert gone["errors"][0]["pointer"] == "/scene/asset"


# --- the stores themselves ------------------------------------------------------------------------------


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _asset(n: int, tag: int) -> Asset:
    vertices = np.full((n, 3), float(tag))
    faces = np.zeros((n, 3), dtype=np.int64)
    return Asset({"id": f"sha256:{tag:064x}"}, vertices, faces)


def test_pack_keeps_every_bit():
    rng = np.random.default_rng(1)
    vertices, faces = rng.normal(size=(50, 3)), rng.integers(0, 50, size=(70, 3))
    v, f = unpack(pack(vertices, faces))
    assert np.array_equal(v, vertices) and np.array_equal(f, faces) and f.dtype == np.int64
    assert not v.flags.writeable and not f.flags.writeable
    with pytest.raises(ValueError):
        unpack(pack(vertices, faces)[:-1])


def test_the_memory_store_is_bounded_by_bytes_and_time():
    asyncio.run(_memory_store())


async def _memory_store():
    clock = Clock()
    size = _asset(100, 0).nbytes
    store = MemoryAssetStore(budget=3 * size, ttl_s=10, clock=clock)
    for tag in range(3):
        await store.put(_asset(100, tag))
    assert len(store) == 3
    assert (await store.arrays({_asset(1, 0).meta["id"]}))  # 0 is now the most recently used
    await store.put(_asset(100, 3))
    ids = [_asset(1, t).meta["id"] for t in range(4)]
    assert [await store.meta(i) is not None for i in ids] == [True, False, True, True]
    clock.now = 5
    assert await store.renew(ids[3])
    clock.now = 11
    assert [await store.meta(i) is not None for i in ids] == [False, False, False, True]
    clock.now = 16
    assert await store.meta(ids[3]) is None and await store.renew(ids[3]) is None
    with pytest.raises(TooLarge):
        await store.put(_asset(1000, 9))


def test_the_redis_store_forgets_no_later_than_redis(redis_url):
    asyncio.run(_redis_store(redis_url))


async def _redis_store(redis_url):
    from service.cache import redis_client

    client, clock = redis_client(redis_url), Clock()
    try:
        store = RedisAssetStore(client, ttl_s=100, recent_bytes=1 << 20, clock=clock)
        asset = _asset(10, 42)
        asset_id = asset.meta["id"]
        await store.put(asset)
        other = RedisAssetStore(client, ttl_s=100, recent_bytes=1 << 20, clock=clock)
        v, f = (await other.arrays({asset_id}))[asset_id]
        assert np.array_equal(v, asset.vertices) and np.array_equal(f, asset.faces)
        await client.expire(f"sdf:asset:{asset_id}:data", 1)
        await client.expire(f"sdf:asset:{asset_id}:meta", 1)
        assert asset_id in await other.arrays({asset_id})  # from its own recent copy...
        clock.now = 101  # ...until Redis' key would have expired
        await client.delete(f"sdf:asset:{asset_id}:data", f"sdf:asset:{asset_id}:meta")
        assert await other.arrays({asset_id}) == {} and await store.renew(asset_id) is None
    finally:
        await client.aclose()
