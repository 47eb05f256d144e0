"""Reading a JSON request body: size checked while streaming, parse errors as 400, NaN as 422.

``read_model(request, Model, limit)`` is what every POST route calls. Large bodies are parsed on
a worker thread so that the event loop keeps answering ``/healthz``.
"""

from __future__ import annotations

import asyncio
import json
import threading
from contextvars import ContextVar
from typing import TypeVar

from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect, Request

from sdf.errors import pointer
from service.problems import Problem, invalid, over_limit, pydantic_errors
from service.settings import get_settings

M = TypeVar("M", bound=BaseModel)
INLINE_BYTES = 64 * 1024  # parse smaller bodies on the loop: a thread hop costs more than they do
# The size of the body being served (set by read_model): later steps run small ones on the loop too.
BODY_BYTES: ContextVar[int | None] = ContextVar("body_bytes", default=None)
_NON_FINITE = "NaN, Infinity and -Infinity are not JSON numbers; send a finite number"


async def read_bytes(request: Request, limit: int, setting: str = "max_body_bytes",
                     hint: str = "send a smaller scene or fewer points") -> bytes:
    """The body, refusing with 413 as soon as more than ``limit`` bytes have come (or are announced);
    the problem names ``setting`` (the limit's name) and says what to do (``hint``)."""
    declared = request.headers.get("content-length")
    if declared is not None:
        try:
            size = int(declared)
        except ValueError:
            raise Problem(400, f"Content-Length {declared!r} is not a number") from None
        if size > limit:
            raise _too_large(limit, size, setting, hint)
    chunks, total = [], 0
    timeout_s = _body_timeout(request)
    try:
        async with asyncio.timeout(timeout_s):  # a slow body (one byte every few seconds) holds nothing long
            async for chunk in request.stream():
                total += len(chunk)
                if total > limit:
                    raise _too_large(limit, None, setting, hint)
                chunks.append(chunk)
    except ClientDisconnect:
        raise Problem(400, "the client closed the connection before the body was complete") from None
    except TimeoutError:
        raise Problem(408, f"the request body did not arrive within {timeout_s:g} s (SDF_BODY_TIMEOUT_S; "
                      f"{total} bytes came); send it faster, or send less", "request-timeout",
                      headers={"Connection": "close"}, limit="body_timeout_s", limit_value=timeout_s,
                      setting="SDF_BODY_TIMEOUT_S") from None
    return b"".join(chunks)


async def off_loop(function, *args, size: int | None, inline_bytes: int):
    """``function(*args)`` on a thread, so the event loop keeps answering while it works — or on
    the loop when ``size`` (the bytes it works on) is at most ``inline_bytes``, where the thread hop
    itself is the cost. An unknown size (None) goes to the thread."""
    if size is not None and size <= inline_bytes:
        return function(*args)
    return await run_in_threadpool(function, *args)


def _body_timeout(request: Request) -> float:
    services = getattr(request.app.state, "services", None)
    return (services.settings if services is not None else get_settings()).body_timeout_s


def _too_large(limit: int, size: int | None, setting: str, hint: str) -> Problem:
    said = f" ({size} bytes announced)" if size is not None else ""
    return over_limit(setting, limit, f"the request body is larger than the limit of {limit} "
                      f"bytes{said}; {hint}")


def _check_content_type(request: Request) -> None:
    value = request.headers.get("content-type")
    if value is None:
        return  # curl -d without -H: be lenient, the body must still be JSON
    kind = value.split(";")[0].strip().lower()
    if kind != "application/json" and not kind.endswith("+json"):
        raise Problem(415, f"the body must be JSON (Content-Type: application/json), got {value!r}",
                      "unsupported-media-type")


def parse_json(data: bytes):
    """JSON text → Python data; 400 for malformed or too-deep text, 422 for NaN/Infinity.

    >>> parse_json(b'{"scene": {"type": "sphere", "radius": 1}}')
    {'scene': {'type': 'sphere', 'radius': 1}}
    >>> try:
    ...     parse_json(b'{"r": NaN, "c": [0, Infinity]}')
    ... except Problem as exc:
    ...     print(exc.status, exc.kind, [e["pointer"] for e in exc.extra["errors"]])
    422 validation-error ['/c/1', '/r']
    >>> try:
    ...     parse_json(b'{"r": ')
    ... except Problem as exc:
    ...     print(exc.status, exc.kind, exc.detail)
    400 malformed-json the body is not valid JSON: Expecting value at line 1 column 7
    """
    if not data.strip():
        raise Problem(400, "the request body is empty; send a JSON object", "malformed-json")
    seen_constants = []

    def constant(name):
        seen_constants.append(name)
        return float("nan")

    try:
        value = json.loads(data, parse_constant=constant)
    except RecursionError:
        raise Problem(400, "the JSON is nested too deeply to parse; scenes are limited by SDF_MAX_DEPTH",
                      "malformed-json") from None
    except json.JSONDecodeError as exc:
        raise Problem(400, f"the body is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
                      "malformed-json") from None
    except ValueError as exc:  # bad UTF-8, or an integer with thousands of digits
        raise Problem(400, f"the body is not valid JSON: {exc}", "malformed-json") from None
    if seen_constants:
        raise invalid([{"pointer": p, "message": _NON_FINITE, "kind": "non_finite"}
                       for p in non_finite_pointers(value)])
    return value


def non_finite_pointers(value) -> list[str]:
    """Pointers to every NaN or infinite number in parsed JSON (an iterative walk)."""
    found, stack = [], [(value, ())]
    while stack:
        obj, path = stack.pop()
        if isinstance(obj, float) and not (obj - obj == 0):
            found.append(pointer(path))
        elif isinstance(obj, dict):
            stack.extend((v, (*path, k)) for k, v in obj.items())
        elif isinstance(obj, list):
            stack.extend((v, (*path, i)) for i, v in enumerate(obj))
    return sorted(found) or [""]


def to_model(data, model: type[M]) -> M:
    """Parsed JSON → the envelope model, or 422 with a pointer per problem."""
    if not isinstance(data, dict):
        raise invalid([{"pointer": "", "message": f"the body must be a JSON object, got "
                        f"{type(data).__name__ if data is not None else 'null'}", "kind": "type_error"}])
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise invalid(pydantic_errors(exc.errors(include_url=False))) from None
    except RecursionError:
        raise Problem(400, "the JSON is nested too deeply", "malformed-json") from None


async def read_model(request: Request, model: type[M], limit: int) -> M:
    """Reads, parses and validates the body of ``request`` as ``model``."""
    return await parse_model(await read_body(request, limit), model)


async def read_body(request: Request, limit: int) -> bytes:
    """The raw JSON body of ``request`` (its media type and size checked)."""
    _check_content_type(request)
    data = await read_bytes(request, limit)
    BODY_BYTES.set(len(data))
    return data


async def parse_model(data: bytes, model: type[M]) -> M:
    """``data`` parsed and validated as ``model`` (a large body on a thread, see ``_parse_large``)."""
    if len(data) <= INLINE_BYTES:
        return to_model(parse_json(data), model)
    return await run_in_threadpool(_parse_large, data, model)


_LARGE = threading.Lock()


def _parse_large(data: bytes, model: type[M]) -> M:
    """On a thread, one large body at a time: json.loads holds the GIL for the whole text (~0.15 s for
    4 MB), so parses side by side would make the event loop wait for several of them in a row."""
    with _LARGE:
        return to_model(parse_json(data), model)
