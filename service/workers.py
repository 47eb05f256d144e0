"""The process pool: CPU work never runs on the event loop.

``Pool(size, queue_limit)`` keeps ``size`` worker processes (forked from a preloaded fork server,
so a replacement starts in milliseconds). A request takes an idle worker or waits in a FIFO
queue; past ``queue_limit`` waiting requests it is refused at once (``Saturated`` → 503). Each
task runs under a deadline: past it, the worker is killed (SIGKILL: the CPU is freed at once)
and replaced (``TimedOut`` → 504). A task whose caller goes away is stopped the same way.

Talking to a worker is a blocking pipe exchange, done on a small thread pool (one thread per
worker), polled in short slices so that deadlines and cancellation take effect within 0.1 s.
Progress messages are forwarded to the caller's callback on the event loop.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

log = logging.getLogger("service.workers")
POLL_S = 0.1  # how soon a deadline or a cancellation is noticed
PRELOAD = ["service.tasks"]  # imported once in the fork server: numpy, scipy, skimage, sdf


class Saturated(Exception):
    """Every worker is busy and the queue is full."""


class TimedOut(Exception):
    """The task (or its wait for a worker) ran past its deadline; its work was stopped."""


class WorkerLost(Exception):
    """The worker process died during the task (killed by the OS, or crashed)."""


class TaskFailed(Exception):
    """The task raised in the worker: ``tag`` is scene | value | memory | error."""

    def __init__(self, tag: str, value):
        super().__init__(f"{tag}: {value}")
        self.tag, self.value = tag, value


class _Worker:
    def __init__(self, ctx, number: int):
        from service import tasks

        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=tasks.serve, args=(child,), name=f"sdf-worker-{number}",
                                   daemon=True)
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

    def __init__(self, size: int, queue_limit: int, on_restart: Callable[[str], None] | None = None):
        self.size, self.queue_limit = size, queue_limit
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(PRELOAD)
        self._threads = ThreadPoolExecutor(max_workers=size + 1, thread_name_prefix="sdf-pool")
        self._lock = threading.Lock()
        self._workers: list[_Worker] = []
        self._idle: list[_Worker] = []
        self._waiters: deque[tuple[asyncio.Future, bool]] = deque()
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
        worker = _Worker(self._ctx, number)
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
        for future, _ in self._waiters:
            if not future.done():
                future.cancel()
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
        return sum(1 for future, _ in self._waiters if not future.done())

    @property
    def alive(self) -> int:
        with self._lock:
            return sum(1 for w in self._workers if w.process.is_alive())

    # --- taking and giving back workers -------------------------------------------------------

    async def _acquire(self, counted: bool, deadline: float) -> _Worker:
        if self._idle and not self.queued:
            self.busy += 1
            return self._idle.pop()
        if counted and sum(1 for f, c in self._waiters if c and not f.done()) >= self.queue_limit:
            raise Saturated()
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        entry = (future, counted)
        self._waiters.append(entry)
        try:
            return await asyncio.wait_for(asyncio.shield(future), max(deadline - loop.time(), 0))
        except (asyncio.TimeoutError, asyncio.CancelledError) as exc:
            if future.done() and not future.cancelled():
                self._release(future.result())  # a worker arrived just as we gave up: pass it on
            else:
                future.cancel()
            try:
                self._waiters.remove(entry)
            except ValueError:
                pass
            if isinstance(exc, asyncio.TimeoutError):
                raise TimedOut() from None
            raise

    def _release(self, worker: _Worker | None) -> None:
        self.busy -= 1
        if worker is None:  # a replacement could not be started: the pool is one smaller
            return
        while self._waiters:
            future, _ = self._waiters.popleft()
            if not future.done():
                self.busy += 1
                future.set_result(worker)
                return
        self._idle.append(worker)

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

    def _exchange(self, worker, kind, args, deadline, cancel, on_progress):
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
                return worker, (tag, value)
        except (EOFError, OSError):
            code = worker.process.exitcode if worker is not None else None
            return self._replace(worker, "crashed"), ("lost", code)
        except Exception as exc:  # noqa: BLE001 - a broken exchange leaves the worker in doubt
            log.exception("pool exchange failed")
            return self._replace(worker, "error"), ("error", repr(exc))

    async def run(self, kind: str, args: tuple, timeout: float, *, counted: bool = True,
                  on_progress: Callable[[float], None] | None = None,
                  on_start: Callable[[], None] | None = None):
        """Runs ``kind(*args)`` on a worker; ``timeout`` covers the wait for a worker and the work.

        Raises Saturated, TimedOut, WorkerLost or TaskFailed; returns the task's result.
        """
        loop = asyncio.get_running_loop()
        deadline_loop = loop.time() + timeout
        deadline = time.monotonic() + timeout
        worker = await self._acquire(counted, deadline_loop)
        if on_start is not None:
            on_start()
        cancel = threading.Event()
        forward = None
        if on_progress is not None:
            def forward(value):
                loop.call_soon_threadsafe(on_progress, value)
        future = loop.run_in_executor(self._threads, self._exchange, worker, kind, args, deadline,
                                      cancel, forward)
        future.add_done_callback(lambda f: self._release(None if f.cancelled() else f.result()[0]))
        try:
            _, (tag, value) = await asyncio.shield(future)
        except asyncio.CancelledError:
            cancel.set()
            raise
        if tag == "ok":
            return value
        if tag == "timeout":
            raise TimedOut()
        if tag in ("lost", "cancelled"):
            raise WorkerLost(value)
        raise TaskFailed(tag, value)
