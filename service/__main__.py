"""``python -m service``: start the server, or write the OpenAPI document.

    python -m service --host 127.0.0.1 --port 8000
    python -m service --write-openapi            # regenerates openapi/openapi.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service", description="the sdf REST service")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    parser.add_argument("--log-level", default=None, help="debug, info, warning… (default SDF_LOG_LEVEL)")
    parser.add_argument("--write-openapi", nargs="?", const="", metavar="PATH",
                        help="write the OpenAPI document (default openapi/openapi.json) and exit")
    args = parser.parse_args(argv)

    if args.write_openapi is not None:
        from service import openapi
        from service.app import create_app
        from service.settings import Settings

        path = openapi.write(create_app(Settings()), Path(args.write_openapi) if args.write_openapi
                             else openapi.SPEC_PATH)
        print(f"wrote {path}")
        return 0

    import uvicorn

    from sdf.allocator import keep_freed_memory
    from service.observe import log_config
    from service.settings import get_settings

    keep_freed_memory()  # the mesh workers inherit it
    settings = get_settings()
    level = args.log_level or settings.log_level
    # SDF_MAX_CONNECTIONS: uvicorn answers 503 past that many open connections and tasks; idle
    # keep-alive connections go after 5 s (a slow body is the app's: SDF_BODY_TIMEOUT_S, 408)
    uvicorn.run("service.app:create_app", factory=True, host=args.host, port=args.port,
                access_log=False, log_config=log_config(level), log_level=level.lower(),
                timeout_graceful_shutdown=5, limit_concurrency=settings.max_connections,
                timeout_keep_alive=5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
