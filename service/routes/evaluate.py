"""``POST /v1/evaluate``: the field (and optionally its gradient) at given points."""

from __future__ import annotations

import json
import math

import numpy as np
from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from service.body import read_model
from service.deps import ServicesDep, errors, request_body, require_api_key
from service.encoding import gzipped
from service.models import EvaluateRequest, EvaluateResponse
from service.problems import invalid, over_limit
from service.scenes import check_scene
from service.work import Timings, run

router = APIRouter(prefix="/v1", tags=["evaluate"], dependencies=[Depends(require_api_key)])


def _bad_point(raw: list) -> dict | None:
    """The first point that is not [x, y, z] with finite numbers, as an error entry."""
    for i, point in enumerate(raw):
        if not isinstance(point, list) or len(point) != 3:
            return {"pointer": f"/points/{i}", "message": "each point is [x, y, z]: a list of 3 numbers",
                    "kind": "point_shape"}
        for j, value in enumerate(point):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return {"pointer": f"/points/{i}/{j}", "message": f"a coordinate must be a number, got "
                        f"{type(value).__name__}", "kind": "float_type"}
            try:
                if not math.isfinite(float(value)):
                    raise OverflowError
            except OverflowError:
                return {"pointer": f"/points/{i}/{j}", "message": "a coordinate must be a finite number",
                        "kind": "finite_number"}
    return None


def to_points(raw: list, limit: int) -> np.ndarray:
    """JSON points → (N, 3) float64; 413 past ``limit`` points, 422 with a pointer otherwise."""
    if len(raw) > limit:
        raise over_limit("max_points", limit, f"{len(raw)} points is over the limit of {limit} points; "
                         "send them in several requests")
    if not raw:
        return np.zeros((0, 3))
    try:
        points = np.array(raw)
    except (ValueError, TypeError, OverflowError):
        points = None
    if (points is None or points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "iuf"
            or not np.isfinite(points).all() or any(v is True or v is False for p in raw for v in p)):
        bad = _bad_point(raw)
        if bad is not None:
            raise invalid([bad])
        points = np.array(raw, dtype=np.float64)  # e.g. integers too long for int64
    return points.astype(np.float64)


@router.post("/evaluate", operation_id="evaluate", summary="Sample the field at points",
             response_model=None, responses={200: {"model": EvaluateResponse}, **errors(
                 400, 401, 413, 415, 422, 503, 504)}, openapi_extra=request_body(EvaluateRequest))
async def evaluate(request: Request, svc: ServicesDep):
    """Field values at each point (f < 0 inside), gradients when `gradient` is true, and the
    surface colours (sRGB, 0..1; SPEC §6.3) when `color` is true."""
    timings = Timings()
    body = await read_model(request, EvaluateRequest, svc.settings.max_body_bytes)
    points = to_points(body.points, svc.settings.max_points)
    timings.lap("parse")
    scene = await check_scene(body.scene, svc.settings, svc.assets)
    timings.lap("validate")
    if len(points) == 0:
        data = json.dumps({"values": [], **({"gradients": []} if body.gradient else {}),
                           **({"colors": []} if body.color else {})}, separators=(",", ":")).encode()
    else:
        result = await run(svc.pool, svc.metrics, "evaluate", (scene.node, points, body.gradient, body.color),
                           svc.settings.request_timeout_s, on_start=lambda: timings.lap("queue"))
        for stage, seconds in result["timings"].items():
            timings.add(stage, seconds)
        data = result["body"]
    return await gzipped(request.headers.get("accept-encoding"),  # big answers are gzip-encoded on request
                         Response(data, media_type="application/json", headers={"Server-Timing": timings.header()}))
