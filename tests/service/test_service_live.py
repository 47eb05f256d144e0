"""Against a real uvicorn process on 127.0.0.1: every endpoint over HTTP, liveness under load,
and schemathesis on the served OpenAPI document."""

from __future__ import annotations

import io
import json
import os
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import schemathesis
import trimesh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.generation.modes import GenerationMode

import sdf
from svc_helpers import HEAVY, HEAVY_BOUNDS, run_server

SPHERE = {"type": "sphere", "radius": 1}


def test_every_endpoint_over_http(server):
    with httpx.Client(base_url=server, timeout=30) as http:
        assert http.get("/healthz").json() == {"status": "ok"}
        assert http.get("/readyz").json()["status"] == "ready"
        for fmt, media in sdf.MEDIA_TYPES.items():
            r = http.post("/v1/mesh", json={"scene": SPHERE, "resolution": 16, "format": fmt})
            assert r.status_code == 200 and r.headers["content-type"] == media
            assert int(r.headers["x-mesh-triangles"]) > 0 and "mesh;dur=" in r.headers["server-timing"]
            if fmt in ("glb", "stl"):
                mesh = trimesh.load(io.BytesIO(r.content), file_type=fmt, force="mesh")
                assert mesh.is_watertight and len(mesh.faces) == int(r.headers["x-mesh-triangles"])
        again = http.post("/v1/mesh", json={"resolution": 16, "scene": {"radius": 1, "type": "sphere"}},
                          headers={"If-None-Match": r.headers["etag"] if fmt == "glb" else "*"})
        assert again.status_code == 304
        r = http.post("/v1/evaluate", json={"scene": SPHERE, "points": [[0, 0, 0]], "gradient": True})
        assert r.json()["values"] == [-1.0]
        assert http.post("/v1/validate", json={"scene": SPHERE}).json()["node_count"] == 1
        assert http.get("/v1/nodes").json()["count"] == len(sdf.NODE_TYPES)
        r = http.post("/v1/jobs", json={"scene": SPHERE, "resolution": 18, "format": "obj"})
        assert r.status_code == 202
        for _ in range(200):
            job = http.get(r.headers["location"]).json()
            if job["status"] == "done":
                break
            time.sleep(0.02)
        result = http.get(job["result"])
        assert result.status_code == 200 and result.headers["content-type"] == "model/obj"
        assert "sdf_http_requests_total" in http.get("/metrics").text
        assert http.get("/docs").status_code == 200
        assert http.get("/openapi.json").json()["paths"]["/v1/mesh"]
        r = http.post("/v1/mesh", content=b"{nope", headers={"content-type": "application/json"})
        assert r.status_code == 400 and r.headers["content-type"] == "application/problem+json"
        r = http.post("/v1/mesh", content=b"x" * 9_000_000, headers={"content-type": "application/json"})
        assert r.status_code == 413


def test_liveness_with_every_worker_busy(server):
    """1 worker, queue 2: five large meshes at once; /healthz keeps answering fast meanwhile."""
    heavy = {"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 96}
    outcomes, latencies, stop = [], [], threading.Event()

    def poll_health():
        with httpx.Client(base_url=server, timeout=5) as http:
            while not stop.is_set():
                start = time.perf_counter()
                r = http.get("/healthz")
                latencies.append((time.perf_counter() - start, r.status_code))
                time.sleep(0.02)

    def mesh(i):
        with httpx.Client(base_url=server, timeout=60) as http:
            body = {**heavy, "scene": {**HEAVY, "offset": i * 1e-3}}  # distinct: no cache hits
            r = http.post("/v1/mesh", json=body)
            return r.status_code, r.headers.get("retry-after"), len(r.content)

    poller = threading.Thread(target=poll_health)
    poller.start()
    try:
        with ThreadPoolExecutor(5) as pool:
            outcomes = list(pool.map(mesh, range(5)))
    finally:
        stop.set()
        poller.join()
    statuses = [status for status, _, _ in outcomes]
    assert len(outcomes) == 5 and set(statuses) <= {200, 503}, outcomes
    # one running and the client's share of the queue (SDF_CLIENT_SHARE 0.5 of 2) always complete
    assert statuses.count(200) >= 2, outcomes
    assert all(ra for status, ra, _ in outcomes if status == 503)
    assert all(size > 1000 for status, _, size in outcomes if status == 200)
    times = [t for t, status in latencies]
    print(f"\nliveness: {statistics.median(times) * 1000:.1f} ms median, {max(times) * 1000:.1f} ms max over "
          f"{len(times)} /healthz calls; heavy outcomes {statuses}")
    assert all(status == 200 for _, status in latencies)
    assert len(times) > 20, "healthz was not polled while the meshes ran"
    assert statistics.median(times) < 0.05 and max(times) < 1.0, (statistics.median(times), max(times))


# --- schemathesis on the served spec ----------------------------------------------------------


@pytest.fixture(scope="module")
def fuzz_schema():
    env = {"SDF_WORKERS": "2", "SDF_QUEUE": "8", "SDF_MAX_RESOLUTION": "12", "SDF_MAX_POINTS": "200",
           "SDF_MAX_BODY_BYTES": "65536", "SDF_REQUEST_TIMEOUT_S": "20", "SDF_MAX_NODES": "200",
           "SDF_MAX_DEPTH": "16", "SDF_MAX_IMAGE_SIZE": "256"}
    with run_server(env) as (base, process):
        served = httpx.get(base + "/openapi.json").json()
        schema = schemathesis.openapi.from_dict(bounded_recursion(served, base))
        schema.config.update(base_url=base)
        yield schema


FUZZ_LOG = os.environ.get("SDF_FUZZ_LOG")
SCENE = "#/components/schemas/SceneNode"
LEAF = "#/components/schemas/SceneLeaf"


def _refers_to_scene(schema) -> bool:
    return SCENE in json.dumps(schema)


def _swap(schema, old, new):
    return json.loads(json.dumps(schema).replace(f'"{old}"', f'"{new}"'))


def bounded_recursion(spec: dict, base: str) -> dict:
    """The served spec with scene trees cut at depth 2 for generation: node types with children
    get leaf children (hypothesis cannot generate from a 27-way recursive union in useful time)."""
    schemas = spec["components"]["schemas"]
    nodes = {t: ref.rsplit("/", 1)[1] for t, ref in schemas["SceneNode"]["discriminator"]["mapping"].items()}
    leaves = {t: name for t, name in nodes.items() if not _refers_to_scene(schemas[name])}
    assert len(leaves) >= 10 and len(leaves) < len(nodes)
    for name in set(nodes.values()) - set(leaves.values()):
        schemas[name] = _swap(schemas[name], SCENE, LEAF)
    schemas["SceneLeaf"] = {"oneOf": [{"$ref": f"#/components/schemas/{n}"} for n in leaves.values()]}
    spec["servers"] = [{"url": base}]
    return spec


OPERATIONS = [("POST", "/v1/mesh"), ("POST", "/v1/evaluate"), ("POST", "/v1/validate"), ("POST", "/v1/verify"),
              ("POST", "/v1/render"), ("GET", "/v1/nodes"),
              ("POST", "/v1/jobs"), ("GET", "/v1/jobs/{job_id}"), ("GET", "/v1/jobs/{job_id}/result"),
              ("GET", "/healthz"), ("GET", "/readyz"), ("GET", "/metrics")]
SCALE = int(os.environ.get("SDF_FUZZ_SCALE", "1"))  # e.g. 10 for a longer, randomized exploration
EXAMPLES = {"POST": 15 * SCALE, "GET": 4 * SCALE}


def check(case, response) -> None:
    status = response.status_code
    assert status < 500 or status in (503, 504), (
        f"{case.method} {case.path} -> {status}: {response.text[:500]}\n{case.as_curl_command()}")
    if status >= 400 and (status != 404 or "jobs" in case.path):
        content_type = {k.lower(): v for k, v in response.headers.items()}.get("content-type", [""])
        assert content_type[0].startswith("application/problem+json"), response.text
        body = json.loads(response.text)
        assert body["status"] == status and body["detail"]


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
@pytest.mark.parametrize("method, path", OPERATIONS)
def test_schemathesis_finds_no_server_error(fuzz_schema, method, path, mode):
    """Positive and negative cases from the served spec: never a 5xx other than 503/504."""
    operation = fuzz_schema[path][method]
    try:
        strategy = operation.as_strategy(generation_mode=mode)
    except Exception as exc:  # noqa: BLE001 - e.g. nothing negative to make of a parameterless GET
        pytest.skip(f"no {mode} cases for {method} {path}: {exc}")

    @given(strategy)
    @settings(max_examples=EXAMPLES[method], deadline=None, database=None, derandomize=SCALE == 1,
              suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate])
    def fuzz(case):
        start = time.perf_counter()
        response = case.call(timeout=60)
        if FUZZ_LOG:
            print(f"{time.perf_counter() - start:7.3f}s {response.status_code} {case.method} {case.path} "
                  f"{json.dumps(case.body, default=str)[:160] if case.body is not None else ''}", flush=True)
        check(case, response)

    try:
        fuzz()
    except Unsatisfiable:
        pytest.skip(f"schemathesis makes no {mode} cases for {method} {path}")
