"""What every answer carries (SPEC §6.7): ``HEAD`` wherever ``GET`` works, ``X-Content-Type-Options:
nosniff`` on every response, and a Content-Security-Policy on every HTML page that has none of its
own (``/docs``, the playground's static copy), allowing its own inline scripts by their hashes.

A pure ASGI middleware, so it wraps routes, static files, error handlers and 404s alike.
"""

from __future__ import annotations

import base64
import hashlib
import re

_INLINE_SCRIPT = re.compile(rb"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S | re.I)
# Swagger UI styles its widgets from its own script (and shows data: images): nothing from elsewhere
WASM_PAGES = "/static/playground/"  # pages that compile WebAssembly (three.js's MeshoptDecoder)
PAGE_POLICY = ("default-src 'self'; script-src 'self' {wasm}{hashes}; style-src 'self' 'unsafe-inline'; "
               "img-src 'self' data: blob:; connect-src 'self'; worker-src 'self' blob:; object-src 'none'; "
               "base-uri 'self'; form-action 'self'; frame-ancestors 'self'")


def page_policy(html: bytes, wasm: bool = False) -> str:
    """The CSP for a page: everything from 'self', its inline scripts by their sha256, and
    WebAssembly compilation only where ``wasm``.

    >>> page_policy(b"<script>go()</script><script src='/a.js'></script>").split(";")[1]
    " script-src 'self' 'sha256-5KYv+PUboo5h+0+YAtGRPbwv5d/QxzHslP4YGnUaxRw='"
    >>> page_policy(b"<p>", wasm=True).split(";")[1]
    " script-src 'self' 'wasm-unsafe-eval'"
    """
    hashes = " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(m).digest()).decode()}'"
                      for m in _INLINE_SCRIPT.findall(html))
    return (PAGE_POLICY.format(wasm="'wasm-unsafe-eval' " if wasm else "", hashes=hashes)
            .replace(" ;", ";"))


def add_vary(headers, name: str) -> None:
    """Adds ``name`` to the ``Vary`` of ``headers`` (a response's mutable headers) unless it is there.

    >>> from starlette.datastructures import MutableHeaders
    >>> headers = MutableHeaders({"vary": "Accept"})
    >>> add_vary(headers, "Accept-Encoding"); add_vary(headers, "accept"); headers["vary"]
    'Accept, Accept-Encoding'
    """
    vary = headers.get("vary")
    if not vary or name.lower() not in {v.strip().lower() for v in vary.split(",")}:
        headers["vary"] = f"{vary}, {name}" if vary else name


def matches(if_none_match: str | None, etag: str, exists: bool = False) -> bool:
    """RFC 9110 weak comparison of ``If-None-Match`` against our ETag; ``*`` matches only a result
    that ``exists`` (is stored already), never one that would first have to be computed."""
    if not if_none_match:
        return False
    tags = [t.strip() for t in if_none_match.split(",")]
    return any(t.removeprefix("W/") == etag for t in tags) or ("*" in tags and exists)


class HeadersMiddleware:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        head = scope["method"] == "HEAD"
        if head:  # answered as GET (same status and headers, Content-Length included), without the body
            scope = {**scope, "method": "GET"}
        start: dict = {}
        chunks: list[bytes] = []

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                if b"x-content-type-options" not in names:
                    headers.append((b"x-content-type-options", b"nosniff"))
                message = {**message, "headers": headers}
                content_type = dict((k.lower(), v) for k, v in headers).get(b"content-type", b"")
                if content_type.startswith(b"text/html") and b"content-security-policy" not in names:
                    start.update(message)  # hold it: the policy hashes the page's inline scripts
                    return
                return await send(message)
            if message["type"] == "http.response.body":
                if start:
                    chunks.append(message.get("body", b""))
                    if message.get("more_body"):
                        return
                    html = b"".join(chunks)
                    policy = page_policy(html, wasm=scope["path"].startswith(WASM_PAGES))
                    start["headers"].append((b"content-security-policy", policy.encode()))
                    await send(start)
                    message = {**message, "body": html}
                if head:
                    message = {**message, "body": b""}
            await send(message)

        await self.app(scope, receive, send_with_headers)
