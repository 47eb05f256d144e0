"""Shared test set-up: a summary of the measured volume errors at the end of the run."""

from __future__ import annotations

import pytest

_VOLUMES = pytest.StashKey[list]()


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
