"""Running a task on the pool from a route: pool outcomes become problems, stages become timings."""

from __future__ import annotations

import logging
import time

from service.observe import Metrics
from service.problems import Problem, invalid, over_limit
from service.workers import Pool, Saturated, TaskFailed, TimedOut, WorkerLost

RETRY_AFTER_S = 2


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


def saturated(what: str = "request") -> Problem:
    return Problem(503, f"every worker is busy and the queue is full; retry this {what} in "
                   f"{RETRY_AFTER_S} s", "saturated", headers={"Retry-After": str(RETRY_AFTER_S)})


def timed_out(timeout_s: float, setting: str = "SDF_REQUEST_TIMEOUT_S") -> Problem:
    return Problem(504, f"the work ran past the time limit of {timeout_s:g} s and was stopped; ask for a "
                   "lower resolution or a simpler scene, or use POST /v1/jobs for long work",
                   "timeout", limit=setting.removeprefix("SDF_").lower(), limit_value=timeout_s,
                   setting=setting)


def task_problem(exc: Exception, timeout_s: float, setting: str = "SDF_REQUEST_TIMEOUT_S") -> Problem:
    """The problem a pool exception stands for."""
    if isinstance(exc, Saturated):
        return saturated()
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
        if exc.tag == "memory":
            return over_limit("memory", None, "the work needs more memory than a worker has; ask for a "
                              "lower resolution")
    return Problem(500, "the work failed unexpectedly; it has been logged", "internal-error")


async def run(pool: Pool, metrics: Metrics, kind: str, args: tuple, timeout_s: float, **options):
    """``pool.run`` with its outcomes as problems (503, 504, 413, 422) and the queue wait timed."""
    try:
        return await pool.run(kind, args, timeout_s, **options)
    except (Saturated, TimedOut, WorkerLost) as exc:
        metrics.rejected.labels(_REASONS[type(exc)]).inc()
        raise task_problem(exc, timeout_s) from None
    except TaskFailed as exc:
        if exc.tag == "error":
            logging.getLogger("service.workers").error("task %s failed in the worker:\n%s", kind, exc.value)
        raise task_problem(exc, timeout_s) from None


_REASONS = {Saturated: "saturated", TimedOut: "timeout", WorkerLost: "worker_lost"}
