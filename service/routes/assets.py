"""Assets: ``POST /v1/assets`` (a mesh file in, its id and measures out), ``GET /v1/assets/{id}``.

The body is the file itself, its ``Content-Type`` one of the five media types of SPEC 6.1. It
streams in under ``SDF_MAX_ASSET_BYTES`` (413 past it, before the rest is read); it is read and
checked in a worker process (a 64 MiB OBJ is seconds of parsing: never on the event loop); the
id is the SHA-256 of the bytes, so the same file is the same asset on every replica. Uploading
a file the store already holds answers from the store, renewing its time to live, without
reading the file again.
"""

from __future__ import annotations

import hashlib

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from service.assets import ID, Asset, AssetStore, TooLarge, media_formats
from service.body import INLINE_BYTES, read_bytes
from service.deps import ERRORS, ServicesDep, require_api_key
from service.models import AssetInfo
from service.problems import MEDIA_TYPE, Problem, invalid, over_limit
from service.work import Timings, run

router = APIRouter(prefix="/v1/assets", tags=["assets"], dependencies=[Depends(require_api_key)])
_BINARY = {"schema": {"type": "string", "format": "binary"}}
_PROBLEM = {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemBody"}}}
_INFO = {"application/json": {"schema": {"$ref": "#/components/schemas/AssetInfo"}}}
NOT_FOUND = {"description": "no such asset: never uploaded, or expired (SDF_ASSET_TTL_S)", "content": _PROBLEM}


def _problem(description: str) -> dict:
    return {"description": description, "content": _PROBLEM}


def _unavailable(exc: Exception) -> Problem:
    return Problem(503, f"the asset store does not answer ({type(exc).__name__}); retry shortly",
                   "store-unavailable", headers={"Retry-After": "2"})


def format_of(content_type: str | None) -> str:
    """The mesh format a ``Content-Type`` names; 415 listing the accepted types otherwise."""
    formats = media_formats()
    kind = (content_type or "").split(";")[0].strip().lower()
    if kind in formats:
        return formats[kind]
    said = f"got {content_type!r}" if content_type else "none was given"
    raise Problem(415, f"send the mesh file with its media type as Content-Type ({', '.join(formats)}); "
                  f"{said}", "unsupported-media-type", accepted=list(formats))


def _location(asset_id: str) -> str:
    return f"/v1/assets/{asset_id}"


async def _read(svc, data: bytes, fmt: str, timings: Timings) -> Asset:
    settings = svc.settings
    result = await run(svc.pool, svc.metrics, "asset", (data, fmt, settings.max_asset_triangles),
                       settings.request_timeout_s, on_start=lambda: timings.lap("queue"))
    if "over" in result:
        limit = settings.max_asset_triangles
        raise over_limit("max_asset_triangles", limit, f"the mesh has {result['over']} triangles, over the "
                         f"limit of {limit}; decimate it before uploading, or use a server with a higher "
                         "SDF_MAX_ASSET_TRIANGLES")
    if "invalid" in result:
        raise invalid([{"pointer": "", "message": result["invalid"], "kind": "mesh_invalid"}])
    for stage, seconds in result["timings"].items():
        timings.add(stage, seconds)
    timings.restart()
    return Asset(result["meta"], result["vertices"], result["faces"])


@router.post("", operation_id="create_asset", summary="Upload a triangle mesh", status_code=201,
             response_model=None, openapi_extra={"requestBody": {
                 "required": True, "description": "the mesh file's bytes, with its media type as Content-Type",
                 "content": {media: _BINARY for media in media_formats()}}},
             responses={201: {"description": "stored (or already stored: the same file has the same id)",
                              "content": _INFO, "headers": {
                                  "Location": {"description": "/v1/assets/{id}", "schema": {"type": "string"}},
                                  "Server-Timing": {"description": "time of each stage",
                                                    "schema": {"type": "string"}}}},
                        401: ERRORS[401],
                        413: _problem("over SDF_MAX_ASSET_BYTES or SDF_MAX_ASSET_TRIANGLES (the body names "
                                      "the limit, its value and its setting)"),
                        415: _problem("Content-Type is not one of the mesh media types (`accepted` lists them)"),
                        422: _problem("not a mesh of its format, no triangles, face indices out of range or "
                                      "coordinates not finite: `errors` says which"),
                        503: ERRORS[503], 504: ERRORS[504]})
async def create_asset(request: Request, svc: ServicesDep):
    """Reads the file (binary or ASCII STL, OBJ, PLY, OFF or GLB; GLB in glTF axes, mapped back to
    scene axes as `/v1/mesh` writes it) and answers its id, `sha256:<hex of the bytes>`, with its
    vertex and triangle counts, bounds, whether it is closed, and its volume when it is. Name it
    in a scene as `{"type": "mesh", "asset": "<id>"}`. Uploading the same bytes again answers
    201 with the same id and renews its time to live (`SDF_ASSET_TTL_S`)."""
    settings = svc.settings
    timings = Timings()
    fmt = format_of(request.headers.get("content-type"))
    data = await read_bytes(request, settings.max_asset_bytes, "max_asset_bytes",
                            "decimate the mesh or send a binary format (STL, PLY, GLB), or use a server "
                            "with a higher SDF_MAX_ASSET_BYTES")
    digest = (hashlib.sha256(data) if len(data) <= INLINE_BYTES
              else await run_in_threadpool(hashlib.sha256, data)).hexdigest()
    asset_id = "sha256:" + digest
    timings.lap("receive")
    store: AssetStore = svc.assets
    try:
        meta = await store.renew(asset_id)
    except Exception as exc:  # noqa: BLE001 - Redis gone
        raise _unavailable(exc) from None
    timings.lap("store", "hit" if meta else "miss")
    if meta is None:
        asset = await _read(svc, data, fmt, timings)
        asset = Asset({"id": asset_id, **asset.meta}, asset.vertices, asset.faces)
        try:
            await store.put(asset)
        except TooLarge:
            raise over_limit("asset_memory_bytes", settings.asset_memory_bytes,
                             f"the mesh's arrays need {asset.nbytes} bytes, more than this server keeps for "
                             f"all its assets ({settings.asset_memory_bytes} bytes, SDF_ASSET_MEMORY_BYTES)")
        except Exception as exc:  # noqa: BLE001
            raise _unavailable(exc) from None
        timings.lap("store")
        meta = asset.meta
    return JSONResponse(meta, status_code=201, headers={"Location": _location(asset_id),
                                                         "Server-Timing": timings.header()})


@router.get("/{asset_id}", operation_id="get_asset", summary="An uploaded mesh's id and measures",
            response_model=None, responses={200: {"model": AssetInfo}, 401: ERRORS[401], 404: NOT_FOUND,
                                            503: _problem("the asset store (Redis) does not answer")})
async def get_asset(svc: ServicesDep, asset_id: str):
    """What `POST /v1/assets` answered for it, while it is kept (`SDF_ASSET_TTL_S` from its
    latest upload)."""
    if not ID.fullmatch(asset_id):
        raise Problem(404, f"there is no asset {asset_id!r}: asset ids are sha256: and 64 hex digits, "
                      "as POST /v1/assets answers", "asset-not-found")
    try:
        meta = await svc.assets.meta(asset_id)
    except Exception as exc:  # noqa: BLE001
        raise _unavailable(exc) from None
    if meta is None:
        raise Problem(404, f"there is no asset {asset_id}: it was never uploaded here, or it expired "
                      f"(assets are kept SDF_ASSET_TTL_S = {svc.settings.asset_ttl_s} s); upload the "
                      "file again with POST /v1/assets", "asset-not-found")
    return JSONResponse(meta)
