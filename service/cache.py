"""Content-addressed results: an in-process LRU with a byte budget, or Redis when configured.

A cached entry is the file a request produced and the headers that go with it; its key is the
request's content address (``service.scenes.content_key``), which is also its ETag. A cache
that fails (Redis gone) is a miss, never an error: the work is simply done again.
"""

from __future__ import annotations

import asyncio
import inspect
import json
import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from redis.asyncio import Redis

log = logging.getLogger("service.cache")
PREFIX = "sdf:mesh:"


@dataclass(frozen=True)
class Entry:
    body: bytes  # the file
    meta: dict = field(default_factory=dict)  # vertices, triangles, media type, timings

    def pack(self) -> bytes:
        head = json.dumps(self.meta, separators=(",", ":")).encode()
        return len(head).to_bytes(4, "big") + head + self.body

    @staticmethod
    def unpack(data: bytes) -> Entry:
        size = int.from_bytes(data[:4], "big")
        return Entry(body=data[4 + size:], meta=json.loads(data[4:4 + size]))


class Cache(Protocol):
    """What every cache here offers (MemoryCache, NoCache, RedisCache): routes and jobs use this."""

    backend: str
    used: int  # bytes held in process (0 when unknown)

    async def get(self, key: str) -> Entry | None: ...

    async def put(self, key: str, entry: Entry) -> None: ...

    def __len__(self) -> int: ...

    async def ping(self) -> bool: ...

    async def close(self) -> None: ...


class MemoryCache:
    """Least recently used entries, evicted once their bytes pass ``budget``."""

    backend = "memory"

    def __init__(self, budget: int):
        self.budget, self.used = budget, 0
        self._entries: OrderedDict[str, Entry] = OrderedDict()
        self._lock = threading.Lock()

    async def get(self, key: str) -> Entry | None:
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
            return entry

    async def put(self, key: str, entry: Entry) -> None:
        size = len(entry.body)
        if size > self.budget:
            return
        with self._lock:
            old = self._entries.pop(key, None)
            if old is not None:
                self.used -= len(old.body)
            self._entries[key] = entry
            self.used += size
            while self.used > self.budget:
                _, evicted = self._entries.popitem(last=False)
                self.used -= len(evicted.body)

    def __len__(self) -> int:
        return len(self._entries)

    async def ping(self) -> bool:
        return True

    async def close(self) -> None:
        pass


class RedisCache:
    """Entries in Redis under ``sdf:mesh:<key>``, each with a time to live."""

    backend = "redis"

    def __init__(self, client: Redis, ttl_s: int):
        self._redis, self._ttl = client, ttl_s
        self.used = 0  # unknown here: Redis keeps its own accounting

    async def get(self, key: str) -> Entry | None:
        try:
            data = await self._redis.get(PREFIX + key)
        except Exception as exc:  # noqa: BLE001 - a cache that fails is a miss
            log.warning("redis cache get failed: %s", exc)
            return None
        return None if data is None else Entry.unpack(data)

    async def put(self, key: str, entry: Entry) -> None:
        try:
            await self._redis.set(PREFIX + key, entry.pack(), ex=self._ttl)
        except Exception as exc:  # noqa: BLE001
            log.warning("redis cache put failed: %s", exc)

    def __len__(self) -> int:
        return 0

    async def ping(self) -> bool:
        try:
            return bool(await self._redis.ping())
        except Exception:  # noqa: BLE001
            return False

    async def close(self) -> None:
        pass  # the client is shared with the job store and closed by the app


class NoCache(MemoryCache):
    backend = "off"

    def __init__(self):
        super().__init__(0)


class RedisDown(ConnectionError):
    """Redis failed a moment ago: calls fail at once until ``Breaker.open_s`` has passed."""


class Breaker:
    """A Redis client behind a circuit breaker: after a call fails (refused, reset, or past the
    socket timeout: a Redis that stalls), every call fails at once with ``RedisDown`` for
    ``open_s`` seconds, then the next call tries again. So a stalled Redis costs one timeout per
    ``open_s``, not one per call: the cache misses at once, jobs answer 503 at once."""

    def __init__(self, client: Redis, open_s: float = 5.0):
        self._client, self.open_s = client, open_s
        self._open_until = 0.0
        self.trips = 0

    @property
    def is_open(self) -> bool:
        return time.monotonic() < self._open_until

    def __getattr__(self, name: str):
        attr = getattr(self._client, name)
        if not callable(attr):
            return attr

        async def guarded(*args, **kwargs):
            if self.is_open:
                raise RedisDown(f"Redis failed less than {self.open_s:g} s ago; not trying again yet")
            try:
                result = attr(*args, **kwargs)
                return await result if inspect.isawaitable(result) else result
            except (RedisDown, asyncio.CancelledError):
                raise
            except Exception as exc:
                if _is_outage(exc):
                    self._open_until = time.monotonic() + self.open_s
                    self.trips += 1
                raise

        return guarded

    def pipeline(self, *args, **kwargs):
        """The client's own pipeline (not behind the breaker; its calls still time out)."""
        return self._client.pipeline(*args, **kwargs)

    async def aclose(self) -> None:
        await self._client.aclose()


def _is_outage(exc: Exception) -> bool:
    import redis.exceptions

    return isinstance(exc, (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError, OSError,
                            asyncio.TimeoutError))


def redis_client(url: str, timeout_s: float = 1.0, open_s: float = 5.0) -> Breaker:
    """An asyncio Redis client for ``url`` behind a ``Breaker``: each call gives up after ``timeout_s``
    (connecting, or waiting for an answer), and after a failure Redis rests ``open_s`` seconds
    (import deferred: Redis is optional)."""
    import redis.asyncio as redis
    from redis.asyncio.retry import Retry
    from redis.backoff import NoBackoff

    client = redis.Redis.from_url(url, socket_connect_timeout=timeout_s, socket_timeout=timeout_s,
                                  retry=Retry(NoBackoff(), 0))  # no retries: the breaker decides
    return Breaker(client, open_s)
