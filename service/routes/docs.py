"""``/docs``: Swagger UI with every asset served from ``service/static`` (works offline); and
``/problems/{kind}``, what each problem ``type`` means (problem types are relative URIs to it)."""

from __future__ import annotations

from http import HTTPStatus

from fastapi import APIRouter
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import JSONResponse

from service.problems import KINDS, Problem

router = APIRouter(include_in_schema=False)
ASSETS = "/static/swagger-ui"
_STATUS_KINDS = {status.phrase.lower().replace(" ", "-").replace("'", ""): status for status in HTTPStatus}


@router.get("/docs")
async def docs():
    return get_swagger_ui_html(
        openapi_url="/openapi.json", title="sdf service: API docs",
        swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js", swagger_css_url=f"{ASSETS}/swagger-ui.css",
        swagger_favicon_url=f"{ASSETS}/favicon-32x32.png",
        swagger_ui_parameters={"validatorUrl": None, "tryItOutEnabled": True, "displayRequestDuration": True})


@router.get("/problems/{kind}")
async def problem_type(kind: str):
    if kind in KINDS:
        return JSONResponse({"type": f"/problems/{kind}", "description": KINDS[kind]})
    if kind in _STATUS_KINDS:
        status = _STATUS_KINDS[kind]
        return JSONResponse({"type": f"/problems/{kind}", "description": f"HTTP {status.value} {status.phrase}"})
    raise Problem(404, f"there is no problem type {kind!r}", "not-found")
