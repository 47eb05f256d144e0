"""Load benchmark of the service on loopback (a script, not a test; pytest does not collect it).

Starts ``python -m service`` on a free 127.0.0.1 port, then measures requests/s and latency
percentiles with wrk (Debian ``wrk``) for:

- ``healthz``: the floor of the HTTP stack;
- ``mesh-hit``: the same small mesh again and again (served from the cache);
- ``mesh-miss``: a different small mesh every request (every one meshed by a worker);
- ``edit-128``: the playground's loop, a small smooth union edited and meshed again at 128³.

It ends with the service's speed targets (issue 17: 2 workers, 4 clients) met or missed.

Without wrk it falls back to a bounded asyncio+httpx loader. Every run is bounded in time and
stops the server by its PID.

    python tests/service/bench_load.py --duration 10 --connections 4 --resolution 32
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from svc_helpers import run_server  # noqa: E402

LUA_HIT = """
wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
wrk.body = '{"scene": {"type": "sphere", "radius": 1}, "resolution": %(resolution)d}'
"""
LUA_MISS = """
counter = 0
request = function()
  counter = counter + 1
  local body = string.format('{"scene": {"type": "sphere", "radius": %%.9f}, "resolution": %(resolution)d}',
                             1 + counter * 1e-7)
  return wrk.format("POST", "/v1/mesh", {["Content-Type"] = "application/json"}, body)
end
"""
# The playground's loop: a small scene edited (a radius each time) and meshed again at 128³
LUA_EDIT = """
counter = 0
request = function()
  counter = counter + 1
  local body = string.format('{"scene": {"type": "union", "smooth": 0.1, "children": [{"type": "sphere", '
    .. '"radius": %.9f}, {"type": "box", "size": [1.2, 0.4, 0.4], "center": [0.5, 0, 0]}]}, '
    .. '"resolution": 128}', 0.8 + counter * 1e-7)
  return wrk.format("POST", "/v1/mesh", {["Content-Type"] = "application/json"}, body)
end
"""
UNITS = {"us": 1e-3, "ms": 1.0, "s": 1000.0, "m": 60000.0}


def _ms(text: str) -> float:
    number, unit = re.fullmatch(r"([\d.]+)(us|ms|s|m)", text).groups()
    return float(number) * UNITS[unit]


def run_wrk(url: str, lua: str | None, duration: int, connections: int, threads: int) -> dict:
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as script:
        script.write(lua or "")
    command = ["wrk", "-t", str(threads), "-c", str(connections), "-d", f"{duration}s", "--latency",
               "--timeout", "30s", "-s", script.name, url]
    out = subprocess.run(command, capture_output=True, text=True, timeout=duration + 60).stdout
    os.unlink(script.name)
    result = {"requests_per_s": float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1)),
              "requests": int(re.search(r"(\d+) requests in", out).group(1))}
    for pct in ("50", "90", "99"):
        match = re.search(rf"^\s+{pct}(?:\.000)?%\s+(\S+)", out, re.M)
        result[f"p{pct}_ms"] = _ms(match.group(1)) if match else None
    bad = re.search(r"Non-2xx or 3xx responses: (\d+)", out)
    result["non_2xx"] = int(bad.group(1)) if bad else 0
    errors = re.search(r"Socket errors: (.*)", out)
    result["socket_errors"] = errors.group(1) if errors else ""
    return result


async def _python_load(url: str, body_for, duration: int, connections: int) -> dict:
    import httpx

    latencies, statuses, end = [], [], time.monotonic() + duration

    async def user(n: int):
        async with httpx.AsyncClient(timeout=30) as http:
            i = 0
            while time.monotonic() < end:
                i += 1
                body = body_for(n * 1_000_000 + i)
                start = time.perf_counter()
                r = await (http.post(url, json=body) if body is not None else http.get(url))
                latencies.append((time.perf_counter() - start) * 1000)
                statuses.append(r.status_code)

    start = time.monotonic()
    await asyncio.gather(*(user(n) for n in range(connections)))
    elapsed = time.monotonic() - start
    q = statistics.quantiles(latencies, n=100) if len(latencies) > 1 else [0] * 99
    return {"requests_per_s": len(latencies) / elapsed, "requests": len(latencies), "p50_ms": q[49],
            "p90_ms": q[89], "p99_ms": q[98], "non_2xx": sum(1 for s in statuses if s >= 400),
            "socket_errors": ""}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=int, default=10, help="seconds per scenario (default 10)")
    parser.add_argument("--connections", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="wrk threads (default 1)")
    parser.add_argument("--resolution", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2, help="SDF_WORKERS of the server")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    use_wrk = shutil.which("wrk") is not None
    env = {"SDF_WORKERS": str(args.workers), "SDF_QUEUE": "64", "SDF_MAX_RESOLUTION": "256"}
    results = {}
    with run_server(env) as (base, _):
        for name, path, lua, body_for in (
                ("healthz", "/healthz", None, lambda i: None),
                ("mesh-hit", "/v1/mesh", LUA_HIT % vars(args),
                 lambda i: {"scene": {"type": "sphere", "radius": 1}, "resolution": args.resolution}),
                ("mesh-miss", "/v1/mesh", LUA_MISS % vars(args),
                 lambda i: {"scene": {"type": "sphere", "radius": 1 + i * 1e-7}, "resolution": args.resolution}),
                ("edit-128", "/v1/mesh", LUA_EDIT, lambda i: {"scene": {
                    "type": "union", "smooth": 0.1, "children": [
                        {"type": "sphere", "radius": 0.8 + i * 1e-7},
                        {"type": "box", "size": [1.2, 0.4, 0.4], "center": [0.5, 0, 0]}]}, "resolution": 128})):
            if use_wrk:
                results[name] = run_wrk(base + path, lua, args.duration, args.connections, args.threads)
            else:
                results[name] = asyncio.run(_python_load(base + path, body_for, args.duration, args.connections))
    tool = "wrk" if use_wrk else "python-httpx"
    if args.json:
        print(json.dumps({"tool": tool, "args": vars(args), "results": results}, indent=2))
    else:
        print(f"tool={tool} duration={args.duration}s connections={args.connections} "
              f"resolution={args.resolution} workers={args.workers}")
        for name, r in results.items():
            print(f"{name:10s} {r['requests_per_s']:9.1f} req/s  p50 {r['p50_ms']:8.2f} ms  "
                  f"p90 {r['p90_ms']:8.2f} ms  p99 {r['p99_ms']:8.2f} ms  non-2xx {r['non_2xx']}  "
                  f"{r['socket_errors']}")
        print(targets(results))
    return 0


def targets(results: dict) -> str:
    """The service's speed targets (issue 17), against these results."""
    health, hit = results["healthz"]["p99_ms"], results["mesh-hit"]["p99_ms"]
    rows = [("cache hit p99 within 2 x /healthz p99 + 2 ms", hit, 2 * health + 2),
            ("small uncached mesh p99 <= 50 ms", results["mesh-miss"]["p99_ms"], 50.0),
            ("edit of a small scene at 128^3 p50 <= 80 ms", results["edit-128"]["p50_ms"], 80.0)]
    return "\n".join(f"{'met ' if value <= bound else 'MISS'} {name}: {value:.2f} ms (bound {bound:.2f} ms)"
                     for name, value, bound in rows)


if __name__ == "__main__":
    sys.exit(main())
