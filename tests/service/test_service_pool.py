"""The process pool: bounded queue, timeouts that really stop the work, recovery from dead workers."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from svc_helpers import HEAVY, HEAVY_BOUNDS, make_client

from service.workers import Pool, Saturated, TimedOut, WorkerLost


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def gone(pid: int, within: float = 3.0) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.02)
    return False


def run(coroutine):
    return asyncio.run(coroutine)


def test_timeout_kills_the_worker_and_frees_the_cpu():
    async def scenario():
        pool = Pool(1, 2)
        await pool.start()
        try:
            (old,) = pool.pids
            task = asyncio.create_task(pool.run("spin", (30.0,), timeout=0.6))
            await asyncio.sleep(0.4)
            burning = cpu_seconds(old)
            assert burning > 0.1  # the worker was really computing
            start = time.monotonic()
            with pytest.raises(TimedOut):
                await task
            assert time.monotonic() - start < 1.0
            assert gone(old), "the timed-out worker is still running"
            (new,) = pool.pids
            assert new != old and pool.restarts == 1
            assert (await pool.run("spin", (0.01,), timeout=5))["iterations"] > 0  # the replacement works
            await asyncio.sleep(0.3)
            assert cpu_seconds(new) < 0.3  # and it is idle, not burning leftover work
        finally:
            await pool.close()

    run(scenario())


def test_queue_is_bounded_and_fifo():
    async def scenario():
        pool = Pool(1, 1)
        await pool.start()
        try:
            running = asyncio.create_task(pool.run("spin", (0.5,), timeout=5))
            await asyncio.sleep(0.05)
            waiting = asyncio.create_task(pool.run("spin", (0.01,), timeout=5))
            await asyncio.sleep(0.05)
            assert pool.busy == 1 and pool.queued == 1
            with pytest.raises(Saturated):
                await pool.run("spin", (0.01,), timeout=5)
            uncounted = asyncio.create_task(pool.run("spin", (0.01,), timeout=5, counted=False))
            await asyncio.gather(running, waiting, uncounted)
            assert pool.busy == 0 and pool.queued == 0
        finally:
            await pool.close()

    run(scenario())


def test_waiting_past_the_deadline_is_saturated_not_a_timeout():
    """A request that never got a worker answers 503 (retry), not 504; a job that waited is a timeout."""
    async def scenario():
        pool = Pool(1, 4)
        await pool.start()
        try:
            running = asyncio.create_task(pool.run("spin", (0.6,), timeout=5))
            await asyncio.sleep(0.05)
            with pytest.raises(Saturated) as caught:
                await pool.run("spin", (0.01,), timeout=0.2)
            assert caught.value.reason == "wait"
            with pytest.raises(Saturated):
                await pool.run("spin", (0.01,), timeout=5, wait_s=0.1)
            with pytest.raises(TimedOut):
                await pool.run("spin", (0.01,), timeout=0.2, counted=False)
            await running
            assert pool.restarts == 0 and pool.queued == 0
        finally:
            await pool.close()

    run(scenario())


def test_a_worker_killed_mid_task_is_replaced():
    async def scenario():
        pool = Pool(1, 1)
        await pool.start()
        try:
            (old,) = pool.pids
            task = asyncio.create_task(pool.run("spin", (10.0,), timeout=10))
            await asyncio.sleep(0.2)
            os.kill(old, signal.SIGKILL)
            with pytest.raises(WorkerLost):
                await task
            assert pool.pids[0] != old and pool.alive == 1
            result = await pool.run("spin", (0.01,), timeout=5)  # the new worker does work
            assert set(result) == {"iterations"} and result["iterations"] > 0
        finally:
            await pool.close()

    run(scenario())


def test_a_cancelled_caller_stops_its_work():
    async def scenario():
        pool = Pool(1, 1)
        await pool.start()
        try:
            (old,) = pool.pids
            task = asyncio.create_task(pool.run("spin", (30.0,), timeout=60))
            await asyncio.sleep(0.2)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            assert gone(old)
            assert (await pool.run("spin", (0.01,), timeout=5))["iterations"] > 0
        finally:
            await pool.close()

    run(scenario())


def test_http_timeout_is_504_and_the_next_request_works():
    with make_client(max_resolution=256, request_timeout_s=0.5) as c:
        pool = c.app.state.services.pool
        (old,) = pool.pids
        start = time.monotonic()
        r = c.post("/v1/mesh", json={"scene": HEAVY, "bounds": HEAVY_BOUNDS, "resolution": 256})
        assert r.status_code == 504 and time.monotonic() - start < 2.0
        body = r.json()
        assert body["setting"] == "SDF_REQUEST_TIMEOUT_S" and body["limit_value"] == 0.5
        assert gone(old) and pool.pids[0] != old
        ok = c.post("/v1/mesh", json={"scene": {"type": "sphere", "radius": 1}, "resolution": 12})
        assert ok.status_code == 200
        metrics = c.get("/metrics").text
        assert 'sdf_worker_restarts_total{reason="timeout"} 1.0' in metrics


def test_http_saturation_is_503_with_retry_after():
    with make_client(max_resolution=256, queue=0) as c:
        results = {}

        def heavy():
            results["heavy"] = c.post("/v1/mesh", json={"scene": HEAVY, "bounds": HEAVY_BOUNDS,
                                                        "resolution": 128, "format": "stl"})

        thread = threading.Thread(target=heavy)
        thread.start()
        deadline = time.monotonic() + 5
        while c.app.state.services.pool.busy == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        r = c.post("/v1/mesh", json={"scene": {"type": "sphere", "radius": 1}, "resolution": 13})
        assert r.status_code == 503 and r.headers["retry-after"] == "2"
        assert r.headers["content-type"] == "application/problem+json"
        ready = c.get("/readyz")
        assert ready.status_code == 503 and "queue is full" in ready.json()["detail"]
        thread.join()
        assert results["heavy"].status_code == 200
        assert c.get("/readyz").status_code == 200
