"""Jobs: mesh work that outlives a request. State and results live in a store, in-process by
default or in Redis (so any replica can answer for any job).

A job is queued, then running (with the mesher's progress), then done or failed; finished jobs
and their results expire ``SDF_JOB_TTL_S`` seconds after they finish. The process that accepted
a job runs it; jobs wait for a worker in the same FIFO as requests but do not count against
``SDF_QUEUE`` (they are bounded by ``SDF_MAX_JOBS`` instead).

With a shared store each replica records a heartbeat (``sdf:replica:<id>``, refreshed every
``SDF_JOB_HEARTBEAT_S``, expiring after ``MISSED_BEATS`` of them) and stamps its jobs with its id:
a queued or running job whose owner's heartbeat has expired is reported failed by any replica,
instead of staying "running" until its time to live. A replica re-records its unfinished jobs at
each beat, so a queued or running job whose record is older than ``MISSED_BEATS`` beats is
reported failed too (its owner lost it); and a final state that could not be recorded (Redis
stalled) is kept here as failed and recorded again at each beat until Redis answers.

``DELETE /v1/jobs/{id}`` cancels (``cancel``): the owner replica cancels the job's task, which
stops its worker (killed and replaced within the pool's poll); any other replica sets the key
``sdf:job:<id>:cancel``, which the owner polls every ``CANCEL_POLL_S``. A job that has ended is
removed with its result.

Fair sharing: one client (``service.clients``) has at most ``SDF_CLIENT_SHARE`` of ``SDF_MAX_JOBS``
jobs queued or running, and jobs run under their client's share of the workers.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
import uuid
from collections import Counter

from service.cache import Cache, Entry
from service.clients import CALLER
from service.cluster import scheduler_for
from service.observe import Metrics
from service.problems import Problem
from service.settings import Settings
from service.work import task_problem
from service.workers import Pool, Saturated, TaskFailed, TimedOut, WorkerLost, share_of

log = logging.getLogger("service.jobs")
SAVE_INTERVAL_S = 0.25  # progress reaches a shared store at most this often
FINISHED_KEPT = 1000  # the in-process store keeps at most this many finished jobs
MISSED_BEATS = 3  # a replica silent for this many heartbeats is taken for dead
CANCEL_POLL_S = 0.25  # how often the owner of jobs looks for cancellations made on other replicas


class MemoryJobStore:
    backend = "memory"

    def __init__(self, result_bytes: int = 512 * 1024 * 1024):
        self._jobs: dict[str, dict] = {}
        self._results: dict[str, Entry] = {}  # in the order they finished: the oldest go first
        self.result_bytes, self.used = result_bytes, 0  # SDF_JOB_RESULT_BYTES, and the bytes held
        self._dropped: set[str] = set()  # jobs whose result went for the budget

    def _sweep(self) -> None:
        now = time.time()
        finished = [j for j in self._jobs.values() if j.get("expires_at")]
        expired = {j["id"] for j in finished if j["expires_at"] < now}
        if len(finished) - len(expired) > FINISHED_KEPT:
            oldest = sorted((j for j in finished if j["id"] not in expired), key=lambda j: j["finished_at"])
            expired |= {j["id"] for j in oldest[: len(oldest) - FINISHED_KEPT]}
        for job_id in expired:
            self._jobs.pop(job_id, None)
            self._drop_result(job_id)
            self._dropped.discard(job_id)

    def _drop_result(self, job_id: str) -> Entry | None:
        entry = self._results.pop(job_id, None)
        if entry is not None:
            self.used -= len(entry.body)
        return entry

    async def save(self, job: dict, ttl_s: int) -> None:
        self._jobs[job["id"]] = dict(job)
        if job["id"] in self._dropped and job["id"] not in self._results:  # dropped as it was saved
            self._jobs[job["id"]]["error"] = self._drop_problem()
        self._sweep()

    async def get(self, job_id: str) -> dict | None:
        self._sweep()
        job = self._jobs.get(job_id)
        return None if job is None else dict(job)

    async def save_result(self, job_id: str, entry: Entry, ttl_s: int) -> None:
        """Keeps the result under the byte budget: the oldest finished results are dropped first, and
        their jobs say so in ``error`` (a result larger than the whole budget is not kept at all)."""
        self._drop_result(job_id)
        self._results[job_id] = entry
        self.used += len(entry.body)
        while self.used > self.result_bytes and self._results:
            oldest = next(iter(self._results))
            self._drop_result(oldest)
            self._dropped.add(oldest)
            if oldest in self._jobs:
                self._jobs[oldest]["error"] = self._drop_problem()

    def _drop_problem(self) -> dict:
        return Problem(404, "the result was dropped to keep finished jobs' results in memory under "
                       f"SDF_JOB_RESULT_BYTES ({self.result_bytes} bytes): newer results came; submit the job "
                       "again (a cached mesh answers at once)", "job-not-found", limit="job_result_bytes",
                       limit_value=self.result_bytes, setting="SDF_JOB_RESULT_BYTES").body()

    async def get_result(self, job_id: str) -> Entry | None:
        return self._results.get(job_id)

    async def delete(self, job_id: str) -> None:
        self._jobs.pop(job_id, None)
        self._drop_result(job_id)  # keeps the byte count of SDF_JOB_RESULT_BYTES right
        self._dropped.discard(job_id)

    async def request_cancel(self, job_id: str, ttl_s: int) -> None:
        pass  # one process: the job is cancelled here directly

    async def cancel_requested(self, job_ids: list[str]) -> set[str]:
        return set()

    async def beat(self, owner: str, ttl_s: float) -> None:
        pass  # one process: its jobs die with it, and so does this store

    async def alive(self, owner: str) -> bool:
        return True

    async def forget(self, owner: str) -> None:
        pass


class RedisJobStore:
    backend = "redis"

    def __init__(self, client):
        self._redis = client

    async def save(self, job: dict, ttl_s: int) -> None:
        await self._redis.set(f"sdf:job:{job['id']}", json.dumps(job), ex=ttl_s)

    async def get(self, job_id: str) -> dict | None:
        data = await self._redis.get(f"sdf:job:{job_id}")
        return None if data is None else json.loads(data)

    async def save_result(self, job_id: str, entry: Entry, ttl_s: int) -> None:
        await self._redis.set(f"sdf:job:{job_id}:result", entry.pack(), ex=ttl_s)

    async def get_result(self, job_id: str) -> Entry | None:
        data = await self._redis.get(f"sdf:job:{job_id}:result")
        return None if data is None else Entry.unpack(data)

    async def delete(self, job_id: str) -> None:
        await self._redis.delete(f"sdf:job:{job_id}", f"sdf:job:{job_id}:result", f"sdf:job:{job_id}:cancel")

    async def request_cancel(self, job_id: str, ttl_s: int) -> None:
        await self._redis.set(f"sdf:job:{job_id}:cancel", "1", ex=ttl_s)

    async def cancel_requested(self, job_ids: list[str]) -> set[str]:
        if not job_ids:
            return set()
        flags = await self._redis.mget([f"sdf:job:{i}:cancel" for i in job_ids])
        return {i for i, flag in zip(job_ids, flags) if flag is not None}

    async def beat(self, owner: str, ttl_s: float) -> None:
        await self._redis.set(f"sdf:replica:{owner}", "1", px=max(1, int(ttl_s * 1000)))

    async def alive(self, owner: str) -> bool:
        return bool(await self._redis.exists(f"sdf:replica:{owner}"))

    async def forget(self, owner: str) -> None:
        await self._redis.delete(f"sdf:replica:{owner}")


class Jobs:
    """Accepts, runs, cancels and reports jobs."""

    def __init__(self, store: MemoryJobStore | RedisJobStore, pool: Pool, cache: Cache, settings: Settings,
                 metrics: Metrics):
        self.store, self.pool, self.cache = store, pool, cache
        self.settings, self.metrics = settings, metrics
        self.active = 0
        self._live: dict[str, dict] = {}  # jobs queued or running here: fresher than the store
        self._running: dict[str, asyncio.Task] = {}  # their tasks, by job id
        self._cancelling: set[str] = set()  # ids cancelled by DELETE (their task is ending)
        self._unrecorded: dict[str, dict] = {}  # final states the store did not take: retried each beat
        self._locks: dict[str, asyncio.Lock] = {}  # one writer at a time per live job
        self._clients: Counter[str | None] = Counter()  # active jobs per client
        self._tasks: set[asyncio.Task] = set()
        self.owner = uuid.uuid4().hex  # this replica, in the jobs it runs and its heartbeat
        self._heart: asyncio.Task | None = None
        self._watcher: asyncio.Task | None = None

    @property
    def client_jobs(self) -> int:
        """Most jobs one client may have queued or running (SDF_CLIENT_SHARE of SDF_MAX_JOBS)."""
        return share_of(self.settings.client_share, self.settings.max_jobs)

    async def start(self) -> None:
        """Starts the heartbeat and the cancellation watch (a shared store only: in-process jobs
        cannot outlive us, and are cancelled here directly)."""
        if self.store.backend != "memory":
            self._heart = asyncio.create_task(self._beat_forever())
            self._watcher = asyncio.create_task(self._watch_cancels())

    async def _beat_forever(self) -> None:
        every = self.settings.job_heartbeat_s
        while True:
            try:
                await self.store.beat(self.owner, every * MISSED_BEATS)
                for job in list(self._live.values()):  # fresh records: see get()
                    await self._record(job, self._active_ttl(), wait=False)
                for job_id, job in list(self._unrecorded.items()):
                    await self.store.save(job, self.settings.job_ttl_s)
                    self._unrecorded.pop(job_id, None)
            except Exception as exc:  # noqa: BLE001 - Redis gone: jobs report 503 meanwhile
                log.warning("job heartbeat failed: %s", exc)
            await asyncio.sleep(every)

    async def _watch_cancels(self) -> None:
        while True:
            await asyncio.sleep(CANCEL_POLL_S)
            if not self._live:
                continue
            try:
                wanted = await self.store.cancel_requested(list(self._live))
            except Exception as exc:  # noqa: BLE001 - Redis gone: try again at the next poll
                log.debug("cancellation poll failed: %s", exc)
                continue
            for job_id in wanted:
                self._cancel_here(job_id)

    @property
    def backend(self) -> str:
        return self.store.backend

    def _active_ttl(self) -> int:
        return int(self.settings.job_timeout_s + self.settings.job_ttl_s) + 60

    def _stale_s(self) -> float:
        return self.settings.job_heartbeat_s * MISSED_BEATS + SAVE_INTERVAL_S + 1

    async def _record(self, job: dict, ttl_s: int, wait: bool = True) -> None:
        """Saves a live job's state, one write at a time (a progress write never lands after the
        final one); ``wait=False`` skips it when another write is under way."""
        lock = self._locks.setdefault(job["id"], asyncio.Lock())
        if not wait and lock.locked():
            return
        async with lock:
            if job["id"] not in self._live and job["status"] in ("queued", "running"):
                return  # ended meanwhile: its final state is recorded
            await self.store.save({**job, "saved_at": time.time()}, ttl_s)

    async def submit(self, plan, media_type: str) -> dict:
        """Creates the job for a checked mesh plan; a cached result finishes it at once."""
        if self.active >= self.settings.max_jobs:
            self.metrics.rejected.labels("jobs_full").inc()
            raise Problem(503, f"the server already has {self.settings.max_jobs} jobs queued or running "
                          "(SDF_MAX_JOBS); retry later", "saturated", headers={"Retry-After": "5"})
        caller = CALLER.get()
        client = caller.client if caller is not None else None
        if client is not None and self._clients[client] >= self.client_jobs:
            self.metrics.rejected.labels("client_share").inc()
            raise Problem(503, f"this client already has {self.client_jobs} jobs queued or running, its share "
                          "of SDF_MAX_JOBS (SDF_CLIENT_SHARE); retry when one has finished", "saturated",
                          headers={"Retry-After": "5"}, reason="client")
        now = time.time()
        job = {"id": uuid.uuid4().hex, "status": "queued", "progress": 0.0, "format": plan.format,
               "media_type": media_type, "key": plan.key, "created_at": now, "started_at": None,
               "finished_at": None, "expires_at": None, "vertices": None, "triangles": None,
               "error": None, "timings": {}, "owner": self.owner}
        cached = await self.cache.get(plan.key)
        if cached is not None:
            self.metrics.cache.labels("hit").inc()
            await self._finish(job, cached)
            return job
        self.metrics.cache.labels("miss").inc()
        await self.store.beat(self.owner, self.settings.job_heartbeat_s * MISSED_BEATS)
        await self.store.save({**job, "saved_at": now}, self._active_ttl())
        self.active += 1
        self._clients[client] += 1
        self._live[job["id"]] = job
        task = asyncio.create_task(self._run(job, plan, client))
        self._running[job["id"]] = task
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return job

    async def get(self, job_id: str) -> dict | None:
        live = self._live.get(job_id)
        if live is not None:
            return dict(live)
        kept = self._unrecorded.get(job_id)
        if kept is not None:
            return dict(kept)
        job = await self.store.get(job_id)
        if job is None or job["status"] not in ("queued", "running") or job.get("owner") == self.owner:
            return job
        if await self.store.cancel_requested([job_id]):
            return {**job, "status": "cancelled"}  # its owner is stopping it (within CANCEL_POLL_S)
        if job.get("owner") and not await self.store.alive(job["owner"]):
            await self._fail(job, Problem(503, "the replica running this job stopped before it finished; "
                                          "submit it again", "worker-lost"))
        elif time.time() - job.get("saved_at", time.time()) > self._stale_s():
            await self._fail(job, Problem(503, "the state of this job could not be recorded (the job store "
                                          "did not answer); submit it again", "store-unavailable"))
        return job

    async def result(self, job_id: str) -> Entry | None:
        return await self.store.get_result(job_id)

    async def cancel(self, job_id: str) -> str | None:
        """``DELETE /v1/jobs/{id}``: "cancelled" (it was queued or running: its work is stopping),
        "removed" (it had ended: it and its result are gone), or None (no such job)."""
        if job_id in self._live:
            self._cancel_here(job_id)
            return "cancelled"
        self._unrecorded.pop(job_id, None)
        job = await self.store.get(job_id)
        if job is None:
            return None
        if job["status"] not in ("queued", "running"):
            await self.store.delete(job_id)
            return "removed"
        if job.get("owner") and job["owner"] != self.owner and await self.store.alive(job["owner"]):
            await self.store.request_cancel(job_id, self._active_ttl())  # the owner stops it
        else:  # its owner is gone: nobody runs it, so record it cancelled here
            await self._cancelled(job)
        return "cancelled"

    def _cancel_here(self, job_id: str) -> None:
        job, task = self._live.get(job_id), self._running.get(job_id)
        if job is None or task is None or job_id in self._cancelling:
            return
        self._cancelling.add(job_id)
        job.update(status="cancelled", finished_at=time.time())  # what GET says from now on
        task.cancel()

    async def _cancelled(self, job: dict) -> None:
        now = time.time()
        job.update(status="cancelled", finished_at=now, expires_at=now + self.settings.job_ttl_s, error=None)
        self.metrics.jobs.labels("cancelled").inc()
        await self._final(job)

    async def _final(self, job: dict) -> None:
        """Records an ended job; if the store does not take it, keeps it (reported from here, and
        recorded again at each beat)."""
        try:
            async with self._locks.setdefault(job["id"], asyncio.Lock()):
                await self.store.save(job, self.settings.job_ttl_s)
        except Exception as exc:  # noqa: BLE001 - the store is gone: keep the state, say so in the log
            log.warning("could not record the end of job %s (%s); kept here and retried", job["id"], exc)
            self._unrecorded[job["id"]] = dict(job)

    async def _finish(self, job: dict, entry: Entry) -> None:
        now = time.time()
        job.update(status="done", progress=1.0, finished_at=now, expires_at=now + self.settings.job_ttl_s,
                   vertices=entry.meta.get("vertices"), triangles=entry.meta.get("triangles"),
                   timings=entry.meta.get("timings", {}))
        job["started_at"] = job["started_at"] or now
        try:
            await self.store.save_result(job["id"], entry, self.settings.job_ttl_s)
        except Exception as exc:  # noqa: BLE001 - no result stored: the job failed, and says why
            log.warning("could not store the result of job %s: %s", job["id"], exc)
            await self._fail(job, Problem(503, "the job finished but its result could not be stored (the job "
                                          "store did not answer); submit it again", "store-unavailable"))
            return
        self.metrics.jobs.labels("done").inc()
        await self._final(job)

    async def _fail(self, job: dict, problem: Problem) -> None:
        now = time.time()
        job.update(status="failed", finished_at=now, expires_at=now + self.settings.job_ttl_s,
                   error=problem.body(f"/v1/jobs/{job['id']}"))
        self.metrics.jobs.labels("failed").inc()
        await self._final(job)

    async def _run(self, job: dict, plan, client: str | None) -> None:
        last_save = [0.0]

        def started():
            job.update(status="running", started_at=time.time())

        def progressed(fraction: float):
            job["progress"] = max(job["progress"], round(fraction, 4))
            now = time.monotonic()
            if self.store.backend != "memory" and now - last_save[0] >= SAVE_INTERVAL_S:
                last_save[0] = now
                task = asyncio.create_task(self._record(job, self._active_ttl(), wait=False))
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)

        args = (plan.scene.node, plan.settings, plan.format,
                scheduler_for(self.settings, plan.settings.resolution), plan.compression)
        timeout = self.settings.job_timeout_s
        try:
            result = await self.pool.run("mesh", args, timeout, counted=False, client=client,
                                         on_progress=progressed, on_start=started)
            entry = Entry(result["body"], {"vertices": result["vertices"], "triangles": result["triangles"],
                                           "volume": result["volume"], "area": result["area"],
                                           "media_type": job["media_type"], "format": plan.format,
                                           "timings": result["timings"]})
            self._live.pop(job["id"], None)
            self._unrecorded[job["id"]] = job  # answered from here while it is being recorded
            await self.cache.put(plan.key, entry)
            await self._finish(job, entry)
        except (Saturated, TimedOut, WorkerLost, TaskFailed) as exc:
            self._live.pop(job["id"], None)
            await self._fail(job, task_problem(exc, timeout, "SDF_JOB_TIMEOUT_S"))
        except asyncio.CancelledError:
            self._live.pop(job["id"], None)
            if job["id"] in self._cancelling:
                await self._cancelled(job)  # DELETE: the worker was killed, the job is over
            else:
                await self._fail(job, Problem(503, "the server stopped before the job finished; submit it "
                                              "again", "shutdown"))
                raise
        except Exception:  # noqa: BLE001 - a job must end failed, never stay running
            log.exception("job %s failed", job["id"])
            self._live.pop(job["id"], None)
            await self._fail(job, Problem(500, "the job failed unexpectedly; it has been logged",
                                          "internal-error"))
        finally:
            self.active -= 1
            self._clients[client] -= 1
            if self._clients[client] <= 0:
                del self._clients[client]
            self._live.pop(job["id"], None)
            self._running.pop(job["id"], None)
            self._cancelling.discard(job["id"])
            self._locks.pop(job["id"], None)
            if self._unrecorded.get(job["id"]) is job:  # recorded: the store answers for it now
                self._unrecorded.pop(job["id"], None)

    async def close(self) -> None:
        for task in (self._heart, self._watcher):
            if task is not None:
                task.cancel()
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._heart is not None:
            try:
                await self.store.forget(self.owner)
            except Exception as exc:  # noqa: BLE001 - the key expires by itself
                log.info("could not remove the heartbeat: %s", exc)
