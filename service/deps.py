"""What the routes share: the app's services, the API-key dependency, OpenAPI fragments."""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field

from fastapi import Request, Security
from fastapi.security import APIKeyHeader

from service.problems import MEDIA_TYPE, Problem
from service.settings import Settings

API_KEY_HEADER = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="needed on every /v1 call when the server sets SDF_API_KEY")


@dataclass
class Services:
    """Everything a route needs, created in the app's lifespan (``request.app.state.services``)."""

    settings: Settings
    metrics: object
    pool: object = None
    cache: object = None
    jobs: object = None
    redis: object = None
    examples: dict = field(default_factory=dict)


def services(request: Request) -> Services:
    return request.app.state.services


async def require_api_key(request: Request, key: str | None = Security(API_KEY_HEADER)) -> None:
    expected = services(request).settings.api_key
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
