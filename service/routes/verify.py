"""``POST /v1/verify``: every sharp boolean of a scene cross-checked against manifold3d."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from service.body import read_model
from service.cache import Entry
from service.deps import ServicesDep, errors, request_body, require_api_key
from service.models import VerifyRequest, VerifyResponse
from service.scenes import plan_verify
from service.work import Timings, run

router = APIRouter(prefix="/v1", tags=["verify"], dependencies=[Depends(require_api_key)])
MEDIA_TYPE = "application/json"


@router.post("/verify", operation_id="verify", summary="Cross-check the booleans against manifold3d",
             response_model=None, responses={
                 200: {"model": VerifyResponse, "headers": {
                     "Server-Timing": {"description": "time of each stage", "schema": {"type": "string"}},
                     "X-Cache": {"description": "hit or miss", "schema": {"type": "string"}}}},
                 **errors(400, 401, 413, 415, 422, 503, 504)},
             openapi_extra=request_body(VerifyRequest))
async def verify(request: Request, svc: ServicesDep):
    """For every sharp boolean (union, intersection, difference with smooth 0), the mesh of its
    own field against manifold3d's boolean of its children's meshes, on a grid of `resolution`
    cells over the boolean's bounds: both volumes, their relative difference, the volume of the
    symmetric difference, a sampled two-sided surface distance, and `agrees` when the 99th
    percentile distance is at most 2·√3·h and the symmetric difference at most h/2 × area (h the
    grid step). Smooth booleans, blends and unbounded booleans are listed as not comparable.
    Pointers are into the request (`/scene/...`)."""
    timings = Timings()
    body = await read_model(request, VerifyRequest, svc.settings.max_body_bytes)
    timings.lap("parse")
    plan = await plan_verify(body, svc.settings, svc.assets)
    timings.lap("validate")
    cached = await svc.cache.get(plan.key)
    timings.lap("cache", "hit" if cached else "miss")
    svc.metrics.cache.labels("hit" if cached else "miss").inc()
    if cached is None:
        result = await run(svc.pool, svc.metrics, "verify", (plan.scene.node, plan.resolution, plan.bounds, plan.extractor),
                           svc.settings.request_timeout_s, on_start=lambda: timings.lap("queue"))
        for stage, seconds in result["timings"].items():
            timings.add(stage, seconds)
            svc.metrics.stage.labels(stage).observe(seconds)
        cached = Entry(result["body"], {"media_type": MEDIA_TYPE, "format": "json"})
        await svc.cache.put(plan.key, cached)
        hit = "miss"
    else:
        hit = "hit"
    return Response(cached.body, media_type=MEDIA_TYPE,
                    headers={"Server-Timing": timings.header(), "X-Cache": hit})
