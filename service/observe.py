"""Observability: Prometheus metrics (one registry per app), JSON logs, and the access middleware.

Every request gets an ``X-Request-ID`` (the client's, if it sent a sane one), one JSON access-log
line, and its count and latency by route template (``/v1/jobs/{job_id}``, never the raw path, so
the label set stays small).
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from datetime import datetime, timezone
from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, disable_created_metrics

if TYPE_CHECKING:
    from service.cache import Cache
    from service.jobs import Jobs
    from service.workers import Pool

access_log = logging.getLogger("service.access")
_REQUEST_ID = re.compile(r"[A-Za-z0-9._-]{1,64}")
LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120)


class Metrics:
    """The service's metrics, registered on their own registry (so apps in tests don't collide)."""

    def __init__(self):
        disable_created_metrics()  # no *_created series: they double the output and nobody graphs them
        r = self.registry = CollectorRegistry()
        self.requests = Counter("sdf_http_requests", "HTTP requests by route and status",
                                ["method", "route", "status"], registry=r)
        self.latency = Histogram("sdf_http_request_duration_seconds", "HTTP request latency",
                                 ["method", "route"], buckets=LATENCY_BUCKETS, registry=r)
        self.in_flight = Gauge("sdf_http_requests_in_flight", "HTTP requests being answered", registry=r)
        self.stage = Histogram("sdf_stage_duration_seconds", "time spent per stage of mesh work",
                               ["stage"], buckets=LATENCY_BUCKETS, registry=r)
        self.cache = Counter("sdf_cache_lookups", "result cache lookups", ["result"], registry=r)
        self.rejected = Counter("sdf_rejected", "requests refused for capacity or time",
                                ["reason"], registry=r)
        self.restarts = Counter("sdf_worker_restarts", "worker processes replaced", ["reason"], registry=r)
        self.jobs = Counter("sdf_jobs", "jobs finished, by outcome", ["status"], registry=r)
        self.queue_depth = Gauge("sdf_queue_depth", "requests waiting for a worker", registry=r)
        self.workers_busy = Gauge("sdf_workers_busy", "worker processes doing work", registry=r)
        self.workers = Gauge("sdf_workers", "worker processes alive", registry=r)
        self.cache_bytes = Gauge("sdf_cache_bytes", "bytes held by the in-process cache", registry=r)
        self.jobs_active = Gauge("sdf_jobs_active", "jobs queued or running here", registry=r)

    def bind(self, pool: Pool, cache: Cache, jobs: Jobs) -> None:
        """Gauges that read the live state when scraped."""
        self.queue_depth.set_function(lambda: pool.queued)
        self.workers_busy.set_function(lambda: pool.busy)
        self.workers.set_function(lambda: pool.alive)
        self.cache_bytes.set_function(lambda: cache.used)
        self.jobs_active.set_function(lambda: jobs.active)


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, and any ``fields``."""

    def format(self, record: logging.LogRecord) -> str:
        out = {"ts": datetime.fromtimestamp(record.created, timezone.utc).isoformat(timespec="milliseconds"),
               "level": record.levelname.lower(), "logger": record.name, "message": record.getMessage()}
        out.update(getattr(record, "fields", {}))
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def log_config(level: str = "info") -> dict:
    """A logging dictConfig: JSON lines on stderr for the service and uvicorn."""
    level = level.upper()
    handler = {"class": "logging.StreamHandler", "formatter": "json", "stream": "ext://sys.stderr"}
    return {
        "version": 1, "disable_existing_loggers": False,
        "formatters": {"json": {"()": JsonFormatter}},
        "handlers": {"default": handler},
        "loggers": {name: {"handlers": ["default"], "level": level, "propagate": False}
                    for name in ("service", "uvicorn", "uvicorn.error")},
    }


def _route_of(scope) -> str:
    route = scope.get("route")
    return getattr(route, "path", None) or "unmatched"


class ObserveMiddleware:
    """Pure ASGI: request id, timing, metrics and the access log, around everything else."""

    def __init__(self, app, metrics: Metrics):
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        scope.setdefault("state", {})["started"] = start
        given = dict(scope["headers"]).get(b"x-request-id", b"").decode("latin-1")
        request_id = given if _REQUEST_ID.fullmatch(given) else uuid.uuid4().hex[:16]
        scope["state"]["request_id"] = request_id
        seen = {"status": 500, "bytes": 0}

        async def send_observed(message):
            if message["type"] == "http.response.start":
                seen["status"] = message["status"]
                message["headers"] = [*message.get("headers", []),
                                      (b"x-request-id", request_id.encode())]
            elif message["type"] == "http.response.body":
                seen["bytes"] += len(message.get("body", b""))
            await send(message)

        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, send_observed)
        finally:
            self.metrics.in_flight.dec()
            self._record(scope, start, seen, request_id)

    def _record(self, scope, start, seen, request_id) -> None:
        elapsed = time.perf_counter() - start
        route, method, status = _route_of(scope), scope["method"], seen["status"]
        self.metrics.requests.labels(method, route, str(status)).inc()
        self.metrics.latency.labels(method, route).observe(elapsed)
        client = scope.get("client")
        access_log.info("request", extra={"fields": {
            "event": "access", "request_id": request_id, "method": method, "path": scope["path"],
            "route": route, "status": status, "bytes": seen["bytes"],
            "duration_ms": round(elapsed * 1000, 3), "client": client[0] if client else None,
            "user_agent": dict(scope["headers"]).get(b"user-agent", b"").decode("latin-1")[:200]}})
