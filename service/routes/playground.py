"""``GET /``: the web playground (``service/static/playground``), and the one JSON it starts from.

The page loads only what this server serves: three.js is vendored in ``service/static/three``
and found through the page's import map. Its Content-Security-Policy says so to the browser
(everything from 'self'; the inline import map is allowed by its hash), so a page edited to
reach elsewhere fails loudly instead of quietly depending on the network.
"""

from __future__ import annotations

import base64
import hashlib
import re
import typing
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, JSONResponse

import sdf
from service.assets import media_formats
from service.catalogue import example_files
from service.deps import ServicesDep
from service.encoding import gzipped
from service.models import MeshRequest

router = APIRouter(include_in_schema=False)
PAGE = Path(__file__).resolve().parent.parent / "static" / "playground" / "index.html"
DEFAULT_EXAMPLE = "snowman"
START_RESOLUTION = 64  # the page's first resolution: quick on a small server
_INLINE = re.compile(r"<script type=\"importmap\">(.*?)</script>", re.S)


@lru_cache(maxsize=1)
def page() -> tuple[str, str]:
    """The page and its Content-Security-Policy (read once)."""
    html = PAGE.read_text()
    hashes = " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(m.encode()).digest()).decode()}'"
                      for m in _INLINE.findall(html))
    policy = ("default-src 'self'; "
              f"script-src 'self' 'wasm-unsafe-eval' {hashes}; style-src 'self'; img-src 'self' data: blob:; "
              "connect-src 'self'; "  # wasm: three.js's MeshoptDecoder compiles its WebAssembly decoder
              "worker-src 'self' blob:; object-src 'none'; base-uri 'self'; form-action 'self'; "
              "frame-ancestors 'self'")
    return html, policy


@router.get("/")
async def playground():
    html, policy = page()
    return HTMLResponse(html, headers={"Content-Security-Policy": policy, "Cache-Control": "no-cache",
                                       "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer"})


@lru_cache(maxsize=1)
def mesh_choices() -> dict:
    """Every /v1/mesh option with a fixed set of values (but the format): its values and default.

    >>> mesh_choices()["compression"]
    {'choices': ['none', 'quantize', 'meshopt', 'draco'], 'default': 'none'}
    """
    out = {}
    for name, field in MeshRequest.model_fields.items():
        choices = typing.get_args(field.annotation)
        if name != "format" and choices and all(isinstance(c, str) for c in choices):
            out[name] = {"choices": list(choices), "default": field.default}
    return out


@router.get("/playground/config.json")
async def config(request: Request, svc: ServicesDep):
    """What the page needs to know about this server, and the gallery (openapi/examples/)."""
    settings = svc.settings
    files = example_files()
    examples = [{"name": stem, "summary": data.get("summary") or stem.replace("_", " "),
                 "description": data.get("description", ""),
                 "request": {k: v for k, v in data.items() if k not in ("summary", "description", "format")}}
                for stem, data in files.items()]
    return await gzipped(request.headers.get("accept-encoding"), JSONResponse({  # ~140 kB: gzip on request
        "max_resolution": settings.max_resolution,
        "start_resolution": min(START_RESOLUTION, settings.max_resolution),
        "job_resolution": settings.playground_job_resolution,
        "api_key_required": settings.api_key is not None,
        "formats": list(sdf.EXPORTERS),
        "mesh_options": mesh_choices(),  # the page's selects: booleans, compression (extractor, …)
        "asset_media_types": media_formats(),  # what a mesh file may be uploaded as (POST /v1/assets)
        "max_asset_bytes": settings.max_asset_bytes,
        "default_example": DEFAULT_EXAMPLE if DEFAULT_EXAMPLE in files else next(iter(files), None),
        "examples": examples,
    }, headers={"Cache-Control": "no-cache"}))
