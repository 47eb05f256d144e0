"""Content-addressed results: an in-process LRU with a byte budget, or Redis when configured.

A cached entry is the file a request produced and the headers that go with it; its key is the
request's content address (``service.scenes.content_key``), which is also its ETag. A cache
that fails (Redis gone) is a miss, never an error: the work is simply done again.
"""

from __future__ import annotations

import json
import logging
import threading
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


def redis_client(url: str) -> Redis:
    """An asyncio Redis client for ``url`` (import deferred: Redis is optional)."""
    import redis.asyncio as redis

    return redis.Redis.from_url(url, socket_connect_timeout=2, socket_timeout=5)
