"""One way for the kernel tests to run code both compiled and on its numpy reference."""

from __future__ import annotations


def both_paths(monkeypatch, module, run, flag: str = "JIT") -> tuple:
    """``run()`` with ``module.<flag>`` on (the kernels), then off (the numpy reference)."""
    results = []
    for compiled in (True, False):
        monkeypatch.setattr(module, flag, compiled)
        results.append(run())
    return tuple(results)
