"""What runs inside a worker process: the task functions and the loop that serves them.

A worker receives ``(kind, args)`` on its pipe, sends back any number of ``("progress", f)``
messages and then one reply: ``("ok", result)``, ``("scene", errors)``, ``("value", message)``,
``("memory", ceiling in bytes)`` or ``("error", traceback)``. It never touches the network or the cache.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
import traceback

import numpy as np

import sdf
from sdf.eval.color import DEFAULT as DEFAULT_COLOR
from sdf.mesh import MeshSettings
from service.cluster import mesh_field

NICE = 5  # workers yield the CPU to the event loop, so /healthz stays fast when cores are full
PROGRESS_INTERVAL_S = 0.05  # send progress at most this often


class _Progress:
    """The mesher's progress callback: forwards fractions to the parent, throttled."""

    def __init__(self, conn):
        self._conn, self._last, self._sent_at = conn, -1.0, 0.0
        self._lock = threading.Lock()

    def __call__(self, fraction: float) -> None:
        now = time.monotonic()
        with self._lock:
            if fraction - self._last < 0.01 and now - self._sent_at < PROGRESS_INTERVAL_S:
                return
            self._last, self._sent_at = fraction, now
            self._conn.send(("progress", float(min(max(fraction, 0.0), 1.0))))


def mesh_task(node, settings: MeshSettings, fmt: str, scheduler: str | None = None,
              compression: str = "none", progress=None) -> dict:
    """Mesh (with ``settings``' post-processing, timed as stage "post"), then export (glb and gltf
    with ``compression``); returns the file and what the response headers need. With a Dask
    ``scheduler`` address the blocks run on that cluster (``service.cluster``)."""
    start = time.perf_counter()
    mesh, meshed = mesh_field(node, settings, progress, scheduler)
    post = time.perf_counter()
    body = mesh.export(fmt, compression)
    exported = time.perf_counter()
    return {"body": body, "vertices": len(mesh.vertices), "triangles": len(mesh.faces),
            "volume": mesh.volume, "area": mesh.area,
            "timings": {"mesh": meshed - start, "post": post - meshed, "export": exported - post}}


def render_task(node, settings: MeshSettings, view: dict, progress=None) -> dict:
    """Mesh, then picture it offscreen (``sdf.io.render``: VTK through OSMesa, no display needed)."""
    from sdf.io.render import render

    start = time.perf_counter()
    mesh, _ = mesh_field(node, settings, progress)
    meshed = time.perf_counter()
    body = render(mesh, **view)
    return {"body": body, "vertices": len(mesh.vertices), "triangles": len(mesh.faces),
            "timings": {"mesh": meshed - start, "render": time.perf_counter() - meshed}}


def trace_task(node, bounds, view: dict, progress=None) -> dict:
    """Sphere-trace the field from the camera (``sdf.io.trace``): a picture with no mesh."""
    from sdf.io.trace import trace

    start = time.perf_counter()
    view = {k: v for k, v in view.items() if k != "edges"}  # there are no triangles to outline
    body = trace(node, bounds, **view)
    return {"body": body, "timings": {"trace": time.perf_counter() - start}}


def _json_numbers(array: np.ndarray) -> list:
    """A numpy array as nested lists, non-finite entries as None (JSON has no NaN)."""
    out = array.tolist()
    bad = np.argwhere(~np.isfinite(array))
    for index in bad:
        target = out
        for i in index[:-1]:
            target = target[i]
        target[index[-1]] = None
    return out


def evaluate_task(node, points: np.ndarray, gradient: bool, color: bool = False, progress=None) -> dict:
    """Field values (and gradients, colours) at ``points``, already serialised as the JSON response."""
    start = time.perf_counter()
    values = np.asarray(sdf.evaluate(node, points), dtype=np.float64)
    out = {"values": _json_numbers(values)}
    if gradient:
        out["gradients"] = _json_numbers(np.asarray(sdf.gradient(node, points), dtype=np.float64))
    if color:
        colors = sdf.colors(node, points)  # None: no node has a colour, so all are the default
        out["colors"] = _json_numbers(np.broadcast_to(DEFAULT_COLOR, points.shape) if colors is None
                                      else colors)
    evaluated = time.perf_counter()
    body = json.dumps(out, separators=(",", ":"), allow_nan=False).encode()
    return {"body": body, "timings": {"evaluate": evaluated - start,
                                      "serialize": time.perf_counter() - evaluated}}


def _finite(value):
    """The report with every non-finite float as None (JSON has no inf or NaN)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def verify_task(node, resolution, bounds, extractor: str = "marching_cubes", progress=None) -> dict:
    """``sdf.verify.verify``'s report, pointers prefixed by /scene, serialised as the response."""
    from sdf.verify import verify

    start = time.perf_counter()
    report = _finite(verify(node, resolution=resolution, bounds=bounds, extractor=extractor))
    for entry in report["booleans"]:
        entry["pointer"] = "/scene" + entry["pointer"]
    verified = time.perf_counter()
    body = json.dumps(report, separators=(",", ":"), allow_nan=False).encode()
    return {"body": body, "checked": report["checked"], "agrees": report["agrees"],
            "timings": {"verify": verified - start, "serialize": time.perf_counter() - verified}}


def asset_task(data: bytes, fmt: str, max_triangles: int, progress=None) -> dict:
    """An uploaded mesh file read and checked (``POST /v1/assets``): its arrays and metadata, or
    ``{"invalid": message}`` saying what is wrong with it (not a mesh of its format, no triangles,
    indices out of range, coordinates not finite), or ``{"over": triangles}`` past the limit.

    STL has no shared vertices (each triangle spells out its corners), so its corners are welded
    where they are equal (``sdf.nodes.triangles.weld_exact``, as the mesh node itself does): the same
    triangles, and ``closed`` then means what it says."""
    from sdf.io.readers import read_mesh
    from sdf.mesh.indexed import Mesh
    from sdf.nodes.triangles import weld_exact

    start = time.perf_counter()
    try:
        vertices, faces = read_mesh(data, fmt)
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - ValueError, or whatever else a malformed file trips
        return {"invalid": str(exc) if isinstance(exc, ValueError) else
                f"not a {fmt} mesh: {type(exc).__name__}: {exc}"}
    parsed = time.perf_counter()
    if len(faces) > max_triangles:
        return {"over": len(faces)}
    if fmt == "stl":
        vertices, faces = weld_exact(vertices, faces)
    mesh = Mesh(vertices, faces, np.zeros_like(vertices))
    closed = mesh.is_closed()
    lo, hi = mesh.bounds
    meta = {"format": fmt, "bytes": len(data), "vertices": len(vertices), "triangles": len(faces),
            "bounds": {"min": lo.tolist(), "max": hi.tolist()}, "closed": closed,
            "volume": mesh.volume if closed else None}
    return {"vertices": mesh.vertices, "faces": mesh.faces.astype(np.int32), "meta": meta,
            "timings": {"read": parsed - start, "check": time.perf_counter() - parsed}}


def spin_task(seconds: float, progress=None) -> dict:
    """Burns CPU for ``seconds`` (tests and benchmarks of the pool use it)."""
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1
        if progress and x % 100_000 == 0:
            progress(1 - (end - time.monotonic()) / max(seconds, 1e-9))
    return {"iterations": x}


TASKS = {"mesh": mesh_task, "render": render_task, "evaluate": evaluate_task, "verify": verify_task,
         "asset": asset_task, "spin": spin_task, "trace": trace_task}


def _die_with_parent() -> None:
    """Linux: SIGKILL this worker when its parent goes, so no orphan keeps burning a core."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _watch(api_pid: int) -> None:
    """SIGKILL this worker as soon as the API process ``api_pid`` is gone.

    The worker's parent is the fork server, not the API process, so PR_SET_PDEATHSIG alone fires
    only when the fork server exits; and the fork server exits only once every holder of its
    "alive" pipe has closed it, which multiprocessing hands to each forked child too. A busy
    worker thus kept the fork server alive and itself with it (both ran on after kill -9 of the
    API). So: close our copy of that pipe (the fork server then leaves when the API does, and
    the death signal follows), and watch the API process itself from a thread (a pidfd on Linux
    ≥ 5.3, else a poll every 0.2 s)."""
    import select
    from multiprocessing import forkserver

    alive_fd = getattr(forkserver._forkserver, "_forkserver_alive_fd", None)
    if alive_fd is not None:
        try:
            os.close(alive_fd)
        except OSError:
            pass
        forkserver._forkserver._forkserver_alive_fd = None
    try:
        pidfd = os.pidfd_open(api_pid)
    except ProcessLookupError:
        os.kill(os.getpid(), signal.SIGKILL)
        return
    except (OSError, AttributeError):
        pidfd = None

    def wait() -> None:
        if pidfd is not None:
            select.select([pidfd], [], [])
        else:
            while os.getppid() != 1:
                try:
                    os.kill(api_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
                time.sleep(0.2)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=wait, name="sdf-watch-api", daemon=True).start()


def serve_under(conn, api_pid: int, memory_bytes: int | None = None) -> None:
    """``serve(conn)`` in a worker that dies with the API process ``api_pid`` (see ``_watch``), its
    memory capped at ``memory_bytes`` (see ``limit_memory``)."""
    _watch(api_pid)
    limit_memory(memory_bytes)
    serve(conn)


def limit_memory(memory_bytes: int | None) -> None:
    """RLIMIT_DATA (the heap and every private mapping: numpy's arrays) at ``memory_bytes``, so
    work that would pass SDF_WORKER_MEMORY_BYTES fails with MemoryError in this worker (a 413)
    instead of growing until the machine kills something."""
    global MEMORY_BYTES
    if memory_bytes:
        import resource

        resource.setrlimit(resource.RLIMIT_DATA, (memory_bytes, memory_bytes))
        MEMORY_BYTES = memory_bytes


MEMORY_BYTES: int | None = None  # this worker's ceiling, once set


def _reply(kind: str, args: tuple, conn) -> tuple:
    try:
        return "ok", TASKS[kind](*args, progress=_Progress(conn))
    except sdf.SceneError as exc:
        return "scene", exc.errors
    except MemoryError:
        return "memory", MEMORY_BYTES
    except (ValueError, ArithmeticError) as exc:
        return "value", str(exc)
    except Exception:  # noqa: BLE001 - a bug: report it whole, keep serving
        return "error", traceback.format_exc()


def serve(conn) -> None:
    """The worker's loop: one task at a time until the pipe closes or ``None`` arrives."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when workers stop
    _die_with_parent()
    try:
        os.nice(NICE)
    except OSError:
        pass
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        kind, args = message
        try:
            reply = _reply(kind, args, conn)
        except MemoryError:  # past the ceiling outside the task itself (its traceback, its reply)
            reply = ("memory", MEMORY_BYTES)
        try:
            try:
                conn.send(reply)
            except MemoryError:  # the reply (a big mesh file) did not fit under the ceiling when pickled
                reply = None
                conn.send(("memory", MEMORY_BYTES))
        except (BrokenPipeError, OSError):
            return
