"""``POST /v1/mesh``: a scene in, a mesh file out (cached by content address, ETag/304)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Header, Request
from fastapi.responses import Response

import sdf
from service.assets import AssetStore
from service.body import parse_model, read_body
from service.cache import Entry
from service.cluster import scheduler_for
from service.deps import (
    Services,
    ServicesDep,
    binary_content,
    errors,
    negotiate,
    request_body,
    require_api_key,
)
from service.encoding import gzipped, representation_etag, will_gzip
from service.headers import matches
from service.models import MeshRequest
from service.plans import PlanMemo
from service.scenes import MeshPlan, plan_mesh
from service.settings import Settings
from service.work import Timings, run

router = APIRouter(prefix="/v1", tags=["mesh"], dependencies=[Depends(require_api_key)])

_MESH_HEADERS = {
    "ETag": {"description": "content address of the canonical request", "schema": {"type": "string"}},
    "X-Mesh-Vertices": {"schema": {"type": "integer"}},
    "X-Mesh-Triangles": {"schema": {"type": "integer"}},
    "X-Mesh-Volume": {"description": "volume enclosed by the mesh (after decimate/smooth)",
                      "schema": {"type": "number"}},
    "X-Mesh-Area": {"description": "surface area of the mesh", "schema": {"type": "number"}},
    "Server-Timing": {"description": "time of each stage", "schema": {"type": "string"}},
    "X-Cache": {"description": "hit or miss", "schema": {"type": "string"}},
}
MESH_RESPONSES = {
    200: {"description": "the mesh file, in the media type of its format (application/octet-stream when "
                         "the request's Accept asks for that instead)", "headers": _MESH_HEADERS,
          "content": binary_content(*sdf.MEDIA_TYPES.values())},
    304: {"description": "If-None-Match matched the ETag: the client's copy is current"},
    **errors(400, 401, 413, 415, 422, 503, 504),
}


def etag_of(key: str) -> str:
    return f'"{key}"'


async def stored(svc: Services, if_none_match: str | None, key: str) -> bool:
    """Whether the result of ``key`` is stored, looked up only for ``If-None-Match: *``."""
    return bool(if_none_match) and "*" in if_none_match and await svc.cache.get(key) is not None


def not_modified(etag: str) -> Response:
    return Response(status_code=304, headers={"ETag": etag})


def file_response(entry: Entry, key: str, timings: Timings, cache: str) -> Response:
    """The mesh file with its headers, as /v1/mesh and /v1/jobs/{id}/result return it."""
    fmt = entry.meta.get("format", "glb")
    headers = {"ETag": etag_of(key), "X-Mesh-Vertices": str(entry.meta.get("vertices", 0)),
               "X-Mesh-Triangles": str(entry.meta.get("triangles", 0)), "X-Cache": cache,
               **{f"X-Mesh-{k.title()}": repr(float(entry.meta[k])) for k in ("volume", "area")
                  if k in entry.meta},
               "Server-Timing": timings.header(),
               "Content-Disposition": f'inline; filename="mesh.{fmt}"'}
    return Response(entry.body, media_type=entry.meta["media_type"], headers=headers)


async def produce(svc: Services, plan: MeshPlan, timings: Timings) -> tuple[Entry, str]:
    """The mesh file for ``plan``: from the cache, or made by a worker (and then cached)."""
    cached = await svc.cache.get(plan.key)
    timings.lap("cache", "hit" if cached else "miss")
    svc.metrics.cache.labels("hit" if cached else "miss").inc()
    if cached is not None:
        return cached, "hit"
    result = await run(svc.pool, svc.metrics, "mesh",
                       (plan.scene.node, plan.settings, plan.format,
                        scheduler_for(svc.settings, plan.settings.resolution), plan.compression),
                       svc.settings.request_timeout_s, on_start=lambda: timings.lap("queue"))
    for stage in ("mesh", "post", "export"):
        timings.add(stage, result["timings"][stage])
        svc.metrics.stage.labels(stage).observe(result["timings"][stage])
    timings.restart()
    entry = Entry(result["body"], {"vertices": result["vertices"], "triangles": result["triangles"],
                                   "volume": result["volume"], "area": result["area"],
                                   "media_type": sdf.MEDIA_TYPES[plan.format], "format": plan.format,
                                   "timings": result["timings"]})
    await svc.cache.put(plan.key, entry)
    return entry, "miss"


async def read_plan(request: Request, settings: Settings, timings: Timings,
                    assets: AssetStore | None = None, plans: PlanMemo | None = None) -> MeshPlan:
    """Body → checked plan (the assets it names from ``assets``), parse and validate timed; the same
    bytes again take their plan from ``plans`` (see ``service.plans``)."""
    data = await read_body(request, settings.max_body_bytes)
    plan = plans.get(data) if plans is not None else None
    if plan is not None:
        timings.lap("plan", "remembered")
        return plan
    body = await parse_model(data, MeshRequest)
    timings.lap("parse")
    plan = await plan_mesh(body, settings, assets)
    timings.lap("validate")
    if plans is not None and b'"asset"' not in data:  # an asset may expire: such plans are made anew
        plans.put(data, plan)
    return plan


@router.post("/mesh", operation_id="mesh", summary="Polygonize a scene", response_class=Response,
             responses=MESH_RESPONSES, openapi_extra=request_body(MeshRequest))
async def mesh(request: Request, svc: ServicesDep, if_none_match: str | None = Header(
        None, description="an ETag from an earlier answer: 304 when the mesh would be the same")):
    """Meshes the scene and returns the file (glb by default) with `X-Mesh-Vertices`,
    `X-Mesh-Triangles`, `Server-Timing` and an `ETag` that depends only on the canonical request
    (key order and default values do not change it)."""
    timings = Timings()
    plan = await read_plan(request, svc.settings, timings, svc.assets, svc.plans)
    accept_encoding = request.headers.get("accept-encoding")
    gzip_encoded = will_gzip(accept_encoding, sdf.MEDIA_TYPES[plan.format])  # obj, off, gltf
    etag = representation_etag(etag_of(plan.key), gzip_encoded)
    if matches(if_none_match, etag, await stored(svc, if_none_match, plan.key)):
        return not_modified(etag)
    entry, cache = await produce(svc, plan, timings)
    return await gzipped(accept_encoding, negotiate(request, file_response(entry, plan.key, timings, cache)))
