"""With SDF_REDIS_URL: the cache and job state are shared, so any replica answers for any job.

Starts a real redis-server on loopback (conftest); skipped without one unless CI is set.
"""

from __future__ import annotations

import time

from svc_helpers import free_port, make_client

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


def test_two_replicas_share_the_cache(redis_url):
    body = {"scene": TORUS, "resolution": 22, "format": "stl"}
    with make_client(redis_url=redis_url) as a, make_client(redis_url=redis_url) as b:
        assert a.get("/readyz").json()["cache"] == "redis"
        first = a.post("/v1/mesh", json=body)
        assert first.status_code == 200 and first.headers["x-cache"] == "miss"
        second = b.post("/v1/mesh", json=body)
        assert second.headers["x-cache"] == "hit" and second.content == first.content
        assert second.headers["x-mesh-triangles"] == first.headers["x-mesh-triangles"]
        assert second.headers["content-type"] == "model/stl"


def test_a_job_started_on_one_replica_is_answered_by_another(redis_url):
    body = {"scene": {**TORUS, "minor_radius": 0.31}, "resolution": 40, "format": "glb"}
    with make_client(redis_url=redis_url) as a, make_client(redis_url=redis_url) as b:
        location = a.post("/v1/jobs", json=body).headers["location"]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            job = b.get(location).json()
            if job["status"] in ("done", "failed"):
                break
            time.sleep(0.05)
        assert job["status"] == "done", job
        result = b.get(location + "/result")
        assert result.status_code == 200 and result.headers["content-type"] == "model/gltf-binary"
        assert result.content == a.post("/v1/mesh", json=body).content


def test_job_failures_are_shared_too(redis_url):
    with make_client(redis_url=redis_url, max_resolution=192, job_timeout_s=0.3) as a, \
            make_client(redis_url=redis_url) as b:
        heavy = {"scene": {"type": "gyroid", "period": 0.4, "thickness": 0.05},
                 "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]}, "resolution": 192}
        location = a.post("/v1/jobs", json=heavy).headers["location"]
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and b.get(location).json()["status"] not in ("done", "failed"):
            time.sleep(0.05)
        job = b.get(location).json()
        assert job["status"] == "failed" and job["error"]["status"] == 504


def test_redis_down_is_not_ready_but_meshing_still_works():
    dead = f"redis://127.0.0.1:{free_port()}/0"
    with make_client(redis_url=dead) as c:
        ready = c.get("/readyz")
        assert ready.status_code == 503 and "Redis" in ready.json()["detail"]
        r = c.post("/v1/mesh", json={"scene": TORUS, "resolution": 12})
        assert r.status_code == 200 and r.headers["x-cache"] == "miss"
        job = c.post("/v1/jobs", json={"scene": TORUS, "resolution": 12})
        assert job.status_code == 503 and job.headers["retry-after"]
