"""gzip for text answers (SPEC §6.5): the mesh routes' obj, off and gltf files, and static files.

No middleware: the routes that send big text compress their own answer (``gzipped``), and the
static files are compressed once per file and kept (``GzipStaticFiles``), so a request that
sends no text costs nothing. Every compressible answer says ``Vary: Accept-Encoding``, and a
gzip answer has its own ETag (``"<tag>-gzip"``, RFC 9110 §8.8.3: one per representation).
"""

from __future__ import annotations

import asyncio
import gzip
import os
from functools import lru_cache

from starlette.datastructures import Headers
from starlette.responses import FileResponse, Response
from starlette.staticfiles import StaticFiles

from service.headers import add_vary, matches

# zlib level 1, as nginx's gzip_comp_level defaults to: a 15 MB OBJ (S2 at 128³) becomes 4.6x
# smaller in 97 ms, where level 6 makes it 6.0x in 530 ms, 2.5x the export itself (measured here)
LEVEL = 1
MIN_BYTES = 1024  # below a packet or so, gzip's header and the client's inflating cost more than they save
THREAD_BYTES = 64 * 1024  # past this (~2 ms of zlib) the compressing moves off the event loop
TEXT_TYPES = frozenset({"model/obj", "model/x-off", "model/gltf+json", "application/json",
                        "application/problem+json", "application/javascript", "text/javascript",
                        "text/css", "text/html", "text/plain", "image/svg+xml"})


def accepts_gzip(accept_encoding: str | None) -> bool:
    """Whether ``Accept-Encoding`` allows gzip (``gzip`` or ``*`` with a q above 0, RFC 9110 §12.5.3).

    >>> accepts_gzip("gzip, deflate, br"), accepts_gzip("br;q=1, gzip;q=0"), accepts_gzip("*"), accepts_gzip(None)
    (True, False, True, False)
    >>> accepts_gzip("identity, *;q=0"), accepts_gzip("GZIP;q=0.5")
    (False, True)
    """
    if not accept_encoding:
        return False
    weights = {}
    for item in accept_encoding.lower().split(","):
        name, _, params = item.strip().partition(";")
        q = 1.0
        for param in params.split(";"):
            key, _, value = param.strip().partition("=")
            if key == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        weights[name.strip()] = q
    return weights.get("gzip", weights.get("*", 0.0)) > 0


def compressible(media_type: str | None) -> bool:
    return (media_type or "").split(";")[0].strip().lower() in TEXT_TYPES


def representation_etag(etag: str, gzip_encoded: bool) -> str:
    """``"abc"`` → ``"abc-gzip"`` for the gzip representation (weak tags keep their ``W/``)."""
    return etag[:-1] + '-gzip"' if gzip_encoded and etag.endswith('"') else etag


def will_gzip(accept_encoding: str | None, media_type: str | None) -> bool:
    """Whether an answer of ``media_type`` goes out gzip-encoded to this request."""
    return compressible(media_type) and accepts_gzip(accept_encoding)


async def gzipped(accept_encoding: str | None, response: Response, level: int = LEVEL) -> Response:
    """``response`` (a complete body) gzip-encoded when it is text and the client accepts gzip;
    a big body is compressed on a thread (a 2 MB OBJ takes ~50 ms: the event loop never waits).

    >>> import asyncio
    >>> obj = Response(b"v 0 0 0\\n" * 500, media_type="model/obj", headers={"ETag": '"k"'})
    >>> r = asyncio.run(gzipped("gzip", obj))
    >>> r.headers["content-encoding"], r.headers["etag"], r.headers["vary"], len(r.body) < 100
    ('gzip', '"k-gzip"', 'Accept-Encoding', True)
    >>> asyncio.run(gzipped(None, Response(b"x" * 5000, media_type="model/obj"))).headers["vary"]
    'Accept-Encoding'
    """
    if not compressible(response.media_type or response.headers.get("content-type")):
        return response
    add_vary(response.headers, "Accept-Encoding")
    if (not accepts_gzip(accept_encoding) or len(response.body) < MIN_BYTES
            or "content-encoding" in response.headers):
        return response
    if len(response.body) > THREAD_BYTES:
        response.body = await asyncio.to_thread(gzip.compress, response.body, level, mtime=0)
    else:
        response.body = gzip.compress(response.body, level, mtime=0)
    response.headers["content-length"] = str(len(response.body))
    response.headers["content-encoding"] = "gzip"
    if "etag" in response.headers:
        response.headers["etag"] = representation_etag(response.headers["etag"], True)
    return response


@lru_cache(maxsize=256)
def _gzip_file(path: str, mtime_ns: int, size: int) -> bytes:  # keyed by mtime and size: edits show
    with open(path, "rb") as f:
        return gzip.compress(f.read(), 9, mtime=0)  # once per file: the best level is worth it


class GzipStaticFiles(StaticFiles):
    """Starlette's StaticFiles, with text files sent gzip-encoded (compressed once, kept) to
    clients that accept it; a conditional request for the gzip ETag is answered 304."""

    async def get_response(self, path: str, scope) -> Response:
        response = await super().get_response(path, scope)
        if not isinstance(response, FileResponse) or not compressible(response.media_type):
            return response
        add_vary(response.headers, "Accept-Encoding")
        request_headers = Headers(scope=scope)
        stat = os.stat(response.path)
        if not accepts_gzip(request_headers.get("accept-encoding")) or stat.st_size < MIN_BYTES:
            return response
        headers = {k: v for k, v in response.headers.items() if k not in ("content-length", "etag")}
        etag = representation_etag(response.headers.get("etag", ""), True)
        if etag and matches(request_headers.get("if-none-match"), etag):
            return Response(status_code=304, headers={"etag": etag, "vary": headers["vary"]})
        body = await asyncio.to_thread(_gzip_file, response.path, stat.st_mtime_ns, stat.st_size)
        headers.update({"content-encoding": "gzip", "etag": etag})
        return Response(body, status_code=response.status_code, headers=headers, media_type=response.media_type)
