"""docker-compose's load balancer, without containers: ``nginx -t`` on its config, and real nginx
(Debian ``nginx-light``) in front of two service replicas sharing one redis-server."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import httpx
import pytest

from svc_helpers import local_nginx_conf, poll_job, run_nginx, run_server

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


@pytest.fixture(scope="module")
def nginx():
    binary = shutil.which("nginx") or ("/usr/sbin/nginx" if os.path.exists("/usr/sbin/nginx") else None)
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("nginx is not installed, and CI is set: install the Debian package nginx-light")
        pytest.skip("nginx is not installed (apt-get install -y nginx-light)")
    return binary


def test_nginx_accepts_the_load_balancer_config(nginx, tmp_path):
    conf = local_nginx_conf(tmp_path, ["127.0.0.1:8000"], 8080)
    result = subprocess.run([nginx, "-t", "-c", str(conf), "-p", str(tmp_path)], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 0 and "test is successful" in result.stderr, result.stderr


def misses(base: str) -> float:
    text = httpx.get(base + "/metrics", timeout=10).text
    found = re.search(r'^sdf_cache_lookups_total\{result="miss"\} (\S+)$', text, re.M)
    return float(found.group(1)) if found else 0.0


def test_nginx_spreads_requests_over_replicas_that_share_redis(nginx, redis_url):
    env = {"SDF_REDIS_URL": redis_url}
    with run_server(env) as (a, _), run_server(env) as (b, _):
        upstreams = [a.removeprefix("http://"), b.removeprefix("http://")]
        with run_nginx(nginx, upstreams) as lb:
            bodies = [{"scene": {**TORUS, "minor_radius": 0.2 + i / 100}, "resolution": 24, "format": "stl"}
                      for i in range(6)]
            first = [httpx.post(lb + "/v1/mesh", json=body, headers={"X-Request-ID": f"lb-{i}"}, timeout=30)
                     for i, body in enumerate(bodies)]
            assert all(r.status_code == 200 and r.headers["x-cache"] == "miss" for r in first)
            assert first[0].headers["x-request-id"] == "lb-0"  # nginx passes the client's id on
            assert misses(a) >= 1 and misses(b) >= 1, "nginx sent every request to one replica"
            assert misses(a) + misses(b) == len(bodies)
            again = [httpx.post(lb + "/v1/mesh", json=body, timeout=30) for body in bodies]
            assert all(r.headers["x-cache"] == "hit" for r in again)
            assert [r.content for r in again] == [r.content for r in first]
            location = httpx.post(lb + "/v1/jobs", json={"scene": TORUS, "resolution": 40},
                                  timeout=30).headers["location"]
            job = poll_job(lb, location)
            assert job["status"] == "done", job
            assert httpx.get(lb + job["result"], timeout=30).status_code == 200
