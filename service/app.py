"""``create_app(settings)``: the FastAPI application, its routers, middleware and error mapping.

The worker pool, the cache and the job store are created in the app's lifespan (so importing
this module starts nothing) and reached by routes through ``request.app.state.services``.
"""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from starlette.middleware.cors import CORSMiddleware

from service import openapi, problems
from service.assets import MemoryAssetStore, RedisAssetStore
from service.cache import MemoryCache, NoCache, RedisCache, redis_client
from service.deps import EXPOSED, Services
from service.encoding import GzipStaticFiles
from service.headers import HeadersMiddleware
from service.jobs import Jobs, MemoryJobStore, RedisJobStore
from service.observe import Metrics, ObserveMiddleware
from service.plans import PlanMemo
from service.routes import ROUTERS
from service.settings import Settings, get_settings, worker_memory
from service.workers import Pool

log = logging.getLogger("service")
STATIC = Path(__file__).resolve().parent / "static"
VERSION = "0.1.0"
TAGS = [
    {"name": "mesh", "description": "polygonize a scene into a mesh file"},
    {"name": "render", "description": "a PNG preview of a scene, rendered on the server"},
    {"name": "evaluate", "description": "sample the field at points"},
    {"name": "validate", "description": "check a scene without meshing it"},
    {"name": "verify", "description": "cross-check the scene's booleans against manifold3d"},
    {"name": "nodes", "description": "the catalogue of node types"},
    {"name": "jobs", "description": "long mesh work, polled"},
    {"name": "assets", "description": "upload a triangle mesh once, name it in scenes by its id"},
    {"name": "operations", "description": "health, readiness and metrics"},
]


@asynccontextmanager
async def lifespan(app: FastAPI):
    svc: Services = app.state.services
    settings = svc.settings
    if settings.redis_url:
        svc.redis = redis_client(settings.redis_url, settings.redis_timeout_s)
        svc.cache = RedisCache(svc.redis, settings.cache_ttl_s)
        store = RedisJobStore(svc.redis)
        svc.assets = RedisAssetStore(svc.redis, settings.asset_ttl_s, settings.asset_memory_bytes)
    else:
        svc.cache = MemoryCache(settings.cache_bytes) if settings.cache_bytes else NoCache()
        store = MemoryJobStore(settings.job_result_bytes)
        svc.assets = MemoryAssetStore(settings.asset_memory_bytes, settings.asset_ttl_s)
    svc.pool = Pool(settings.workers, settings.queue,
                    on_restart=lambda reason: svc.metrics.restarts.labels(reason).inc(),
                    client_share=settings.client_share, job_share=settings.job_share,
                    wait_s=settings.queue_wait_s, memory_bytes=worker_memory(settings),
                    lend_idle=settings.lend_idle)
    await svc.pool.start()
    svc.jobs = Jobs(store, svc.pool, svc.cache, settings, svc.metrics)
    await svc.jobs.start()
    svc.metrics.bind(svc.pool, svc.cache, svc.jobs)
    log.info("ready", extra={"fields": {"workers": settings.workers, "queue": settings.queue,
                                        "cache": svc.cache.backend, "jobs": store.backend,
                                        "assets": svc.assets.backend}})
    try:
        yield
    finally:
        await svc.jobs.close()
        await svc.pool.close()
        if svc.redis is not None:
            await svc.redis.aclose()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service, configured by ``settings`` (by default from the ``SDF_*`` environment)."""
    settings = settings or get_settings()
    app = FastAPI(title="sdf service", version=VERSION, lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_tags=TAGS)
    app.state.services = Services(settings=settings, metrics=Metrics(),
                                  plans=PlanMemo(settings.plan_memo_bytes) if settings.plan_memo_bytes else None)
    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", GzipStaticFiles(directory=STATIC), name="static")  # text files gzip-encoded
    problems.install(app)
    openapi.install(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["GET", "POST", "OPTIONS"],
                           allow_headers=["Content-Type", "X-API-Key", "If-None-Match", "X-Request-ID"],
                           expose_headers=list(EXPOSED), max_age=600)
    app.add_middleware(HeadersMiddleware)  # HEAD as GET, nosniff, pages' CSP (SPEC §6.7)
    app.add_middleware(ObserveMiddleware, metrics=app.state.services.metrics)
    return app
