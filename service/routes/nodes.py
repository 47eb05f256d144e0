"""``GET /v1/nodes``: the catalogue of node types."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from service.catalogue import catalogue
from service.deps import errors, require_api_key
from service.encoding import gzipped
from service.models import NodeCatalogue

router = APIRouter(prefix="/v1", tags=["nodes"], dependencies=[Depends(require_api_key)])


@router.get("/nodes", operation_id="list_nodes", summary="The node catalogue", response_model=None,
            responses={200: {"model": NodeCatalogue}, **errors(401)})
async def list_nodes(request: Request):
    """Every node type with its keys, defaults, JSON schema (refs resolve against `$defs` at the
    root of this document) and one example scene."""
    return await gzipped(request.headers.get("accept-encoding"),  # 140 kB of JSON, gzip-encoded on request
                         JSONResponse(catalogue(), headers={"Cache-Control": "public, max-age=300"}))
