"""Helpers for the service tests (imported by conftest and tests; a unique name, not `conftest`)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # the repository root, when pytest is not run as `python -m pytest`
    sys.path.insert(0, str(ROOT))


SPHERE = {"type": "sphere", "radius": 1}
# ~1-2 s of meshing at resolution 160 on this machine: "large" for liveness and timeout tests
HEAVY = {"type": "gyroid", "period": 0.5, "thickness": 0.05}
HEAVY_BOUNDS = {"min": [-1, -1, -1], "max": [1, 1, 1]}
FAST = {"workers": 1, "queue": 4, "max_resolution": 64, "request_timeout_s": 30}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_client(**overrides):
    """A TestClient (use it as a context manager: the lifespan starts the worker pool)."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    return TestClient(create_app(Settings(**{**FAST, **overrides})))


@contextlib.contextmanager
def run_server(env: dict | None = None, startup_s: float = 30.0):
    """``python -m service`` on a free loopback port; yields (base_url, process)."""
    port = free_port()
    log = tempfile.NamedTemporaryFile(prefix="sdf-service-", suffix=".log", delete=False)
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), "SDF_WORKERS": "1", "SDF_QUEUE": "2",
                "SDF_MAX_RESOLUTION": "192", **(env or {})}
    process = subprocess.Popen([sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(port)],
                               cwd=ROOT, env=full_env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + startup_s
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"server exited: {Path(log.name).read_text()[-3000:]}")
            try:
                if httpx.get(base + "/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {Path(log.name).read_text()[-3000:]}")
            time.sleep(0.1)
        process.log_path = log.name
        yield base, process
    finally:
        if process.poll() is None:  # a test may have killed it already
            os.kill(process.pid, signal.SIGTERM)
        try:
            process.wait(15)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait(5)
        log.close()




NGINX_CONF = ROOT / "service" / "deploy" / "nginx.conf"


def redis_answers(port: int) -> bool:
    """Whether a Redis server on this loopback port answers PING."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5) as s:
            s.sendall(b"PING\r\n")
            return s.recv(16).startswith(b"+PONG")
    except OSError:
        return False


@contextlib.contextmanager
def redis_server(prefix: str = "sdf-redis-"):
    """A redis-server on a free loopback port, in the foreground (so a test may SIGSTOP it):
    yields (url, pid); stopped by its PID after. Skipped without redis-server, unless CI is set."""
    import pytest

    binary = shutil.which("redis-server")
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("redis-server is not installed, and CI is set: install the Debian package redis-server")
        pytest.skip("redis-server is not on PATH (apt-get install -y redis-server)")
    port, folder = free_port(), tempfile.mkdtemp(prefix=prefix)
    process = subprocess.Popen([binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "",
                                "--appendonly", "no", "--dir", folder],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10
        while not redis_answers(port):
            if time.monotonic() > deadline or process.poll() is not None:
                raise RuntimeError("redis-server did not start")
            time.sleep(0.05)
        yield f"redis://127.0.0.1:{port}/0", process.pid
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(process.pid, signal.SIGCONT)  # a test may have paused it
            process.terminate()
        process.wait(10)
        shutil.rmtree(folder, ignore_errors=True)


def poll_job(base: str, location: str, tries: int = 600, pause_s: float = 0.05) -> dict:
    """Polls a live server's job until it is done or failed; its last status."""
    for _ in range(tries):
        status = httpx.get(base + location, timeout=10).json()
        if status["status"] in ("done", "failed"):
            break
        time.sleep(pause_s)
    return status


def local_nginx_conf(folder: Path, upstreams: list[str], port: int) -> Path:
    """docker-compose's nginx.conf with loopback upstreams and port, and its files in ``folder``."""
    import re

    text = NGINX_CONF.read_text()
    servers = "\n".join(f"        server {u} max_fails=3 fail_timeout=5s;" for u in upstreams)
    text, count = re.subn(r"^ *server api:8000.*$", servers, text, flags=re.M)
    assert count == 1 and "listen 80;" in text, "nginx.conf changed shape: update local_nginx_conf"
    text = text.replace("listen 80;", f"listen 127.0.0.1:{port};")
    text = text.replace("pid /tmp/nginx.pid;", f"pid {folder}/nginx.pid;")
    temp = "".join(f"    {kind}_temp_path {folder}/{kind};\n"
                   for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi"))
    text = text.replace("http {\n", "http {\n" + temp, 1)
    path = folder / "nginx.conf"
    path.write_text(text)
    folder.chmod(0o777)  # nginx's workers drop to an unprivileged user when started as root
    return path


@contextlib.contextmanager
def run_nginx(binary: str, upstreams: list[str]):
    """nginx in the foreground on a free loopback port in front of ``upstreams``; yields its URL."""
    folder = Path(tempfile.mkdtemp(prefix="sdf-nginx-"))
    port = free_port()
    conf = local_nginx_conf(folder, upstreams, port)
    log = open(folder / "stderr.log", "w")
    process = subprocess.Popen([binary, "-c", str(conf), "-p", str(folder), "-g", "daemon off;"],
                               stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 10
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"nginx exited: {(folder / 'stderr.log').read_text()[-2000:]}")
            try:
                if httpx.get(base + "/nginx-health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("nginx did not start")
            time.sleep(0.05)
        yield base
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGQUIT)  # graceful: the master stops its workers
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait(5)
        log.close()
