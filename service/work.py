"""Running a task on the pool from a route: pool outcomes become problems, stages become timings.

The task runs under the caller's share of the pool (``service.clients.CALLER``: its API key or
address), and its connection is watched meanwhile: a client that disconnects cancels the task,
which kills its worker (the CPU is free again within ``DISCONNECT_POLL_S`` + the pool's poll).
"""

from __future__ import annotations

import asyncio
import logging
import time

from service.clients import CALLER
from service.observe import Metrics
from service.problems import Problem, invalid, over_limit
from service.workers import Pool, Saturated, TaskFailed, TimedOut, WorkerLost

RETRY_AFTER_S = 2
DISCONNECT_POLL_S = 0.2  # how often a waiting request checks that its client is still there
_SATURATED = {
    "queue": "every worker is busy and the queue is full",
    "client": "this client already holds its share of the workers and the queue (SDF_CLIENT_SHARE)",
    "wait": "no worker became free within SDF_QUEUE_WAIT_S",
}


class Timings:
    """Stage durations for the ``Server-Timing`` header (milliseconds, in the order measured)."""

    def __init__(self):
        self.stages: list[tuple[str, float, str | None]] = []
        self._mark = time.perf_counter()

    def lap(self, name: str, desc: str | None = None) -> None:
        now = time.perf_counter()
        self.stages.append((name, (now - self._mark) * 1000, desc))
        self._mark = now

    def add(self, name: str, seconds: float) -> None:
        self.stages.append((name, seconds * 1000, None))

    def restart(self) -> None:
        self._mark = time.perf_counter()

    def header(self) -> str:
        parts = []
        for name, ms, desc in self.stages:
            label = f';desc="{desc}"' if desc else ""
            parts.append(f"{name}{label};dur={ms:.2f}")
        return ", ".join(parts)


def saturated(what: str = "request", reason: str = "queue") -> Problem:
    return Problem(503, f"{_SATURATED.get(reason, _SATURATED['queue'])}; retry this {what} in "
                   f"{RETRY_AFTER_S} s", "saturated", headers={"Retry-After": str(RETRY_AFTER_S)},
                   reason=reason)


def timed_out(timeout_s: float, setting: str = "SDF_REQUEST_TIMEOUT_S") -> Problem:
    return Problem(504, f"the work ran past the time limit of {timeout_s:g} s and was stopped; ask for a "
                   "lower resolution or a simpler scene, or use POST /v1/jobs for long work",
                   "timeout", limit=setting.removeprefix("SDF_").lower(), limit_value=timeout_s,
                   setting=setting)


def task_problem(exc: Exception, timeout_s: float, setting: str = "SDF_REQUEST_TIMEOUT_S") -> Problem:
    """The problem a pool exception stands for."""
    if isinstance(exc, Saturated):
        return saturated(reason=exc.reason)
    if isinstance(exc, TimedOut):
        return timed_out(timeout_s, setting)
    if isinstance(exc, WorkerLost):
        return Problem(503, "the worker doing this request stopped (out of memory, or killed); retry "
                       "with a smaller request", "worker-lost", headers={"Retry-After": str(RETRY_AFTER_S)})
    if isinstance(exc, TaskFailed):
        if exc.tag == "scene":
            errors = [{**e, "pointer": "/scene" + e["pointer"] if e.get("kind") != "unbounded" else "/bounds"}
                      for e in exc.value]
            return invalid(errors)
        if exc.tag == "value":
            return invalid([{"pointer": "", "message": str(exc.value), "kind": "value_error"}])
        if exc.tag == "memory":  # value: the worker's ceiling in bytes
            return over_limit("worker_memory_bytes", exc.value, "the work needs more memory than a worker's "
                              "ceiling (SDF_WORKER_MEMORY_BYTES) allows; ask for a "
                              "lower resolution")
    return Problem(500, "the work failed unexpectedly; it has been logged", "internal-error")


async def run(pool: Pool, metrics: Metrics, kind: str, args: tuple, timeout_s: float, **options):
    """``pool.run`` with its outcomes as problems (503, 504, 413, 422) and the queue wait timed; under
    the caller's share, stopped when the caller disconnects (then a 499 problem no one reads)."""
    caller = CALLER.get()
    if caller is not None:
        options.setdefault("client", caller.client)
    try:
        if caller is None:
            return await pool.run(kind, args, timeout_s, **options)
        return await _unless_disconnected(caller.request, pool.run(kind, args, timeout_s, **options))
    except (Saturated, TimedOut, WorkerLost) as exc:
        metrics.rejected.labels(_REASONS[type(exc)]).inc()
        raise task_problem(exc, timeout_s) from None
    except TaskFailed as exc:
        if exc.tag == "error":
            logging.getLogger("service.workers").error("task %s failed in the worker:\n%s", kind, exc.value)
        raise task_problem(exc, timeout_s) from None


_REASONS = {Saturated: "saturated", TimedOut: "timeout", WorkerLost: "worker_lost"}


class Disconnected(Problem):
    """The client went away while its work ran or waited; the work was stopped."""

    def __init__(self):
        super().__init__(499, "the client closed the connection; its work was stopped", "client-closed",
                         title="Client Closed Request")


async def _unless_disconnected(request, work):
    """Awaits ``work``, polling ``request.is_disconnected()``; a disconnect cancels it."""
    task = asyncio.ensure_future(work)
    try:
        while True:
            done, _ = await asyncio.wait({task}, timeout=DISCONNECT_POLL_S)
            if done:
                return task.result()
            if await request.is_disconnected():
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                logging.getLogger("service.workers").info("client disconnected: its work was stopped")
                raise Disconnected()
    finally:
        if not task.done():  # we were cancelled ourselves (shutdown): stop the work too
            task.cancel()
