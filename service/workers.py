"""The process pool: CPU work never runs on the event loop.

``Pool(size, queue_limit)`` keeps ``size`` worker processes (forked from a preloaded fork server,
so a replacement starts in milliseconds). A request takes an idle worker or waits in a FIFO
queue; past ``queue_limit`` waiting requests it is refused at once (``Saturated`` → 503), and so
is a request that waited for a worker longer than ``wait_s`` (503 rather than a 504 for work
that never started). Each task runs under a deadline: past it, the worker is killed (SIGKILL: the
CPU is freed at once) and replaced (``TimedOut`` → 504). A task whose caller goes away (a cancelled
coroutine: a client that disconnected, a deleted job) is stopped the same way.

Fair sharing: a task names its ``client``; one client holds at most ``client_share`` of the
workers (at least one) and of the queue, so that another client is served while it floods. Tasks
with ``counted=False`` are jobs: they do not count against the queue but together hold at most
``job_share`` of the workers, so a flood of long jobs leaves workers to requests. Waiters are
served first come, first served among those under their shares.

Shares bind only when someone else wants the workers (``lend_idle``, on by default): a request of a
client past its share may take a worker that nobody is waiting for, so that a lone client uses the
whole pool. Such a lent worker is taken back when a client within its share waits: its task is
stopped (the worker replaced, as for a cancellation) and queued again, so the waiting client is
served within about POLL_S plus a worker's start, however long the lent task would have run. Jobs
never borrow (they are long; their share is a hard limit).

Workers die with the API process: each one watches it (``service.tasks.serve_under``).

Talking to a worker is a blocking pipe exchange, done on a small thread pool (one thread per
worker), polled in short slices so that deadlines and cancellation take effect within 0.1 s.
Progress messages are forwarded to the caller's callback on the event loop.
"""

from __future__ import annotations

import asyncio
import logging
import math
import multiprocessing
import os
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

log = logging.getLogger("service.workers")
POLL_S = 0.1  # how soon a deadline or a cancellation is noticed
PRELOAD = ["service.preload"]  # imported once in the fork server: the task code, kernels loaded


def share_of(fraction: float, total: int) -> int:
    """A share of ``total`` places: ``fraction`` of them rounded down, at least one.

    >>> share_of(0.5, 2), share_of(0.5, 5), share_of(0.1, 4), share_of(1.0, 3)
    (1, 2, 1, 3)
    """
    return max(1, math.floor(fraction * total + 1e-9))


class Saturated(Exception):
    """No worker for this task now: ``reason`` is queue (the queue is full), client (the client holds
    its share of the workers and the queue) or wait (it waited for a worker past its ``wait_s``)."""

    def __init__(self, reason: str = "queue"):
        super().__init__(reason)
        self.reason = reason


class TimedOut(Exception):
    """The task (or its wait for a worker) ran past its deadline; its work was stopped."""


EXIT_WAIT_S = 0.5  # how long a worker whose pipe closed is given to exit, for its exit code
# How a worker under RLIMIT_DATA dies when an allocation fails where Python cannot raise MemoryError:
# CPython's "Cannot allocate memory" fatal error aborts, native code may crash, and a MemoryError that
# escapes the serving loop exits with 1. Under a ceiling these deaths are the ceiling (413); a kill
# (SIGKILL, SIGTERM) is not.
MEMORY_DEATHS = (1, -signal.SIGABRT, -signal.SIGSEGV, -signal.SIGBUS)


class WorkerLost(Exception):
    """The worker process died during the task (killed by the OS, or crashed)."""


class TaskFailed(Exception):
    """The task raised in the worker: ``tag`` is scene | value | memory | error."""

    def __init__(self, tag: str, value):
        super().__init__(f"{tag}: {value}")
        self.tag, self.value = tag, value


class _Waiter:
    __slots__ = ("future", "counted", "client", "lent")

    def __init__(self, future: asyncio.Future, counted: bool, client: str | None):
        self.future, self.counted, self.client = future, counted, client
        self.lent = False  # the worker it got is lent past its client's share (see Pool's notes)


class _Lent:
    """A running task on a lent worker: ``reclaim`` tells its exchange thread to stop it."""
    __slots__ = ("reclaim",)

    def __init__(self):
        self.reclaim = threading.Event()


class _Worker:
    def __init__(self, ctx, number: int, memory_bytes: int | None = None):
        from service import tasks

        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=tasks.serve_under, args=(child, os.getpid(), memory_bytes),
                                   name=f"sdf-worker-{number}", daemon=True)
        self.process.start()
        child.close()
        self._stopped = False
        self._stop_lock = threading.Lock()

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def stop(self, kill: bool) -> None:
        """Ends the process (politely, or SIGKILL) and closes the pipe; safe to call twice."""
        with self._stop_lock:
            if self._stopped:
                return
            self._stopped = True
        if not kill:
            try:
                self.conn.send(None)
            except OSError:
                kill = True
            self.process.join(1.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(2.0)
        self.conn.close()


class Pool:
    """``size`` worker processes behind a bounded FIFO queue."""

    def __init__(self, size: int, queue_limit: int, on_restart: Callable[[str], None] | None = None, *,
                 client_share: float = 1.0, job_share: float = 1.0, wait_s: float | None = None,
                 memory_bytes: int | None = None, lend_idle: bool = True):
        self.size, self.queue_limit, self.wait_s = size, queue_limit, wait_s
        self.lend_idle = lend_idle
        self._lent: list[_Lent] = []  # tasks running on lent workers, oldest first
        self.memory_bytes = memory_bytes  # each worker's ceiling (RLIMIT_DATA), None: none
        self.client_workers = share_of(client_share, size)
        self.client_queue = share_of(client_share, queue_limit) if queue_limit else 0
        self.job_workers = share_of(job_share, size)
        self._held: Counter[str | None] = Counter()  # busy workers per client
        self.jobs_busy = 0
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self._threads = ThreadPoolExecutor(max_workers=size + 1, thread_name_prefix="sdf-pool")
        self._lock = threading.Lock()
        self._workers: list[_Worker] = []
        self._idle: list[_Worker] = []
        self._waiters: deque[_Waiter] = deque()
        self._numbers = 0
        self._closing = threading.Event()
        self._on_restart = on_restart or (lambda reason: None)
        self.busy = 0
        self.restarts = 0

    # --- life cycle ---------------------------------------------------------------------------

    def _spawn(self) -> _Worker:
        with self._lock:
            self._numbers += 1
            number = self._numbers
        worker = _Worker(self._ctx, number, self.memory_bytes)
        with self._lock:
            self._workers.append(worker)
        return worker

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        workers = await loop.run_in_executor(self._threads, lambda: [self._spawn() for _ in range(self.size)])
        self._idle.extend(workers)

    async def close(self) -> None:
        """Stops every worker: idle ones politely; busy ones are killed by their own exchange
        thread, which notices the closing within POLL_S."""
        self._closing.set()
        for waiter in self._waiters:
            if not waiter.future.done():
                waiter.future.cancel()
        idle, self._idle = list(self._idle), []
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, lambda: [w.stop(kill=False) for w in idle])
        await loop.run_in_executor(None, self._threads.shutdown, True)
        with self._lock:
            left = list(self._workers)
        await loop.run_in_executor(None, lambda: [w.stop(kill=True) for w in left])

    @property
    def pids(self) -> list[int]:
        with self._lock:
            return [w.pid for w in self._workers]

    @property
    def queued(self) -> int:
        return sum(1 for w in self._waiters if not w.future.done())

    def held(self, client: str | None) -> int:
        """Workers busy for ``client`` now."""
        return self._held[client]

    @property
    def alive(self) -> int:
        with self._lock:
            return sum(1 for w in self._workers if w.process.is_alive())

    # --- taking and giving back workers -------------------------------------------------------

    def _eligible(self, client: str | None, job: bool) -> bool:
        """Whether a task of ``client`` (a job or not) may take a worker now, within its shares."""
        if client is not None and self._held[client] >= self.client_workers:
            return False
        return not job or self.jobs_busy < self.job_workers

    def _take(self, client: str | None, job: bool) -> None:
        self.busy += 1
        self._held[client] += 1
        self.jobs_busy += job

    def _lendable(self, client: str | None, job: bool) -> bool:
        """Whether a request past its client's share may borrow an idle worker (see the notes)."""
        return self.lend_idle and not job and client is not None

    def _reclaim_one(self) -> None:
        """Asks the most recently lent task to stop, for a waiter within its share."""
        for lent in reversed(self._lent):
            if not lent.reclaim.is_set():
                lent.reclaim.set()
                return

    async def _acquire(self, counted: bool, deadline: float, client: str | None = None,
                       wait_s: float | None = None) -> tuple[_Worker, bool]:
        """An idle worker for the task, and whether it is lent past the client's share."""
        job = not counted
        if self._idle and self._eligible(client, job):
            self._take(client, job)
            return self._idle.pop(), False
        if self._idle and self._lendable(client, job) and not self.queued:
            self._take(client, job)
            return self._idle.pop(), True
        if counted:
            waiting = [w for w in self._waiters if w.counted and not w.future.done()]
            if len(waiting) >= self.queue_limit:
                raise Saturated("queue")
            if client is not None and sum(1 for w in waiting if w.client == client) >= self.client_queue:
                raise Saturated("client")
        loop = asyncio.get_running_loop()
        entry = _Waiter(loop.create_future(), counted, client)
        self._waiters.append(entry)
        if self._lent and self._eligible(client, job):
            self._reclaim_one()  # a worker lent to a client past its share comes back for this one
        limit = max(deadline - loop.time(), 0)
        waited_out = wait_s is not None and wait_s < limit
        try:
            worker = await asyncio.wait_for(asyncio.shield(entry.future), min(limit, wait_s) if waited_out
                                            else limit)
            return worker, entry.lent
        except (asyncio.TimeoutError, asyncio.CancelledError) as exc:
            if entry.future.done() and not entry.future.cancelled():
                self._release(entry.future.result(), client, job)  # it arrived as we gave up: pass it on
            else:
                entry.future.cancel()
            try:
                self._waiters.remove(entry)
            except ValueError:
                pass
            if isinstance(exc, asyncio.TimeoutError):
                raise (Saturated("wait") if counted else TimedOut()) from None
            raise

    def _release(self, worker: _Worker | None, client: str | None = None, job: bool = False) -> None:
        self.busy -= 1
        self._held[client] -= 1
        if self._held[client] <= 0:
            del self._held[client]
        self.jobs_busy -= job
        if worker is not None:  # None: a replacement could not be started, the pool is one smaller
            self._idle.append(worker)
        self._dispatch()

    def _dispatch(self) -> None:
        """Idle workers to the first waiters that are within their shares (FIFO among those)."""
        if not self._idle:
            return
        for waiter in list(self._waiters):
            if not self._idle:
                return
            if waiter.future.done():
                self._waiters.remove(waiter)
                continue
            if self._eligible(waiter.client, not waiter.counted):
                self._waiters.remove(waiter)
                self._take(waiter.client, not waiter.counted)
                waiter.future.set_result(self._idle.pop())
        for waiter in list(self._waiters):  # what is left idle is lent, first come first served
            if not self._idle:
                return
            if not waiter.future.done() and self._lendable(waiter.client, not waiter.counted):
                self._waiters.remove(waiter)
                self._take(waiter.client, False)
                waiter.lent = True
                waiter.future.set_result(self._idle.pop())

    def _replace(self, worker: _Worker, reason: str) -> _Worker | None:
        worker.stop(kill=True)
        with self._lock:
            if worker in self._workers:
                self._workers.remove(worker)
            self.restarts += 1
        self._on_restart(reason)
        if self._closing.is_set():
            return None
        try:
            return self._spawn()
        except Exception:  # noqa: BLE001 - keep the pool serving with one worker fewer
            log.exception("could not start a replacement worker")
            return None

    # --- running a task -----------------------------------------------------------------------

    def _exchange(self, worker, kind, args, deadline, cancel, on_progress, reclaim=None):
        """On a pool thread: send the task, forward progress, return (worker, (tag, value))."""
        try:
            try:
                worker.conn.send((kind, args))
            except OSError:  # the idle worker had died: one retry on a fresh one
                worker = self._replace(worker, "died_idle")
                if worker is None:
                    return None, ("lost", None)
                worker.conn.send((kind, args))
            while True:
                if cancel.is_set() or self._closing.is_set():
                    return self._replace(worker, "cancelled"), ("cancelled", None)
                if reclaim is not None and reclaim.is_set():
                    return self._replace(worker, "reclaimed"), ("reclaimed", None)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return self._replace(worker, "timeout"), ("timeout", None)
                if not worker.conn.poll(min(remaining, POLL_S)):
                    continue
                tag, value = worker.conn.recv()
                if tag == "progress":
                    if on_progress is not None:
                        on_progress(value)
                    continue
                if tag == "memory":  # it hit its ceiling: a fresh worker, not one with a fragmented heap
                    return self._replace(worker, "memory"), (tag, value)
                return worker, (tag, value)
        except (EOFError, OSError):
            code = None
            if worker is not None:
                worker.process.join(EXIT_WAIT_S)  # reap it, for its exit code
                code = worker.process.exitcode
            if self.memory_bytes and code in MEMORY_DEATHS:  # it died at its ceiling (see MEMORY_DEATHS)
                return self._replace(worker, "memory"), ("memory", self.memory_bytes)
            return self._replace(worker, "crashed"), ("lost", code)
        except Exception as exc:  # noqa: BLE001 - a broken exchange leaves the worker in doubt
            log.exception("pool exchange failed")
            return self._replace(worker, "error"), ("error", repr(exc))

    async def run(self, kind: str, args: tuple, timeout: float, *, counted: bool = True,
                  client: str | None = None, wait_s: float | None = None,
                  on_progress: Callable[[float], None] | None = None,
                  on_start: Callable[[], None] | None = None):
        """Runs ``kind(*args)`` on a worker; ``timeout`` covers the wait for a worker and the work,
        ``wait_s`` (when given) the wait alone. ``client`` names whose share it uses;
        ``counted=False`` makes it a job (see the module's notes).

        Raises Saturated, TimedOut, WorkerLost or TaskFailed; returns the task's result.
        """
        loop = asyncio.get_running_loop()
        deadline_loop = loop.time() + timeout
        deadline = time.monotonic() + timeout
        if wait_s is None and counted:
            wait_s = self.wait_s
        forward = None
        if on_progress is not None:
            def forward(value):
                loop.call_soon_threadsafe(on_progress, value)
        while True:
            worker, lent = await self._acquire(counted, deadline_loop, client, wait_s)
            if on_start is not None:
                on_start()
            tag, value = await self._run_on(worker, lent, kind, args, deadline, forward, client, counted)
            if tag != "reclaimed":
                break
        if tag == "ok":
            return value
        if tag == "timeout":
            raise TimedOut()
        if tag in ("lost", "cancelled"):
            raise WorkerLost(value)
        raise TaskFailed(tag, value)

    async def _run_on(self, worker, lent, kind, args, deadline, forward, client, counted):
        """The task on ``worker``, through its exchange thread: its (tag, value). A lent worker's task
        is registered so that a waiter within its share can reclaim it ("reclaimed")."""
        loop = asyncio.get_running_loop()
        cancel = threading.Event()
        lending = _Lent() if lent else None
        if lending is not None:
            self._lent.append(lending)

        def done(f):
            if lending is not None:
                self._lent.remove(lending)
            self._release(None if f.cancelled() else f.result()[0], client, not counted)

        future = loop.run_in_executor(self._threads, self._exchange, worker, kind, args, deadline,
                                      cancel, forward, lending and lending.reclaim)
        future.add_done_callback(done)
        try:
            _, outcome = await asyncio.shield(future)
        except asyncio.CancelledError:
            cancel.set()
            raise
        return outcome
