"""What the routes share: the app's services, the API-key dependency, OpenAPI fragments."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Request, Response

from service.assets import AssetStore
from service.cache import Cache
from service.clients import gate
from service.headers import add_vary
from service.jobs import Jobs
from service.observe import Metrics
from service.plans import PlanMemo
from service.problems import MEDIA_TYPE
from service.settings import Settings
from service.workers import Pool

if TYPE_CHECKING:
    from redis.asyncio import Redis

# The key's security scheme, declared in the OpenAPI document by ``service.openapi`` (not through a
# ``Security`` dependency: FastAPI works out each dependency's cache key anew on every request)
API_KEY_HEADER = "X-API-Key"
API_KEY_SCHEME = {"APIKeyHeader": {"type": "apiKey",
                                   "description": "needed on every /v1 call when the server sets SDF_API_KEY",
                                   "in": "header", "name": API_KEY_HEADER}}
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
    plans: PlanMemo | None = None  # mesh plans by the bytes of their bodies (service.plans)
    examples: dict = field(default_factory=dict)


async def get_services(request: Request) -> Services:
    """The app's services. ``async`` on purpose: FastAPI runs a plain ``def`` dependency on a thread,
    a hop to the thread pool and back on every request that costs more than the lookup."""
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]
"""A route parameter ``svc: ServicesDep`` is the app's services (adds nothing to the OpenAPI)."""


async def require_api_key(request: Request) -> None:
    """Checks the key (when the server has any: 401, or 429 after repeated wrong ones) and records
    the caller (its key, else its address) for fair sharing and disconnect watching
    (``service.clients``). The services are read from the app and the key from the headers, not
    through sub-dependencies: FastAPI works out each dependency's cache key anew on every request."""
    gate(request, request.app.state.services.settings).admit(request, request.headers.get(API_KEY_HEADER))


def problem(description: str) -> dict:
    """An OpenAPI response whose body is a problem (``application/problem+json``)."""
    return {"description": description,
            "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemBody"}}}}


ERRORS = {
    400: problem("malformed JSON, or a body nested too deeply to parse"),
    401: problem("X-API-Key missing or wrong (only when the server sets SDF_API_KEY)"),
    413: problem("over a server limit: the body names the limit, its value and its setting"),
    415: problem("the body is not JSON"),
    422: problem("invalid request: `errors` lists each problem with a JSON Pointer"),
    503: problem("saturated: every worker busy and the queue full (see Retry-After)"),
    504: problem("the work ran past the time limit and was stopped"),
}
# What any operation may answer besides its own statuses (a problem, as every error is).
DEFAULT_ERROR = problem("any other error, as a problem: e.g. 405, 408 (body too slow), 429, 500")


def errors(*codes: int) -> dict:
    return {code: ERRORS[code] for code in codes}


BINARY = "application/octet-stream"
_BYTES = {"schema": {"type": "string", "format": "binary"}}


def binary_content(*media_types: str) -> dict:
    """The ``content`` of a file answer: ``application/octet-stream`` first, then the file's own media
    types, each a binary string. A generated client takes the first media type it knows:
    openapi-python-client reads ``application/octet-stream`` as bytes (and a ``+json`` type as JSON), so
    it comes first. The server answers it when asked for it (``Accept: application/octet-stream``,
    see ``negotiate``), else the file's own type."""
    return {media: dict(_BYTES) for media in dict.fromkeys((BINARY, *media_types))}


def _accepted(accept: str) -> set[str]:
    """The media ranges an ``Accept`` header accepts (q > 0), lower case."""
    out = set()
    for part in accept.split(","):
        media, *params = (p.strip() for p in part.split(";"))
        q = next((p.split("=", 1)[1] for p in params if p.lower().startswith("q=")), "1")
        try:
            if float(q) > 0 and media:
                out.add(media.lower())
        except ValueError:
            continue
    return out


def negotiate(request: Request, response: Response) -> Response:
    """``response`` (a file) as ``application/octet-stream`` when the request's ``Accept`` asks for that
    and not for the file's own media type; ``Vary: Accept`` either way.

    >>> from starlette.requests import Request
    >>> def ask(accept):
    ...     request = Request({"type": "http", "headers": [(b"accept", accept.encode())]})
    ...     return negotiate(request, Response(b"x", media_type="model/stl")).headers["content-type"]
    >>> ask("application/octet-stream"), ask("model/stl, application/octet-stream"), ask("*/*")
    ('application/octet-stream', 'model/stl', 'model/stl')
    """
    own = (response.media_type or "").lower()
    accepted = _accepted(request.headers.get("accept", ""))
    if BINARY in accepted and own not in accepted and own.split("/")[0] + "/*" not in accepted:
        response.headers["content-type"] = BINARY
        response.media_type = BINARY
    add_vary(response.headers, "Accept")
    return response


def request_body(model: type, examples: dict | None = None) -> dict:
    """``openapi_extra`` documenting a JSON body that the route reads itself (see service.body)."""
    content = {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
    if examples:
        content["examples"] = examples
    return {"requestBody": {"required": True, "content": {"application/json": content}}}
