"""``POST /v1/validate``: is the scene valid, how big is it, where is it?"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from service.body import read_model
from service.deps import ServicesDep, errors, request_body, require_api_key
from service.models import ValidateRequest, ValidateResponse
from service.scenes import Scene, check_scene, scene_bounds

router = APIRouter(prefix="/v1", tags=["validate"], dependencies=[Depends(require_api_key)])


def report(scene: Scene) -> dict:
    """The validation report of a checked scene."""
    warnings = []
    own = scene_bounds(scene.node)
    if own is None:
        box = None
        warnings.append("the scene is unbounded: /v1/mesh needs explicit bounds for it")
    else:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in own)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            box = None
            warnings.append("the scene's bounds are not finite numbers: give explicit bounds to mesh it")
        else:
            box = {"min": lo.tolist(), "max": hi.tolist()}
            if np.any(hi - lo <= 0):
                warnings.append("the scene's bounds are empty along some axis: its mesh will be empty")
    return {"valid": True, "node_count": scene.node_count, "depth": scene.depth, "bounds": box,
            "warnings": warnings}


@router.post("/validate", operation_id="validate", summary="Validate a scene", response_model=None,
             responses={200: {"model": ValidateResponse}, **errors(400, 401, 413, 415, 422)},
             openapi_extra=request_body(ValidateRequest))
async def validate(request: Request, svc: ServicesDep):
    """Node count, depth (the root alone is 1), conservative bounds (null when unbounded) and
    warnings; or a 422 problem whose `errors` point into the scene."""
    settings = svc.settings
    body = await read_model(request, ValidateRequest, settings.max_body_bytes)
    scene = await check_scene(body.scene, settings, svc.assets)
    return JSONResponse(report(scene))
