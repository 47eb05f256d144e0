"""Two ``python -m service`` processes on loopback sharing one real redis-server, as replicas
behind the load balancer of docker-compose.yml do: any replica answers for any job and any
cached mesh, and a replica that dies does not leave its jobs "running"."""

from __future__ import annotations

import contextlib
import os
import signal
import time

import httpx

from svc_helpers import HEAVY, HEAVY_BOUNDS, run_server

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


@contextlib.contextmanager
def replicas(redis_url: str, **env):
    shared = {"SDF_REDIS_URL": redis_url, **env}
    with run_server(shared) as (a, pa), run_server(shared) as (b, pb):
        assert httpx.get(a + "/readyz").json()["cache"] == "redis"
        yield (a, pa), (b, pb)


def poll(base: str, location: str, until=("done", "failed"), within_s: float = 60) -> dict:
    deadline = time.monotonic() + within_s
    while True:
        job = httpx.get(base + location, timeout=10).json()
        if job["status"] in until or time.monotonic() > deadline:
            return job
        time.sleep(0.05)


def test_a_job_submitted_to_one_replica_is_polled_and_fetched_from_the_other(redis_url):
    body = {"scene": {**TORUS, "minor_radius": 0.27}, "resolution": 48, "format": "glb"}
    with replicas(redis_url) as ((a, _), (b, _)):
        created = httpx.post(a + "/v1/jobs", json=body, timeout=30)
        assert created.status_code == 202
        job = poll(b, created.headers["location"])
        assert job["status"] == "done" and job["triangles"] > 1000, job
        result = httpx.get(b + job["result"], timeout=30)
        assert result.status_code == 200 and result.headers["content-type"] == "model/gltf-binary"
        again = httpx.post(a + "/v1/mesh", json=body, timeout=30)  # the job filled the shared cache
        assert again.headers["x-cache"] == "hit" and again.content == result.content


def test_a_mesh_cached_by_one_replica_is_a_304_and_a_hit_on_the_other(redis_url):
    body = {"scene": {**TORUS, "minor_radius": 0.33}, "resolution": 40, "format": "stl"}
    with replicas(redis_url) as ((a, _), (b, _)):
        first = httpx.post(a + "/v1/mesh", json=body, timeout=30)
        assert first.status_code == 200 and first.headers["x-cache"] == "miss"
        etag = first.headers["etag"]
        conditional = httpx.post(b + "/v1/mesh", json=body, headers={"If-None-Match": etag}, timeout=30)
        assert conditional.status_code == 304 and conditional.headers["etag"] == etag
        assert conditional.content == b""
        hit = httpx.post(b + "/v1/mesh", json=body, timeout=30)
        assert hit.status_code == 200 and hit.headers["x-cache"] == "hit"
        assert hit.headers["etag"] == etag and hit.content == first.content


def test_a_job_whose_replica_dies_is_reported_failed_by_the_other(redis_url):
    body = {"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 192}
    with replicas(redis_url, SDF_JOB_HEARTBEAT_S="0.3") as ((a, process_a), (b, _)):
        location = httpx.post(a + "/v1/jobs", json=body, timeout=30).headers["location"]
        assert poll(b, location, until=("running", "done", "failed"))["status"] == "running"
        os.kill(process_a.pid, signal.SIGKILL)
        process_a.wait(10)
        killed = time.monotonic()
        job = poll(b, location, within_s=10)
        assert job["status"] == "failed", job
        assert job["error"]["status"] == 503 and "replica" in job["error"]["detail"]
        assert time.monotonic() - killed < 3, "the dead replica's job took too long to fail"
        assert httpx.get(b + location + "/result", timeout=10).status_code == 409
        assert httpx.get(b + "/healthz", timeout=10).status_code == 200

