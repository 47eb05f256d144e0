"""A Redis that stalls (SIGSTOP of a redis-server started here, SIGCONT after): the service keeps
meshing (cache misses), jobs answer 503 at once, no request waits for Redis's socket to give up,
and a job that ended meanwhile is reported failed (then recorded so once Redis is back), never
left "running" until its time to live. Also: DELETE from any replica cancels the job on its owner.
"""

from __future__ import annotations

import json
import os
import signal
import time

import httpx
from svc_helpers import HEAVY, HEAVY_BOUNDS, redis_server, run_server
from test_service_sharing import SLOW_MESH, alive, busy_worker, seconds_until_gone


def _stored(url: str, job_id: str) -> dict | None:
    import redis

    with redis.Redis.from_url(url, socket_timeout=2) as r:
        data = r.get(f"sdf:job:{job_id}")
    return None if data is None else json.loads(data)


def test_a_stalled_redis_costs_no_request_its_timeout_and_loses_no_job_state():
    with redis_server("sdf-redis-stall-") as (url, redis_pid):
        env = {"SDF_REDIS_URL": url, "SDF_WORKERS": "2", "SDF_MAX_RESOLUTION": "256", "SDF_JOB_HEARTBEAT_S": "1",
               "SDF_CLIENT_SHARE": "1"}  # the job must not hold this client's share of the workers
        with run_server(env) as (base, _), httpx.Client(base_url=base, timeout=30) as http:
            body = {"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 160}  # ~1-2 s of meshing
            job = http.post("/v1/jobs", json=body)
            assert job.status_code == 202
            location, job_id = job.headers["location"], job.json()["id"]
            os.kill(redis_pid, signal.SIGSTOP)
            try:
                meshes, refused = [], []
                stall_start = time.monotonic()
                for i in range(6):
                    start = time.monotonic()
                    r = http.post("/v1/mesh", json={"scene": {"type": "sphere", "radius": 1 + i * 1e-3},
                                                    "resolution": 24})
                    meshes.append(time.monotonic() - start)
                    assert r.status_code == 200 and r.headers["x-cache"] == "miss"
                    start = time.monotonic()
                    r = http.post("/v1/jobs", json={"scene": {"type": "sphere", "radius": 2 + i * 1e-3},
                                                    "resolution": 24})
                    refused.append(time.monotonic() - start)
                    assert r.status_code == 503 and r.headers["retry-after"], r.text
                for _ in range(100):  # the job ends meanwhile; its state cannot be recorded
                    status = http.get(location).json()
                    if status["status"] not in ("queued", "running"):
                        break
                    time.sleep(0.1)
                print(f"\nredis stalled: /v1/mesh {max(meshes):.2f} s at most (median "
                      f"{sorted(meshes)[len(meshes) // 2]:.2f} s), POST /v1/jobs 503 in {max(refused):.2f} s "
                      f"at most; the job reads {status['status']!r} "
                      f"{time.monotonic() - stall_start:.1f} s into the stall")
                assert max(meshes) < 2.5 and max(refused) < 2.5
                assert sum(meshes) + sum(refused) < 8  # one socket timeout, then the breaker answers
                assert status["status"] == "failed" and status["error"]["status"] == 503, status
            finally:
                os.kill(redis_pid, signal.SIGCONT)
            deadline = time.monotonic() + 15  # recorded once Redis answers again (breaker: 5 s)
            stored = _stored(url, job_id)
            while stored["status"] in ("queued", "running") and time.monotonic() < deadline:
                time.sleep(0.2)
                stored = _stored(url, job_id)
            assert stored["status"] == "failed", stored
            assert http.get("/readyz").status_code == 200
            again = http.post("/v1/jobs", json={"scene": {"type": "sphere", "radius": 3}, "resolution": 24})
            assert again.status_code == 202


def test_any_replica_cancels_a_job_running_on_another(redis_url):
    env = {"SDF_REDIS_URL": redis_url, "SDF_WORKERS": "1", "SDF_MAX_RESOLUTION": "256"}
    with run_server(env) as (a, owner), run_server(env) as (b, _):
        location = httpx.post(f"{a}/v1/jobs", json=SLOW_MESH, timeout=10).headers["location"]
        worker = busy_worker(owner.pid)
        start = time.monotonic()
        cancelled = httpx.delete(b + location, timeout=10)
        assert cancelled.status_code == 202 and cancelled.json()["status"] == "cancelled"
        seconds_until_gone(worker)
        freed = time.monotonic() - start
        print(f"\ncancel through the other replica: the owner's worker was gone {freed:.2f} s after DELETE")
        assert not alive(worker) and freed < 1.0
        for base in (a, b):
            assert httpx.get(base + location).json()["status"] == "cancelled"
            assert httpx.get(base + location + "/result").status_code == 409
        assert httpx.delete(b + location).status_code == 204
        assert httpx.get(a + location).status_code == 404
