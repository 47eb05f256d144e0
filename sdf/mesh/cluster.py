"""Meshing on a Dask distributed cluster: an executor for ``sdf.mesh(..., executor=...)``.

The sparse mesher submits one task per top block (pruning, sampling, extraction and normals of
its regions) to any ``concurrent.futures``-style executor and welds the results by exact edge
keys, so running its blocks on Dask workers gives the same mesh, bit for bit, as running them
locally. With ``extractor="dual"`` the blocks' tasks find the crossing cells (the sampling) and
the dual pass that joins them runs in the caller, so that mesh is the local one too. This module
only connects:

>>> with dask_executor("tcp://scheduler:8786") as pool:          # doctest: +SKIP
...     m = sdf.mesh(node, resolution=512, executor=pool)

The workers must be able to import ``sdf`` (the same package version as the caller): the
compose file runs them from the service's image. ``distributed`` is imported only here, when a
cluster is asked for, so the library and the service start without it.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

CONNECT_TIMEOUT_S = 10.0  # how long to wait for the scheduler before giving up

_clients: dict[str, object] = {}
_lock = threading.Lock()


def _connect(address: str, timeout_s: float):
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - distributed is a declared dependency
        raise RuntimeError("meshing on a Dask cluster needs the package 'distributed' "
                           "(pip install 'dask[distributed]')") from exc
    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"cannot reach the Dask scheduler at {address!r} within {timeout_s:g} s: "
                              f"{exc}") from exc


@contextlib.contextmanager
def dask_executor(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[object]:
    """An executor whose tasks run on the Dask cluster at ``address``; the connection closes
    on exit. Raises ``ConnectionError`` naming the address when the scheduler does not answer.

    Tasks are submitted with ``pure=False``: the mesher's arguments are not hashed (they are
    never resubmitted), which saves tokenising every task's tree.
    """
    client = _connect(address, timeout_s)
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def shared_executor(address: str, timeout_s: float | None = None):
    """An executor on one connection per address, kept for the life of the process (the
    service's workers mesh many requests: a new client each time would cost ~0.1 s)."""
    with _lock:
        client = _clients.get(address)
        if client is not None and client.status not in ("running", "connecting"):
            _clients.pop(address, None)
            client = None
        if client is None:
            client = _clients[address] = _connect(address, timeout_s or CONNECT_TIMEOUT_S)
    return client.get_executor(pure=False)


def drop_shared(address: str) -> None:
    """Forgets (and closes) the kept connection to ``address``, e.g. after it failed."""
    with _lock:
        client = _clients.pop(address, None)
    if client is not None:
        with contextlib.suppress(Exception):
            client.close()
