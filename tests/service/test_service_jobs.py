"""Jobs in process: 202 + Location, progress from the mesher, result as /v1/mesh gives it, failures,
expiry."""

from __future__ import annotations

import time

from svc_helpers import HEAVY, HEAVY_BOUNDS, make_client

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


def wait(client, location: str, timeout: float = 30.0) -> tuple[dict, list[float]]:
    seen, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(location).json()
        seen.append(job["progress"])
        if job["status"] in ("done", "failed"):
            return job, seen
        time.sleep(0.02)
    raise AssertionError(f"job did not finish: {job}")


def job_and_direct(client, body: dict):
    """The same request as a finished job's result and as a direct /v1/mesh answer (both 200)."""
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    job, _ = wait(client, r.headers["location"])
    assert job["status"] == "done", job
    result = client.get(job["result"])
    direct = client.post("/v1/mesh", json=body)
    assert result.status_code == direct.status_code == 200
    return result, direct


def test_job_lifecycle_and_result_matches_mesh(client):
    body = {"scene": TORUS, "resolution": 40, "format": "ply"}
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202
    created = r.json()
    assert r.headers["location"] == created["location"] == f"/v1/jobs/{created['id']}"
    assert created["status"] in ("queued", "done")
    job, _ = wait(client, r.headers["location"])
    assert job["status"] == "done" and job["progress"] == 1.0 and job["error"] is None
    assert job["result"] == f"{r.headers['location']}/result"
    assert job["expires_at"] > job["finished_at"] >= job["started_at"] >= job["created_at"] - 1e-3
    result = client.get(job["result"])
    direct = client.post("/v1/mesh", json=body)
    assert result.status_code == 200 and result.headers["content-type"] == "application/ply"
    assert result.content == direct.content
    assert result.headers["etag"] == direct.headers["etag"]
    assert result.headers["x-mesh-triangles"] == direct.headers["x-mesh-triangles"] == str(job["triangles"])
    again = client.post("/v1/jobs", json=body).json()  # cached: done at once
    assert again["status"] == "done"


def test_progress_rises_while_running():
    with make_client(max_resolution=192) as c:
        r = c.post("/v1/jobs", json={"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 160, "format": "stl"})
        job, seen = wait(c, r.headers["location"], 60)
        assert job["status"] == "done"
        running = [p for p in seen if 0 < p < 1]
        assert running, seen
        assert seen == sorted(seen)


def test_result_before_done_is_409_and_failures_say_why():
    with make_client(max_resolution=192, job_timeout_s=0.5) as c:
        r = c.post("/v1/jobs", json={"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 192})
        location = r.headers["location"]
        early = c.get(location + "/result")
        assert early.status_code == 409 and early.headers["content-type"] == "application/problem+json"
        job, _ = wait(c, location)
        assert job["status"] == "failed"
        assert job["error"]["status"] == 504 and "time limit" in job["error"]["detail"]
        late = c.get(location + "/result")
        assert late.status_code == 409 and "failed" in late.json()["detail"]


def test_invalid_jobs_are_refused_at_once(client):
    r = client.post("/v1/jobs", json={"scene": {"type": "sphere", "radius": -1}})
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/scene/radius"
    r = client.post("/v1/jobs", json={"scene": TORUS, "resolution": 10_000})
    assert r.status_code == 413


def test_finished_jobs_expire():
    with make_client(job_ttl_s=1) as c:
        r = c.post("/v1/jobs", json={"scene": TORUS, "resolution": 16})
        job, _ = wait(c, r.headers["location"])
        assert job["status"] == "done"
        time.sleep(1.2)
        assert c.get(r.headers["location"]).status_code == 404
        assert c.get(r.headers["location"] + "/result").status_code == 404


def test_too_many_jobs_is_503():
    with make_client(max_resolution=192, max_jobs=1) as c:
        first = c.post("/v1/jobs", json={"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 128})
        assert first.status_code == 202
        second = c.post("/v1/jobs", json={"scene": TORUS, "resolution": 17})
        assert second.status_code == 503 and second.headers["retry-after"]
