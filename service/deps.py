"""What the routes share: the app's services, the API-key dependency, OpenAPI fragments."""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from service.assets import AssetStore
from service.cache import Cache
from service.jobs import Jobs
from service.observe import Metrics
from service.problems import MEDIA_TYPE, Problem
from service.settings import Settings
from service.workers import Pool

if TYPE_CHECKING:
    from redis.asyncio import Redis

API_KEY_HEADER = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="needed on every /v1 call when the server sets SDF_API_KEY")
# The response headers a browser page may read across origins (CORS ``expose_headers``).
EXPOSED = ("ETag", "X-Mesh-Vertices", "X-Mesh-Triangles", "X-Mesh-Volume", "X-Mesh-Area", "Server-Timing",
           "X-Cache", "X-Request-ID", "Location", "Retry-After", "Content-Disposition")


@dataclass
class Services:
    """Everything a route needs, created in the app's lifespan (``request.app.state.services``).

    ``pool``, ``cache``, ``jobs`` and ``assets`` are None only until the lifespan has started them; ``redis``
    stays None unless ``SDF_REDIS_URL`` is set.
    """

    settings: Settings
    metrics: Metrics
    pool: Pool | None = None
    cache: Cache | None = None
    jobs: Jobs | None = None
    assets: AssetStore | None = None
    redis: Redis | None = None
    examples: dict = field(default_factory=dict)


def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]
"""A route parameter ``svc: ServicesDep`` is the app's services (adds nothing to the OpenAPI)."""


async def require_api_key(svc: ServicesDep, key: str | None = Security(API_KEY_HEADER)) -> None:
    expected = svc.settings.api_key
    if expected is None:
        return
    if key is None or not secrets.compare_digest(key.encode(), expected.encode()):
        said = "is missing" if key is None else "is wrong"
        raise Problem(401, f"the X-API-Key header {said}: this server needs an API key on /v1 calls",
                      "unauthorized", headers={"WWW-Authenticate": 'APIKey header="X-API-Key"'})


def _problem(description: str) -> dict:
    return {"description": description,
            "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemBody"}}}}


ERRORS = {
    400: _problem("malformed JSON, or a body nested too deeply to parse"),
    401: _problem("X-API-Key missing or wrong (only when the server sets SDF_API_KEY)"),
    413: _problem("over a server limit: the body names the limit, its value and its setting"),
    415: _problem("the body is not JSON"),
    422: _problem("invalid request: `errors` lists each problem with a JSON Pointer"),
    503: _problem("saturated: every worker busy and the queue full (see Retry-After)"),
    504: _problem("the work ran past the time limit and was stopped"),
}


def errors(*codes: int) -> dict:
    return {code: ERRORS[code] for code in codes}


def request_body(model: type, examples: dict | None = None) -> dict:
    """``openapi_extra`` documenting a JSON body that the route reads itself (see service.body)."""
    content = {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
    if examples:
        content["examples"] = examples
    return {"requestBody": {"required": True, "content": {"application/json": content}}}
