"""Assets (SPEC 6.1): uploaded triangle meshes, addressed by the SHA-256 of the file's bytes.

An asset is kept in its compact array form, not as the file: float64 vertices and int32 faces
(``pack``/``unpack``), which is what a scene needs and is smaller than any of the file formats
for the same triangles (a binary STL repeats every vertex; text formats spell the numbers out).
Next to it is its metadata, the JSON that ``POST``/``GET /v1/assets`` answer.

``MemoryAssetStore`` holds them in the process (least recently used first out, past a byte
budget, and each for ``SDF_ASSET_TTL_S``). ``RedisAssetStore`` keeps them in Redis under
``sdf:asset:<hex>:meta`` and ``:data``, both with that time to live, so every replica sees every
asset; each replica keeps the arrays it has read lately in a small LRU (``Recent``), so a scene
naming a big asset does not fetch and unpack it again per request. An entry there is dropped by
the time Redis' own key would have expired, so no replica answers for an asset the others no
longer have. Uploading the same bytes again renews the time to live.
"""

from __future__ import annotations

import json
import logging
import re
import struct
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from service.body import off_loop

if TYPE_CHECKING:
    from redis.asyncio import Redis

log = logging.getLogger("service.assets")
ID = re.compile(r"sha256:[0-9a-f]{64}")
PREFIX = "sdf:asset:"
_MAGIC = b"SDFA\x01"
_HEAD = struct.Struct("<5sQQ")  # magic, vertex count, face count
INLINE_BYTES = 1 << 20  # pack and unpack larger assets on a thread


def media_formats() -> dict[str, str]:
    """Media type → format, as the library's readers know them."""
    from sdf.io.readers import MEDIA_FORMATS as known

    return dict(known)


def pack(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """The compact form: a header, float64 vertices, int32 faces (all little-endian).

    >>> v, f = np.eye(3), np.array([[0, 1, 2]])
    >>> [a.tolist() for a in unpack(pack(v, f))] == [v.tolist(), f.tolist()]
    True
    """
    v = np.ascontiguousarray(vertices, dtype="<f8").reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype="<i4").reshape(-1, 3)
    return _HEAD.pack(_MAGIC, len(v), len(f)) + v.tobytes() + f.tobytes()


def unpack(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64), both read-only."""
    magic, nv, nf = _HEAD.unpack_from(data)
    if magic != _MAGIC or len(data) != _HEAD.size + 24 * nv + 12 * nf:
        raise ValueError("not a packed asset")
    vertices = np.frombuffer(data, dtype="<f8", count=3 * nv, offset=_HEAD.size).reshape(nv, 3)
    faces = np.frombuffer(data, dtype="<i4", count=3 * nf, offset=_HEAD.size + 24 * nv).reshape(nf, 3)
    faces = faces.astype(np.int64)
    faces.flags.writeable = False
    return vertices, faces


@dataclass(frozen=True)
class Asset:
    meta: dict  # what POST and GET /v1/assets answer
    vertices: np.ndarray  # (V, 3) float64, read-only
    faces: np.ndarray  # (F, 3) int64, read-only

    @property
    def nbytes(self) -> int:
        return self.vertices.nbytes + self.faces.nbytes + 512


def frozen(asset: Asset) -> Asset:
    for array in (asset.vertices, asset.faces):
        array.flags.writeable = False
    return asset


class TooLarge(Exception):
    """The asset alone is larger than the store's byte budget."""


class AssetStore(Protocol):
    """What both stores offer; ``StoreFailed`` (or any Redis error) means the store does not answer."""

    backend: str

    async def meta(self, asset_id: str) -> dict | None: ...

    async def renew(self, asset_id: str) -> dict | None: ...

    async def put(self, asset: Asset) -> None: ...

    async def arrays(self, ids: set[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]: ...


class _Budgeted:
    """An LRU of assets with a byte budget, each entry with its own deadline (monotonic seconds)."""

    def __init__(self, budget: int, clock=time.monotonic):
        self.budget, self.used, self._clock = budget, 0, clock
        self._entries: OrderedDict[str, tuple[Asset, float]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, asset_id: str) -> Asset | None:
        with self._lock:
            found = self._entries.get(asset_id)
            if found is None:
                return None
            if found[1] <= self._clock():
                self._drop(asset_id)
                return None
            self._entries.move_to_end(asset_id)
            return found[0]

    def put(self, asset: Asset, deadline: float) -> bool:
        """Keeps ``asset`` until ``deadline``, evicting the least recently used; False if it cannot fit."""
        size = asset.nbytes
        if size > self.budget:
            return False
        key = asset.meta["id"]
        with self._lock:
            self._drop(key)
            now = self._clock()
            for stale in [k for k, (_, t) in self._entries.items() if t <= now]:
                self._drop(stale)
            while self._entries and self.used + size > self.budget:
                self._drop(next(iter(self._entries)))
            self._entries[key] = (asset, deadline)
            self.used += size
        return True

    def renew(self, asset_id: str, deadline: float) -> Asset | None:
        with self._lock:
            found = self._entries.get(asset_id)
            if found is None or found[1] <= self._clock():
                return None
            self._entries[asset_id] = (found[0], deadline)
            self._entries.move_to_end(asset_id)
            return found[0]

    def _drop(self, key: str) -> None:
        old = self._entries.pop(key, None)
        if old is not None:
            self.used -= old[0].nbytes

    def __len__(self) -> int:
        return len(self._entries)


class MemoryAssetStore:
    """Assets in this process only: ``budget`` bytes of arrays, each kept ``ttl_s`` seconds."""

    backend = "memory"

    def __init__(self, budget: int, ttl_s: float, clock=time.monotonic):
        self._ttl, self._clock = ttl_s, clock
        self._lru = _Budgeted(budget, clock)

    @property
    def budget(self) -> int:
        return self._lru.budget

    async def meta(self, asset_id: str) -> dict | None:
        asset = self._lru.get(asset_id)
        return None if asset is None else asset.meta

    async def renew(self, asset_id: str) -> dict | None:
        asset = self._lru.renew(asset_id, self._clock() + self._ttl)
        return None if asset is None else asset.meta

    async def put(self, asset: Asset) -> None:
        if not self._lru.put(frozen(asset), self._clock() + self._ttl):
            raise TooLarge

    async def arrays(self, ids: set[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        found = {i: self._lru.get(i) for i in ids}
        return {i: (a.vertices, a.faces) for i, a in found.items() if a is not None}

    def __len__(self) -> int:
        return len(self._lru)


class RedisAssetStore:
    """Assets in Redis (every replica sees them), each ``ttl_s`` seconds; recent ones cached here."""

    backend = "redis"

    def __init__(self, client: Redis, ttl_s: int, recent_bytes: int, clock=time.monotonic):
        self._redis, self._ttl, self._clock = client, ttl_s, clock
        self._recent = _Budgeted(recent_bytes, clock)
        self.budget = None  # Redis' own maxmemory bounds it

    @staticmethod
    def _keys(asset_id: str) -> tuple[str, str]:
        return PREFIX + asset_id + ":meta", PREFIX + asset_id + ":data"

    async def meta(self, asset_id: str) -> dict | None:
        data = await self._redis.get(self._keys(asset_id)[0])
        return None if data is None else json.loads(data)

    async def renew(self, asset_id: str) -> dict | None:
        """The metadata with both keys' time to live renewed, or None when either is gone."""
        meta_key, data_key = self._keys(asset_id)
        async with self._redis.pipeline(transaction=True) as pipe:
            pipe.expire(data_key, self._ttl)
            pipe.expire(meta_key, self._ttl)
            pipe.get(meta_key)
            had_data, had_meta, meta = await pipe.execute()
        if not (had_data and had_meta and meta):
            return None
        self._recent.renew(asset_id, self._clock() + self._ttl)
        return json.loads(meta)

    async def put(self, asset: Asset) -> None:
        meta_key, data_key = self._keys(asset.meta["id"])
        data = await off_loop(pack, asset.vertices, asset.faces, size=asset.nbytes, inline_bytes=INLINE_BYTES)
        async with self._redis.pipeline(transaction=True) as pipe:
            pipe.set(data_key, data, ex=self._ttl)
            pipe.set(meta_key, json.dumps(asset.meta, separators=(",", ":")), ex=self._ttl)
            await pipe.execute()
        self._recent.put(frozen(asset), self._clock() + self._ttl)

    async def arrays(self, ids: set[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out, missing = {}, []
        for asset_id in sorted(ids):
            asset = self._recent.get(asset_id)
            if asset is not None:
                out[asset_id] = (asset.vertices, asset.faces)
            else:
                missing.append(asset_id)
        for asset_id in missing:
            meta_key, data_key = self._keys(asset_id)
            async with self._redis.pipeline(transaction=False) as pipe:
                pipe.get(meta_key)
                pipe.get(data_key)
                pipe.pttl(data_key)
                meta, data, pttl = await pipe.execute()
            if meta is None or data is None:
                continue
            vertices, faces = await off_loop(unpack, data, size=len(data), inline_bytes=INLINE_BYTES)
            asset = Asset(json.loads(meta), vertices, faces)
            if pttl and pttl > 0:  # forget it here no later than Redis does
                self._recent.put(asset, self._clock() + pttl / 1000)
            out[asset_id] = (vertices, faces)
        return out

    def __len__(self) -> int:
        return len(self._recent)
