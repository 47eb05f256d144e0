"""Service settings: every ``SDF_`` environment variable of the contract, each with a sane default.

``get_settings()`` is cached; tests build their own ``Settings(...)`` and pass it to
``create_app(settings)`` instead of touching the environment.
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


def _default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


class Settings(BaseSettings):
    """Limits and wiring of one service process (read from ``SDF_*`` variables).

    Keyword arguments take precedence over the environment; the settings are frozen.

    >>> s = Settings(max_resolution=64, cors_origins="https://a.example, https://b.example",
    ...              api_key=" ")
    >>> s.max_resolution, s.cors_origins, s.api_key
    (64, ['https://a.example', 'https://b.example'], None)
    >>> Settings(cors_origins='["*"]').cors_origins
    ['*']
    """

    model_config = SettingsConfigDict(env_prefix="SDF_", extra="ignore", frozen=True)

    # limits, each checked before any work starts
    max_resolution: int = Field(256, ge=2, description="largest resolution a request may ask for")
    max_nodes: int = Field(10_000, ge=1, description="most nodes in one scene")
    max_depth: int = Field(128, ge=1, description="deepest nesting of nodes (the root alone is 1)")
    max_points: int = Field(100_000, ge=1, description="most points in one /v1/evaluate request")
    max_smooth_iterations: int = Field(100, ge=0, description="most Taubin smoothing iterations a "
                                       "request may ask for")
    max_body_bytes: int = Field(8 * 1024 * 1024, ge=1024, description="largest request body, bytes")
    body_timeout_s: float = Field(30.0, gt=0, description="a request body must arrive within this time, else "
                                  "408 and the connection is closed")
    max_connections: int = Field(1024, ge=1, description="most connections open at once (uvicorn's "
                                 "limit_concurrency: 503 past it)")
    request_timeout_s: float = Field(60.0, gt=0, description="time limit of a request's work")
    job_timeout_s: float = Field(600.0, gt=0, description="time limit of one job's work")
    max_image_size: int = Field(2048, ge=16, description="largest width or height of a /v1/render picture, pixels")
    max_asset_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="largest mesh file a POST /v1/assets "
                                 "may upload, bytes")
    max_asset_triangles: int = Field(2_000_000, ge=1, description="most triangles in one mesh: an uploaded "
                                     "asset, or a mesh node's inline triangles or file")

    # the process pool
    workers: int = Field(default_factory=_default_workers, ge=1, le=256,
                         description="processes doing mesh and evaluation work")
    queue: int = Field(16, ge=0, description="requests allowed to wait for a worker before 503")
    max_jobs: int = Field(64, ge=1, description="jobs queued or running at once before 503")
    worker_memory_bytes: int | None = Field(None, ge=64 * 1024 * 1024, description="memory ceiling of each "
                                            "worker process (RLIMIT_DATA); work that would pass it is 413; "
                                            "unset: the machine's memory / (2 × SDF_WORKERS)")
    job_result_bytes: int = Field(512 * 1024 * 1024, ge=0, description="in-process budget of finished jobs' "
                                  "results; past it the oldest results are dropped (their jobs say so)")
    client_share: float = Field(0.5, gt=0, le=1, description="most of the workers, of the queue and of "
                                "SDF_MAX_JOBS that one client (an API key, else an address) holds; past it 503")
    job_share: float = Field(0.5, gt=0, le=1, description="most of the workers that jobs together hold "
                             "(at least one), so that requests are served during a flood of jobs")
    lend_idle: bool = Field(True, description="let a client past its share use workers nobody waits for; a "
                            "client within its share takes such a lent worker back at once (the lent task "
                            "is restarted). false: shares are hard limits even for a lone client")
    queue_wait_s: float = Field(10.0, gt=0, description="longest wait of a request for a worker; past it "
                                "503 with Retry-After (never a 504 for work that did not start)")
    redis_timeout_s: float = Field(1.0, gt=0, le=60, description="socket timeout of each Redis call; after "
                                   "a failure Redis is skipped for a few seconds (circuit breaker)")

    # results
    cache_bytes: int = Field(256 * 1024 * 1024, ge=0, description="in-process cache budget; 0 = off")
    plan_memo_bytes: int = Field(32 * 1024 * 1024, ge=0, description="budget of the checked mesh plans kept by "
                                 "the bytes of their bodies (a repeated body skips parsing and validation); 0 = off")
    cache_ttl_s: int = Field(24 * 3600, ge=1, description="lifetime of a cached result in Redis")
    job_ttl_s: int = Field(3600, ge=1, description="how long finished jobs and results are kept")
    asset_ttl_s: int = Field(7 * 24 * 3600, ge=1, description="how long an uploaded asset is kept (uploading "
                             "the same file again renews it)")
    asset_memory_bytes: int = Field(512 * 1024 * 1024, ge=1024 * 1024, description="in-process asset memory: the asset "
                                    "store itself without Redis; with Redis, the cache of assets read from it")
    job_heartbeat_s: float = Field(5.0, gt=0, le=3600, description="how often a replica records that it is "
                                   "alive (Redis); its unfinished jobs fail after 3 missed beats")

    # wiring
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="origins allowed by CORS: comma-separated or a JSON list; * for any")
    api_key: str | None = Field(None, description="when set, every /v1 call needs header X-API-Key: one "
                                "key, or several comma-separated (each its own client)")
    auth_failures: int = Field(20, ge=0, description="wrong API keys one address may send per minute; past "
                               "it 429 with Retry-After (0 = no throttle)")
    trusted_proxies: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="addresses or networks of proxies whose X-Forwarded-For / X-Real-IP "
        "name the client (comma-separated)")
    redis_url: str | None = Field(None, description="shared cache and job state; in-process when unset")
    dask_scheduler: str | None = Field(None, description="Dask scheduler for blocks of large meshes")
    dask_min_resolution: int = Field(384, ge=2, description="smallest resolution meshed on the Dask cluster")
    log_level: str = Field("info", description="level of the JSON logs")
    playground_job_resolution: int = Field(
        160, ge=2, description="the playground (GET /) meshes at this resolution or above through /v1/jobs")

    @field_validator("cors_origins", "trusted_proxies", mode="before")
    @classmethod
    def _split_origins(cls, value):
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return value

    @field_validator("api_key", "redis_url", "dask_scheduler", "worker_memory_bytes", mode="before")
    @classmethod
    def _empty_is_unset(cls, value):
        return None if isinstance(value, str) and not value.strip() else value


@lru_cache(maxsize=1)
def machine_memory() -> int:
    """Bytes of memory this process may use: the machine's, or its cgroup's limit when lower (read
    once: every mesh request asks)."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = open(path).read().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def worker_memory(settings: Settings) -> int:
    """Each worker's memory ceiling: ``SDF_WORKER_MEMORY_BYTES``, by default memory / (2 × workers)."""
    return settings.worker_memory_bytes or machine_memory() // (2 * settings.workers)


@lru_cache
def get_settings() -> Settings:
    """The settings from the environment, read once."""
    return Settings()
