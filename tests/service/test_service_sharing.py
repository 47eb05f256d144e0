"""Holding up under abuse (SPEC 6.6, 6.7), on real server processes on 127.0.0.1:

- cancellation: DELETE /v1/jobs/{id} stops a running job's worker within a second;
- disconnects: a client that gives up on /v1/mesh, /v1/render, /v1/evaluate or /v1/verify frees
  its worker within a second;
- fair sharing: one client's flood of requests and jobs leaves another client served, with 503 and
  Retry-After (never a 504) for the flooder; wrong keys are throttled (429);
- kill -9 of the API process takes its workers and the fork server with it.

Every loop is bounded in count and time; only processes started here are signalled, by PID.
"""

from __future__ import annotations

import asyncio
import os
import signal
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from svc_helpers import HEAVY, HEAVY_BOUNDS, run_server

from service.workers import Pool, Saturated

TICK = os.sysconf("SC_CLK_TCK")
# many seconds of work each (the tests stop them long before they end)
SLOW_MESH = {"scene": {**HEAVY, "period": 0.3}, "bounds": HEAVY_BOUNDS, "resolution": 256}
SLOW_BODIES = {
    "mesh": SLOW_MESH,
    "render": {**SLOW_MESH, "width": 64, "height": 48},
    "evaluate": {"scene": {"type": "union", "smooth": 0.1, "children": [  # and a box: not all spheres,
        {"type": "sphere", "radius": 0.1, "center": [i * 0.001, 0, 0]} for i in range(2000)]  # so the
        + [{"type": "box", "size": [0.1, 0.1, 0.1], "center": [5, 5, 5]}]},  # numpy path, seconds of it
        "points": [[0.001 * i, 0.5, 0.25] for i in range(100_000)], "gradient": True},
    "verify": {"scene": {"type": "union", "children": [
        {"type": "intersection", "children": [{**HEAVY, "period": 0.3}, {"type": "sphere", "radius": 1}]},
        {"type": "box", "size": [1, 1, 1]}]}, "resolution": 256},
}


# --- processes ----------------------------------------------------------------------------------


def _stat(pid: int) -> list[str] | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None


def alive(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] not in ("Z", "X")


def cpu_s(pid: int) -> float:
    fields = _stat(pid)
    return 0.0 if fields is None else (int(fields[11]) + int(fields[12])) / TICK


def children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields is not None and int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def workers_of(server_pid: int) -> list[int]:
    """The mesh workers of a server: the children of its fork server."""
    return [w for child in children(server_pid) for w in children(child)]


def busy_worker(server_pid: int, within_s: float = 10.0) -> int:
    """The worker that burns CPU (waits for one, bounded)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        before = {w: cpu_s(w) for w in workers_of(server_pid)}
        time.sleep(0.2)
        burning = [w for w, t in before.items() if cpu_s(w) - t > 0.05]
        if burning:
            return burning[0]
    raise AssertionError("no worker got busy")


def seconds_until_gone(pid: int, limit_s: float = 5.0) -> float:
    start = time.monotonic()
    while alive(pid) and time.monotonic() - start < limit_s:
        time.sleep(0.01)
    return time.monotonic() - start


def all_idle(server_pid: int) -> bool:
    before = {w: cpu_s(w) for w in workers_of(server_pid)}
    time.sleep(0.3)
    return all(cpu_s(w) - t < 0.05 for w, t in before.items())


# --- the pool's shares (in process) -------------------------------------------------------------


def test_pool_shares_between_clients_and_between_jobs_and_requests():
    async def scenario():
        pool = Pool(2, 4, client_share=0.5, job_share=0.5, lend_idle=False)
        await pool.start()
        try:
            assert (pool.client_workers, pool.client_queue, pool.job_workers) == (1, 2, 1)
            a1 = asyncio.create_task(pool.run("spin", (0.4,), 5, client="a"))
            await asyncio.sleep(0.05)
            a2 = asyncio.create_task(pool.run("spin", (0.01,), 5, client="a"))
            await asyncio.sleep(0.05)
            assert pool.held("a") == 1 and pool.queued == 1 and len(pool._idle) == 1  # a waits: its share
            start = time.monotonic()
            await pool.run("spin", (0.01,), 5, client="b")  # b takes the idle worker at once
            assert time.monotonic() - start < 0.3
            a3 = asyncio.create_task(pool.run("spin", (0.01,), 5, client="a"))
            await asyncio.sleep(0.02)
            with pytest.raises(Saturated) as caught:  # a's share of the queue (2) is used
                await pool.run("spin", (0.01,), 5, client="a")
            assert caught.value.reason == "client"
            await asyncio.gather(a1, a2, a3)
            job = asyncio.create_task(pool.run("spin", (0.4,), 5, counted=False, client="c"))
            await asyncio.sleep(0.05)
            other_job = asyncio.create_task(pool.run("spin", (0.01,), 5, counted=False, client="d"))
            await asyncio.sleep(0.05)
            assert pool.jobs_busy == 1 and pool.queued == 1  # jobs hold at most half the workers
            start = time.monotonic()
            await pool.run("spin", (0.01,), 5, client="e")  # a request still gets a worker at once
            assert time.monotonic() - start < 0.3
            await asyncio.gather(job, other_job)
            assert pool.busy == 0 and pool.jobs_busy == 0 and not pool._held
        finally:
            await pool.close()

    asyncio.run(scenario())


def test_a_lone_client_borrows_idle_workers_and_gives_them_back_when_another_waits():
    """Shares bind only under contention: a's second task runs on the idle worker, and b, within its
    share, takes it back at once (a's task is stopped and runs again later), not after its 2 s."""
    async def scenario():
        pool = Pool(2, 4, client_share=0.5, job_share=0.5)
        await pool.start()
        try:
            a1 = asyncio.create_task(pool.run("spin", (0.6,), 10, client="a"))
            await asyncio.sleep(0.05)
            a2 = asyncio.create_task(pool.run("spin", (2.0,), 10, client="a"))
            await asyncio.sleep(0.1)
            assert pool.held("a") == 2 and not pool._idle and pool.queued == 0  # lent, not queued
            start = time.monotonic()
            await pool.run("spin", (0.01,), 5, client="b")
            took = time.monotonic() - start
            print(f"\nlent worker taken back: b served in {took:.2f} s")
            assert took < 1.0 and pool.restarts == 1
            await asyncio.gather(a1, a2)  # a2 ran again, to its end
            job = asyncio.create_task(pool.run("spin", (0.3,), 5, counted=False, client="c"))
            other_job = asyncio.create_task(pool.run("spin", (0.01,), 5, counted=False, client="d"))
            await asyncio.sleep(0.1)
            assert pool.jobs_busy == 1 and pool.queued == 1 and len(pool._idle) == 1  # jobs never borrow
            await asyncio.gather(job, other_job)
            assert pool.busy == 0 and not pool._held and not pool._lent
        finally:
            await pool.close()

    asyncio.run(scenario())


# --- cancellation and disconnects ---------------------------------------------------------------


def test_delete_cancels_a_running_job_within_a_second_and_removes_ended_ones():
    env = {"SDF_WORKERS": "1", "SDF_MAX_RESOLUTION": "256"}
    with run_server(env) as (base, process), httpx.Client(base_url=base, timeout=10) as http:
        created = http.post("/v1/jobs", json=SLOW_MESH)
        assert created.status_code == 202
        location = created.headers["location"]
        worker = busy_worker(process.pid)
        assert http.get(location).json()["status"] == "running"
        start = time.monotonic()
        cancelled = http.delete(location)
        assert cancelled.status_code == 202 and cancelled.json()["status"] == "cancelled"
        seconds_until_gone(worker)
        freed = time.monotonic() - start
        print(f"\ncancel: the job's worker was gone {freed:.2f} s after DELETE was sent")
        assert not alive(worker) and freed < 1.0
        assert http.get(location).json()["status"] == "cancelled"
        result = http.get(location + "/result")
        assert result.status_code == 409 and "cancelled" in result.json()["detail"]
        assert all_idle(process.pid) and len(workers_of(process.pid)) == 1  # replaced, and idle
        assert http.delete(location).status_code == 204  # ended: removed with its result
        assert http.get(location).status_code == 404 and http.delete(location).status_code == 404
        assert http.delete("/v1/jobs/" + "0" * 32).status_code == 404
        done = http.post("/v1/jobs", json={"scene": {"type": "sphere", "radius": 1}, "resolution": 16})
        for _ in range(200):
            if http.get(done.headers["location"]).json()["status"] == "done":
                break
            time.sleep(0.05)
        assert http.delete(done.headers["location"]).status_code == 204
        assert http.get(done.headers["location"] + "/result").status_code == 404


@pytest.mark.parametrize("route", ["mesh", "render", "evaluate", "verify"])
def test_a_client_that_disconnects_frees_its_worker_within_a_second(route):
    env = {"SDF_WORKERS": "1", "SDF_MAX_RESOLUTION": "256"}
    with run_server(env) as (base, process):
        gave_up = []

        def impatient():
            try:
                httpx.post(f"{base}/v1/{route}", json=SLOW_BODIES[route], timeout=httpx.Timeout(10, read=2.0))
            except httpx.ReadTimeout:
                gave_up.append(time.monotonic())  # httpx closes the connection here

        thread = threading.Thread(target=impatient)
        thread.start()
        worker = busy_worker(process.pid)
        thread.join(15)
        assert gave_up, f"/v1/{route} finished before the client gave up: make its body slower"
        seconds_until_gone(worker)
        freed = time.monotonic() - gave_up[0]
        print(f"\n/v1/{route}: the worker was gone {freed:.2f} s after the client disconnected")
        assert not alive(worker) and freed < 1.0, freed
        assert all_idle(process.pid)
        ok = httpx.post(f"{base}/v1/mesh", json={"scene": {"type": "sphere", "radius": 1}, "resolution": 16})
        assert ok.status_code == 200


# --- fair sharing ---------------------------------------------------------------------------------


def test_a_flood_from_one_client_leaves_another_served():
    """Alice floods 2 workers with 10 heavy requests and 6 jobs; Bob's small meshes stay fast. Past her
    share, Alice's requests run on the worker nobody else wants (SDF_LEND_IDLE) until Bob asks for it."""
    env = {"SDF_WORKERS": "2", "SDF_QUEUE": "4", "SDF_MAX_JOBS": "4", "SDF_MAX_RESOLUTION": "256",
           "SDF_API_KEY": "alice-key,bob-key", "SDF_QUEUE_WAIT_S": "3", "SDF_REQUEST_TIMEOUT_S": "20"}
    alice, bob = {"X-API-Key": "alice-key"}, {"X-API-Key": "bob-key"}
    with run_server(env) as (base, process):
        jobs = [httpx.post(f"{base}/v1/jobs", headers=alice, timeout=10,
                           json={**SLOW_MESH, "scene": {**SLOW_MESH["scene"], "offset": i * 1e-3}})
                for i in range(6)]
        assert [j.status_code for j in jobs].count(202) == 2  # half of SDF_MAX_JOBS
        assert all(j.status_code == 503 and j.headers["retry-after"] for j in jobs if j.status_code != 202)

        def flood(i):
            r = httpx.post(f"{base}/v1/mesh", headers=alice, timeout=30,
                           json={**SLOW_MESH, "resolution": 160, "scene": {**HEAVY, "offset": 0.1 + i * 1e-3}})
            return r.status_code, r.headers.get("retry-after")

        latencies = []
        with ThreadPoolExecutor(10) as pool:
            flooding = [pool.submit(flood, i) for i in range(10)]
            time.sleep(1.0)
            for i in range(8):
                start = time.monotonic()
                r = httpx.post(f"{base}/v1/mesh", headers=bob, timeout=30,
                               json={"scene": {"type": "sphere", "radius": 1 + i * 1e-3}, "resolution": 48})
                latencies.append(time.monotonic() - start)
                assert r.status_code == 200, r.text
            outcomes = [f.result() for f in flooding]
        statuses = [s for s, _ in outcomes]
        print(f"\nflood: Bob's latency median {statistics.median(latencies):.2f} s, max {max(latencies):.2f} s "
              f"over {len(latencies)} meshes; Alice's requests {sorted(statuses)}")
        assert max(latencies) < 3.0
        assert 504 not in statuses and 503 in statuses
        assert all(ra for s, ra in outcomes if s == 503)
        for job in jobs:
            if job.status_code == 202:
                httpx.delete(base + job.headers["location"])


def test_repeated_wrong_keys_are_throttled_per_forwarded_address():
    env = {"SDF_API_KEY": "right", "SDF_AUTH_FAILURES": "5", "SDF_TRUSTED_PROXIES": "127.0.0.1"}
    with run_server(env) as (base, _), httpx.Client(base_url=base, timeout=10) as http:
        attacker = {"X-Forwarded-For": "203.0.113.7", "X-API-Key": "guess"}
        assert [http.get("/v1/nodes", headers=attacker).status_code for _ in range(5)] == [401] * 5
        throttled = http.get("/v1/nodes", headers=attacker)
        assert throttled.status_code == 429 and 0 < int(throttled.headers["retry-after"]) <= 60
        assert throttled.headers["content-type"] == "application/problem+json"
        spoof = {"X-Forwarded-For": "203.0.113.7, 198.51.100.2", "X-API-Key": "guess"}
        assert http.get("/v1/nodes", headers=spoof).status_code == 401  # the proxy saw 198.51.100.2
        other = {"X-Forwarded-For": "198.51.100.9", "X-API-Key": "right"}
        assert http.get("/v1/nodes", headers=other).status_code == 200
        assert http.get("/healthz").status_code == 200


# --- the API process dies ----------------------------------------------------------------------------


def test_kill_9_of_the_api_process_takes_its_workers_with_it():
    """A busy worker that sends no progress (a long /v1/evaluate) and the fork server go too."""
    env = {"SDF_WORKERS": "2", "SDF_MAX_RESOLUTION": "256"}
    with run_server(env) as (base, process):
        def evaluate():
            try:
                httpx.post(f"{base}/v1/evaluate", json=SLOW_BODIES["evaluate"], timeout=30)
            except httpx.HTTPError:
                pass  # the server is killed under it

        thread = threading.Thread(target=evaluate, daemon=True)
        thread.start()
        busy_worker(process.pid)
        ours = children(process.pid) + workers_of(process.pid)
        assert len(workers_of(process.pid)) == 2
        os.kill(process.pid, signal.SIGKILL)
        process.wait(5)
        start = time.monotonic()
        while any(alive(p) for p in ours) and time.monotonic() - start < 5:
            time.sleep(0.02)
        left = [p for p in ours if alive(p)]
        print(f"\nkill -9: {len(ours)} child processes gone {time.monotonic() - start:.2f} s after the API died")
        for pid in left:  # do not leave them running if the test fails
            os.kill(pid, signal.SIGKILL)
        assert not left and time.monotonic() - start < 3.0
