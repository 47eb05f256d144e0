"""Errors as ``application/problem+json`` (RFC 9457), and the one mapping from exceptions to them.

Every error the service answers goes through here: routes raise ``Problem``; the handlers turn
Starlette's 404/405, FastAPI's validation errors, scene errors and anything unexpected into the
same shape: ``type``, ``title``, ``status``, ``detail``, and ``errors`` (JSON Pointers) where
a value was at fault.
"""

from __future__ import annotations

import json
import logging
from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

import sdf
from sdf.errors import pointer
from sdf.scene import _short

MEDIA_TYPE = "application/problem+json"
TYPE_BASE = "/problems/"  # relative URI references: GET /problems/<kind> describes each type
KINDS = {
    "validation-error": "the request is not valid: each entry of `errors` points (JSON Pointer) at a value "
                        "and says what is allowed",
    "limit-exceeded": "the request is over a server limit: `limit`, `limit_value` and `setting` name it",
    "malformed-json": "the body is not JSON that can be parsed (syntax, encoding, or nesting too deep)",
    "unsupported-media-type": "the body must be sent as application/json (POST /v1/assets: as the mesh "
                              "file's media type, one of `accepted`)",
    "saturated": "every worker is busy and the queue is full: retry after `Retry-After` seconds",
    "timeout": "the work ran past its time limit and was stopped; ask for less, or use a job",
    "worker-lost": "the worker process doing the work died (e.g. out of memory); retry with less",
    "not-ready": "the server cannot take work now (no worker, full queue, or Redis down)",
    "unauthorized": "the server needs an X-API-Key header on /v1 calls",
    "too-many-attempts": "too many wrong API keys from this address: wait `Retry-After` seconds",
    "client-closed": "the client closed the connection before the answer; its work was stopped",
    "job-not-found": "no such job: it never existed, or it finished and expired",
    "job-not-done": "the job has no result: it is still queued or running, or it failed",
    "asset-not-found": "no such asset: it was never uploaded, or it expired (SDF_ASSET_TTL_S); upload it again",
    "store-unavailable": "the shared job or asset store (Redis) does not answer",
    "shutdown": "the server stopped before the work finished",
    "internal-error": "a bug on the server; it has been logged",
}
log = logging.getLogger("service.errors")

# scene errors that are the server's limits, not a fault of the scene itself
LIMIT_KINDS = {"too_deep": "max_depth", "too_many_nodes": "max_nodes", "too_many_triangles": "max_asset_triangles"}


class Problem(Exception):
    """An error answer. ``kind`` names the problem type; extra keys go into the body."""

    def __init__(self, status: int, detail: str, kind: str | None = None, *, title: str | None = None,
                 headers: dict[str, str] | None = None, **extra):
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.kind = kind or _slug(status)
        self.title = title or HTTPStatus(status).phrase
        self.headers = headers or {}
        self.extra = extra

    def body(self, instance: str | None = None) -> dict:
        out = {"type": TYPE_BASE + self.kind, "title": self.title, "status": self.status,
               "detail": self.detail}
        if instance:
            out["instance"] = instance
        out.update(self.extra)
        return out

    def response(self, instance: str | None = None) -> Response:
        data = json.dumps(self.body(instance), allow_nan=False, default=str).encode()
        return Response(data, status_code=self.status, media_type=MEDIA_TYPE, headers=self.headers)


def _slug(status: int) -> str:
    return HTTPStatus(status).phrase.lower().replace(" ", "-").replace("'", "")


def invalid(errors: list[dict], detail: str | None = None) -> Problem:
    """422 with a list of {pointer, message, kind}.

    >>> problem = invalid([{"pointer": "/scene/radius", "message": "must be > 0", "kind": "greater_than"},
    ...                    {"pointer": "/resolution", "message": "must be ≤ 256", "kind": "less_than_equal"}])
    >>> problem.status, problem.detail
    (422, '/scene/radius: must be > 0 (and 1 more problem)')
    >>> body = problem.body("/v1/mesh")
    >>> body["type"], body["instance"], [e["pointer"] for e in body["errors"]]
    ('/problems/validation-error', '/v1/mesh', ['/scene/radius', '/resolution'])
    """
    count = len(errors)
    first = errors[0] if errors else {"pointer": "", "message": "invalid request"}
    detail = detail or (f"{first['pointer'] or '/'}: {first['message']}"
                        + (f" (and {count - 1} more problem{'s' if count > 2 else ''})" if count > 1 else ""))
    return Problem(422, detail, "validation-error", title="The request is not valid", errors=errors)


def over_limit(limit: str, value, detail: str, **extra) -> Problem:
    """413 naming the server limit (its setting) and its value."""
    return Problem(413, detail, "limit-exceeded", title="The request is over a server limit",
                   limit=limit, limit_value=value, setting="SDF_" + limit.upper(), **extra)


def scene_problem(exc: sdf.SceneError, prefix: str = "/scene", limits: dict | None = None) -> Problem:
    """A SceneError as a problem: 413 for the size limits, 422 otherwise, pointers under ``prefix``."""
    errors = [{**e, "pointer": prefix + e["pointer"]} for e in exc.errors]
    kinds = {e.get("kind") for e in errors}
    for kind, limit in LIMIT_KINDS.items():
        if kind in kinds and limits and limit in limits:
            message = next(e["message"] for e in errors if e.get("kind") == kind)
            return over_limit(limit, limits[limit], message, errors=errors)
    return invalid(errors)


def pydantic_errors(errors, prefix: tuple = ()) -> list[dict]:
    """Pydantic's error list as {pointer, message, kind}, pointers into the request body."""
    out = []
    for e in errors:
        loc = [p for p in e.get("loc", ()) if p not in ("body",)]
        message = e.get("msg", "invalid value").removeprefix("Value error, ")
        if e.get("type") == "extra_forbidden":
            message = "unknown key; check its spelling against the schema in /docs"
        elif e.get("type") == "missing":
            message = ("a value is missing here: vectors are [x, y, z]" if loc and isinstance(loc[-1], int)
                       else "this key is required")
        elif e.get("type") != "value_error" and isinstance(e.get("input"), (str, int, float)) and "got" not in message:
            message += f" (got {_short(e['input'])})"  # pydantic says what is allowed; sdf.scene adds the value too
        out.append({"pointer": pointer([*prefix, *loc]), "message": message, "kind": e.get("type", "")})
    return out


# --- handlers ---------------------------------------------------------------------------------


async def _problem(request: Request, exc: Problem) -> Response:
    return exc.response(request.url.path)


async def _http(request: Request, exc: StarletteHTTPException) -> Response:
    detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(exc.status_code).phrase
    if exc.status_code == 404 and detail == "Not Found":
        detail = f"there is no resource at {request.url.path}; see /docs for the endpoints"
    elif exc.status_code == 405:
        allowed = {k.lower(): v for k, v in (exc.headers or {}).items()}.get("allow", "")
        detail = f"{request.method} is not allowed on {request.url.path}" + (
            f"; use {allowed}" if allowed else "")
    return Problem(exc.status_code, detail, headers=dict(exc.headers or {})).response(request.url.path)


async def _validation(request: Request, exc: RequestValidationError) -> Response:
    errors = pydantic_errors(exc.errors())
    return invalid(errors).response(request.url.path)


async def _scene(request: Request, exc: sdf.SceneError) -> Response:
    return scene_problem(exc).response(request.url.path)


async def _unexpected(request: Request, exc: Exception) -> Response:
    log.exception("unexpected error on %s %s", request.method, request.url.path)
    return Problem(500, "an unexpected error happened on the server; it has been logged",
                   "internal-error").response(request.url.path)


def install(app: FastAPI) -> None:
    """Registers the handlers that make every error a problem+json answer."""
    app.add_exception_handler(Problem, _problem)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(sdf.SceneError, _scene)
    app.add_exception_handler(Exception, _unexpected)
