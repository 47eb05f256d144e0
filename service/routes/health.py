"""Operations: ``/healthz`` (alive), ``/readyz`` (ready to take work), ``/metrics`` (Prometheus)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.deps import ServicesDep, errors
from service.models import Health, Ready
from service.problems import Problem

router = APIRouter(tags=["operations"])


@router.get("/healthz", operation_id="healthz", summary="Alive", response_model=Health)
async def healthz():
    """Answers at once whatever the workers are doing: it touches neither the pool nor the cache."""
    return JSONResponse({"status": "ok"})


@router.get("/readyz", operation_id="readyz", summary="Ready to take work", response_model=Ready,
            responses=errors(503))
async def readyz(svc: ServicesDep):
    """200 while workers are alive, the queue has room and Redis (when configured) answers."""
    pool = svc.pool
    if pool is None:
        raise Problem(503, "not ready: the worker pool is not started yet", "not-ready",
                      headers={"Retry-After": "1"})
    state = {"status": "ready", "workers": pool.alive, "busy": pool.busy, "queued": pool.queued,
             "queue_limit": pool.queue_limit, "cache": svc.cache.backend, "jobs": svc.jobs.backend}
    reasons = []
    if state["workers"] == 0:
        reasons.append("no worker process is alive")
    if state["busy"] >= pool.size and state["queued"] >= pool.queue_limit:
        reasons.append("every worker is busy and the queue is full")
    if not await svc.cache.ping():
        reasons.append("Redis does not answer")
    if reasons:
        raise Problem(503, "not ready: " + "; ".join(reasons), "not-ready", headers={"Retry-After": "2"},
                      state={**state, "status": "not ready"})
    return JSONResponse(state)


@router.get("/metrics", operation_id="metrics", summary="Prometheus metrics",
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                             "description": "Prometheus text exposition format"}},
            response_class=Response)
async def metrics(svc: ServicesDep):
    return Response(generate_latest(svc.metrics.registry), media_type=CONTENT_TYPE_LATEST)
