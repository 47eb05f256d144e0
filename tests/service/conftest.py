"""Fixtures for the service tests: in-process apps, a real uvicorn process, a real redis-server.

Every process a fixture starts is stopped by its own PID. Servers listen on 127.0.0.1 only.
"""

from __future__ import annotations

import pytest
from svc_helpers import make_client, redis_server, run_server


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
    with redis_server() as (url, _):
        yield url
