"""Operations in process: health, readiness, metrics, access logs, CORS, API key, offline docs."""

from __future__ import annotations

import json
import logging
import re
import time

import pytest
from svc_helpers import make_client

from service.observe import JsonFormatter
from service.settings import Settings

SPHERE = {"type": "sphere", "radius": 1}


def test_healthz_and_readyz(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz").json()
    assert ready["status"] == "ready" and ready["workers"] == 1 and ready["cache"] == "memory"


def test_metrics_cover_requests_latency_queue_workers_cache(client):
    client.post("/v1/mesh", json={"scene": SPHERE, "resolution": 10})
    client.post("/v1/mesh", json={"scene": SPHERE, "resolution": 10})
    client.get("/v1/jobs/" + "f" * 32)
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    text = r.text
    for name in ("sdf_http_requests_total", "sdf_http_request_duration_seconds_bucket", "sdf_queue_depth",
                 "sdf_workers_busy", "sdf_workers", "sdf_cache_lookups_total", "sdf_cache_bytes",
                 "sdf_stage_duration_seconds_bucket", "sdf_jobs_active"):
        assert re.search(rf"^{name}[{{ ]", text, re.M), name
    assert 'sdf_http_requests_total{method="POST",route="/v1/mesh",status="200"}' in text
    assert 'route="/v1/jobs/{job_id}"' in text  # templates, not raw paths
    assert 'sdf_cache_lookups_total{result="hit"}' in text
    assert 'stage="mesh"' in text


def test_access_log_is_one_json_line_per_request(client, caplog):
    with caplog.at_level(logging.INFO, logger="service.access"):
        start = time.perf_counter()
        r = client.get("/healthz", headers={"X-Request-ID": "abc-123"})
        elapsed_ms = (time.perf_counter() - start) * 1000
    assert r.headers["x-request-id"] == "abc-123"
    records = [rec for rec in caplog.records if rec.name == "service.access"]
    line = json.loads(JsonFormatter().format(records[-1]))
    assert line["request_id"] == "abc-123" and line["status"] == 200 and line["route"] == "/healthz"
    assert line["method"] == "GET" and line["level"] == "info"
    assert 0 < line["duration_ms"] <= elapsed_ms, (line["duration_ms"], elapsed_ms)  # the request's own time
    bad = client.get("/healthz", headers={"X-Request-ID": "no spaces\nallowed"})
    assert re.fullmatch(r"[0-9a-f]{16}", bad.headers["x-request-id"])


def test_cors_from_settings():
    with make_client(cors_origins=["https://app.example"]) as c:
        pre = c.options("/v1/mesh", headers={"Origin": "https://app.example", "Access-Control-Request-Method":
                                             "POST", "Access-Control-Request-Headers": "content-type,x-api-key"})
        assert pre.status_code == 200
        assert pre.headers["access-control-allow-origin"] == "https://app.example"
        r = c.post("/v1/mesh", json={"scene": SPHERE, "resolution": 8}, headers={"Origin": "https://app.example"})
        exposed = r.headers["access-control-expose-headers"].lower()
        assert {"etag", "x-mesh-vertices", "x-mesh-triangles", "server-timing"} <= set(exposed.split(", "))
        other = c.get("/healthz", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in other.headers


def test_cors_origins_parse_from_the_environment(monkeypatch):
    monkeypatch.setenv("SDF_CORS_ORIGINS", "https://a.example, https://b.example")
    assert Settings().cors_origins == ["https://a.example", "https://b.example"]
    monkeypatch.setenv("SDF_CORS_ORIGINS", '["*"]')
    assert Settings().cors_origins == ["*"]
    monkeypatch.setenv("SDF_API_KEY", "")
    assert Settings().api_key is None


def test_api_key_guards_v1_only():
    with make_client(api_key="s3cret") as c:
        calls = [(lambda h: c.post("/v1/mesh", json={"scene": SPHERE, "resolution": 8}, headers=h), 200),
                 (lambda h: c.get("/v1/nodes", headers=h), 200),
                 (lambda h: c.get("/v1/jobs/" + "0" * 32, headers=h), 404)]  # a job that does not exist
        for call, allowed in calls:
            r = call({})
            assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
            assert "missing" in r.json()["detail"]
            assert call({"X-API-Key": "wrong"}).status_code == 401
            assert call({"X-API-Key": "s3cret"}).status_code == allowed
        assert c.get("/healthz").status_code == 200
        assert c.get("/metrics").status_code == 200
        assert c.get("/docs").status_code == 200


def test_docs_serve_every_asset_locally(client):
    r = client.get("/docs")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    html = r.text
    urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", html) + re.findall(r"url: ?'([^']+)'", html)
    assert urls
    assert not re.search(r"https?://", html), "the docs page must not load anything from the internet"
    for url in urls:
        assert url.startswith("/"), url
        assert client.get(url).status_code == 200, url
    js = client.get("/static/swagger-ui/swagger-ui-bundle.js")
    assert len(js.content) > 500_000 and "javascript" in js.headers["content-type"]
    assert client.get("/static/swagger-ui/LICENSE").status_code == 200


@pytest.mark.parametrize("path", ["/openapi.json"])
def test_openapi_is_served(client, path):
    spec = client.get(path).json()
    assert spec["openapi"].startswith("3.")
    assert "SceneNode" in spec["components"]["schemas"]


def test_every_setting_of_the_contract_is_read_from_the_environment(monkeypatch):
    spec = {"SDF_MAX_RESOLUTION": "77", "SDF_MAX_NODES": "11", "SDF_MAX_DEPTH": "5", "SDF_MAX_POINTS": "9",
            "SDF_MAX_BODY_BYTES": "2048", "SDF_REQUEST_TIMEOUT_S": "1.5", "SDF_WORKERS": "3", "SDF_QUEUE": "0",
            "SDF_CORS_ORIGINS": "https://x.example", "SDF_API_KEY": "k", "SDF_REDIS_URL": "redis://127.0.0.1:1/0",
            "SDF_DASK_SCHEDULER": "tcp://127.0.0.1:8786", "SDF_CACHE_BYTES": "0", "SDF_JOB_TTL_S": "7",
            "SDF_JOB_TIMEOUT_S": "8.0", "SDF_MAX_JOBS": "2", "SDF_CACHE_TTL_S": "9", "SDF_LOG_LEVEL": "debug",
            "SDF_DASK_MIN_RESOLUTION": "300", "SDF_JOB_HEARTBEAT_S": "2.5"}
    for key, value in spec.items():
        monkeypatch.setenv(key, value)
    settings = Settings()
    for key, value in spec.items():
        field = key.removeprefix("SDF_").lower()
        got = getattr(settings, field)
        assert (got == [value]) if isinstance(got, list) else str(got) == value, (key, got)
