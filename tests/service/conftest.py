"""Fixtures for the service tests: in-process apps, a real uvicorn process, a real redis-server.

Every process a fixture starts is stopped by its own PID. Servers listen on 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from svc_helpers import free_port, make_client, run_server


@pytest.fixture(scope="session")
def client():
    """One shared in-process app: 1 worker, max resolution 64, in-process cache."""
    with make_client() as c:
        yield c


@pytest.fixture(scope="session")
def server():
    """A real uvicorn process (1 worker, queue 2, max resolution 192): its base URL."""
    with run_server() as (base, process):
        yield base


# --- redis ------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def redis_url():
    """A real redis-server on a free loopback port; skipped without one, unless CI is set."""
    binary = shutil.which("redis-server")
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("redis-server is not installed, and CI is set: install the Debian package redis-server")
        pytest.skip("redis-server is not on PATH (apt-get install -y redis-server)")
    port = free_port()
    folder = tempfile.mkdtemp(prefix="sdf-redis-")
    pidfile = os.path.join(folder, "redis.pid")
    subprocess.run([binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "", "--appendonly", "no",
                    "--daemonize", "yes", "--pidfile", pidfile, "--dir", folder,
                    "--logfile", os.path.join(folder, "redis.log")], check=True)
    url = f"redis://127.0.0.1:{port}/0"
    pid = None
    try:
        deadline = time.monotonic() + 10
        while pid is None or not _redis_answers(port):
            if time.monotonic() > deadline:
                raise RuntimeError("redis-server did not start")
            with contextlib.suppress(OSError, ValueError):
                pid = int(Path(pidfile).read_text().strip())
            time.sleep(0.05)
        yield url
    finally:
        if pid is None:
            with contextlib.suppress(OSError, ValueError):
                pid = int(Path(pidfile).read_text().strip())
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            for _ in range(100):
                if not Path(f"/proc/{pid}").exists():
                    break
                time.sleep(0.05)
        shutil.rmtree(folder, ignore_errors=True)


def _redis_answers(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5) as s:
            s.sendall(b"PING\r\n")
            return s.recv(16).startswith(b"+PONG")
    except OSError:
        return False
