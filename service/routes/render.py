"""``POST /v1/render``: a scene in, a PNG preview out, drawn offscreen in a worker process."""

from __future__ import annotations

import math

from fastapi import APIRouter, Depends, Header, Request
from fastapi.responses import Response

from sdf.eval.slope import lipschitz
from service.body import read_model
from service.cache import Entry
from service.deps import ServicesDep, binary_content, errors, negotiate, request_body, require_api_key
from service.models import MeshRequest, RenderRequest
from service.problems import invalid, over_limit
from service.routes.mesh import etag_of, matches, not_modified, stored
from service.scenes import content_key, plan_mesh
from service.work import Timings, run

router = APIRouter(prefix="/v1", tags=["render"], dependencies=[Depends(require_api_key)])
MEDIA_TYPE = "image/png"
RENDER_EXAMPLE = {"summary": "a rounded box minus a sphere, from the front right", "value": {
    "scene": {"type": "difference", "smooth": 0.05, "children": [
        {"type": "box", "size": [2, 2, 2], "rounding": 0.2}, {"type": "sphere", "radius": 1.25}]},
    "resolution": 96, "width": 480, "height": 360, "azimuth": 35, "elevation": 25}}
_HEADERS = {name: {"schema": {"type": "integer"}} for name in ("X-Mesh-Vertices", "X-Mesh-Triangles")} | {
    "ETag": {"description": "content address of the canonical request", "schema": {"type": "string"}},
    "Server-Timing": {"description": "time of each stage (mesh, render)", "schema": {"type": "string"}},
    "X-Cache": {"description": "hit or miss", "schema": {"type": "string"}}}


def _check_size(body: RenderRequest, limit: int) -> None:
    for key in ("width", "height"):
        value = getattr(body, key)
        if value > limit:
            raise over_limit("max_image_size", limit, f"{key} {value} is over the limit of {limit} pixels",
                             errors=[{"pointer": f"/{key}", "message": f"at most {limit}", "kind": "limit"}])


@router.post("/render", operation_id="render", summary="Render a PNG preview of a scene",
             response_class=Response, openapi_extra=request_body(RenderRequest, {"csg": RENDER_EXAMPLE}),
             responses={200: {"description": "the picture, a PNG (application/octet-stream when the "
                              "request's Accept asks for that instead)", "headers": _HEADERS,
                              "content": binary_content(MEDIA_TYPE)},
                        304: {"description": "If-None-Match matched the ETag"},
                        **errors(400, 401, 413, 415, 422, 503, 504)})
async def render(request: Request, svc: ServicesDep, if_none_match: str | None = Header(
        None, description="an ETag from an earlier answer: 304 when the picture would be the same")):
    """Meshes the scene as `/v1/mesh` does and pictures it offscreen from a camera orbiting the
    mesh's centre (Z-up; azimuth 0 looks from -y, elevation raises the camera, zoom 1 fits the
    bounding sphere), shaded with the field's normals. Same limits and errors as `/v1/mesh`, plus
    `SDF_MAX_IMAGE_SIZE` on `width` and `height`."""
    timings = Timings()
    body = await read_model(request, RenderRequest, svc.settings.max_body_bytes)
    _check_size(body, svc.settings.max_image_size)
    timings.lap("parse")
    tracing = body.method == "trace"
    extraction = {} if tracing else {"extractor": body.extractor, "simplify": body.simplify}  # a trace has no mesh
    mesh_body = MeshRequest(scene=body.scene, resolution=body.resolution, bounds=body.bounds,
                            booleans=body.booleans, **extraction)
    plan = await plan_mesh(mesh_body, svc.settings, svc.assets)
    view = body.view()
    if tracing and not math.isfinite(lipschitz(plan.scene.node)):
        raise invalid([{"pointer": "/method", "kind": "no_slope_bound", "message": "the scene has no slope "
                        "bound (a superellipsoid with an exponent over 2), so sphere tracing cannot bound its "
                        "steps: use method 'mesh'"}])
    key = content_key("render", mesh=plan.key, view=view, **({"method": "trace"} if tracing else {}))
    timings.lap("validate")
    etag = etag_of(key)
    if matches(if_none_match, etag, await stored(svc, if_none_match, key)):
        return not_modified(etag)
    entry = await svc.cache.get(key)
    timings.lap("cache", "hit" if entry else "miss")
    svc.metrics.cache.labels("hit" if entry else "miss").inc()
    hit = "hit" if entry is not None else "miss"
    if entry is None:
        result = await run(svc.pool, svc.metrics, "trace" if tracing else "render",
                           (plan.scene.node, plan.settings.bounds, view) if tracing else
                           (plan.scene.node, plan.settings, view),
                           svc.settings.request_timeout_s, on_start=lambda: timings.lap("queue"))
        for stage, seconds in result["timings"].items():
            timings.add(stage, seconds)
            svc.metrics.stage.labels(stage).observe(seconds)
        entry = Entry(result["body"], {"vertices": result.get("vertices"), "triangles": result.get("triangles"),
                                       "media_type": MEDIA_TYPE, "format": "png"})
        await svc.cache.put(key, entry)
    headers = {"ETag": etag, "X-Cache": hit, "Server-Timing": timings.header(),
               "Content-Disposition": 'inline; filename="render.png"',
               **({} if entry.meta.get("vertices") is None else {  # a traced picture has no mesh
                   "X-Mesh-Vertices": str(entry.meta["vertices"]), "X-Mesh-Triangles": str(entry.meta["triangles"])})}
    return negotiate(request, Response(entry.body, media_type=MEDIA_TYPE, headers=headers))
