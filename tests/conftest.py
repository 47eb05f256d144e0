"""Shared test set-up: the hypothesis profile of CI, a summary of the measured volume errors at the
end of the run, a Dask cluster."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

_VOLUMES = pytest.StashKey[list]()

# In CI the property tests draw the same examples every run (derandomize), so a submission lands
# or not on its own merits, not on a draw; runs elsewhere keep exploring new examples. (Loaded here,
# before the test modules build their settings from the default profile.)
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Scripts, not tests. --doctest-modules (pyproject.toml) would import them for their docstrings:
# the benchmarks are run by hand, and tests/peers needs fogleman/sdf in place of our package.
collect_ignore = ["peers"]
collect_ignore_glob = ["bench_*.py", "service/bench_*.py"]


def pytest_sessionstart(session):
    """Compile (or load) every kernel once before any test: on a fresh clone that is ~25 s of
    numba, paid here once and cached on disk, rather than inside the first test that meshes or
    the first test server's fork server (sdf.warm), where it would count against their timeouts."""
    from sdf.warm import warm

    warm()


@pytest.fixture
def volume_report(request) -> list:
    """Rows (name, exact, measured, relative error, euler, expected euler) for the run's summary."""
    return request.config.stash.setdefault(_VOLUMES, [])


def pytest_terminal_summary(terminalreporter, config):
    rows = config.stash.get(_VOLUMES, [])
    if not rows:
        return
    write = terminalreporter.write_line
    terminalreporter.section("measured volumes (dense mesh)")
    write(f"{'shape':24} {'exact':>10} {'measured':>10} {'rel. error':>11} {'euler':>6}")
    for name, exact, measured, error, euler, expected in sorted(rows):
        write(f"{name:24} {exact:10.5f} {measured:10.5f} {error:+11.3%} {euler:4d}/{expected}")


@pytest.fixture(scope="session")
def dask_cluster():
    """A Dask LocalCluster of 2 worker processes (one thread each) on loopback, no dashboard."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        yield cluster



def tasks_executed(cluster) -> int:
    """How many tasks the cluster's workers have run so far (all workers together)."""
    from distributed import Client

    with Client(cluster.scheduler_address, set_as_default=False) as client:
        return sum(client.run(lambda dask_worker: dask_worker.state.executed_count).values())


@pytest.fixture(scope="session")
def dask_tasks_executed():
    """``tasks_executed(cluster)``, for tests that check work really ran on the cluster."""
    return tasks_executed
