"""Timing for the benchmark scripts of tests/ (bench_*.py): one loop, not one per script."""

from __future__ import annotations

import json
import time

from sdf.bench import DEFAULT_SCENES


def timed(repeats: int, run) -> tuple[list[float], object]:
    """The wall-clock seconds of ``repeats`` calls of ``run()``, and the last call's result.

    >>> seconds, out = timed(3, lambda: 42)
    >>> len(seconds), out
    (3, 42)
    """
    seconds, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = run()
        seconds.append(time.perf_counter() - start)
    return seconds, out


def best_of(repeats: int, run) -> tuple[float, object]:
    """The fastest of ``repeats`` calls of ``run()`` and the last call's result."""
    seconds, out = timed(repeats, run)
    return min(seconds), out


def bench_scenes(prefixes) -> list[tuple[str, dict]]:
    """The benchmark scenes (sdf/bench/scenes) whose names start with one of ``prefixes``, in
    name order: (name, request body)."""
    return [(path.stem, json.loads(path.read_text())) for path in sorted(DEFAULT_SCENES.glob("S*.json"))
            if any(path.name.startswith(s) for s in prefixes)]
