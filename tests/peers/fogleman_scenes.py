"""The benchmark scenes built and meshed with fogleman/sdf — the peer of ``python -m sdf bench``.

Run it with the python of an environment where fogleman/sdf is installed (``sdfcad`` on PyPI,
imported as ``sdf``), never ours::

    python -m venv /tmp/peer-venv && /tmp/peer-venv/bin/pip install sdfcad
    /tmp/peer-venv/bin/python tests/peers/fogleman_scenes.py sdf/bench/scenes/S3_blobs.json \
        --resolution 256 --repeat 3

It reads a ``/v1/mesh`` request body, builds the same scene with fogleman/sdf's own primitives and
operators (sphere, box, capped_cylinder, capsule, union/intersection/difference, rotate, translate;
the gyroid, which it lacks, as an ``@sdf3`` function mirroring ours), meshes it with fogleman's
``generate`` on our grid, and prints one JSON line: seconds of each run, their median, triangles
(its output is a triangle soup), the points its field was asked for, and peak memory.

Our grid: step = longest side of the bounds / resolution, ``ceil(side / step)`` cells per axis,
centred on the bounds; samples at origin + i·step, i = 0..cells. fogleman samples
``np.arange(lo, hi, step)``, which leaves ``hi`` out, so it gets ``lo = origin`` and
``hi = origin + (cells + ½)·step``: exactly our samples (ours add a pad layer outside them).

Differences that stay: fogleman's smooth union folds the two-argument polynomial smooth-min left
to right (for two children it equals our quadratic one; for 64 or 200 it does not equal our n-ary
smooth minimum, so S3 and S5 differ slightly in shape — fine for timing); and its block skip test
assumes the field is a distance.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import resource
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

try:
    import sdf as fs  # fogleman/sdf (sdfcad)
except ImportError:  # pragma: no cover - depends on the environment
    sys.exit("fogleman/sdf is not installed in this python: pip install sdfcad")
if not hasattr(fs, "generate") or not hasattr(fs, "capped_cylinder"):
    sys.exit(f"the `sdf` imported from {getattr(fs, '__file__', '?')} is not fogleman/sdf "
             "(run this script with the peer environment's python, without our repo on PYTHONPATH)")

GYROID_GRADIENT = 1.529  # mean |∇g| over g = 0 at unit period 2π, as in our sdf/nodes/lattices.py
_SMOOTH_KEY = "k" if "k" in inspect.signature(fs.union).parameters else "r"  # fogleman: k, sdfcad: r


@fs.sdf3
def gyroid(period: float, thickness: float = 0.0, offset: float = 0.0):
    """Our gyroid: g = sin x cos y + sin y cos z + sin z cos x at x = 2π/period · p, divided by
    1.529 · 2π/period; with thickness > 0 the sheet |·| − thickness/2."""
    w = 2.0 * math.pi / period

    def f(p):
        x, y, z = w * p[:, 0], w * p[:, 1], w * p[:, 2]
        g = np.sin(x) * np.cos(y) + np.sin(y) * np.cos(z) + np.sin(z) * np.cos(x)
        d = (g - offset) / (GYROID_GRADIENT * w)
        return np.abs(d) - thickness * 0.5 if thickness > 0 else d

    return f


def _combine(op, children, smooth: float):
    return op(*children, **{_SMOOTH_KEY: smooth}) if smooth else op(*children)


def build(node: dict):
    """fogleman/sdf's SDF3 for one node of our scene language (the types the scenes use)."""
    kind = node["type"]
    center = np.array(node.get("center", (0.0, 0.0, 0.0)), dtype=float)
    if kind == "sphere":
        return fs.sphere(node["radius"], center=center)
    if kind == "box":
        if node.get("rounding", 0):
            raise ValueError("rounded boxes are not translated")
        return fs.box(node["size"], center=center)
    if kind == "cylinder":  # ours: axis z, centred, full height
        half = np.array([0.0, 0.0, node["height"] / 2])
        return fs.capped_cylinder(center - half, center + half, node["radius"])
    if kind == "capsule":
        return fs.capsule(node["a"], node["b"], node["radius"])
    if kind == "gyroid":
        return gyroid(node["period"], node.get("thickness", 0.0), node.get("offset", 0.0))
    if kind in ("union", "intersection", "difference"):
        op = {"union": fs.union, "intersection": fs.intersection, "difference": fs.difference}[kind]
        return _combine(op, [build(c) for c in node["children"]], node.get("smooth", 0.0))
    if kind == "transform":
        shape = build(node["child"])
        if tuple(node.get("scale", (1, 1, 1))) not in ((1, 1, 1), (1.0, 1.0, 1.0)):
            raise ValueError("scaled transforms are not translated")
        rotation = node.get("rotate")
        if rotation and rotation.get("euler") is not None:  # ours: Rz·Ry·Rx, degrees
            for angle, axis in zip(rotation["euler"], (fs.X, fs.Y, fs.Z)):
                if angle:
                    shape = shape.rotate(math.radians(angle), axis)
        elif rotation:
            shape = shape.rotate(math.radians(rotation["angle"]), np.array(rotation["axis"], float))
        if any(node.get("translate", (0, 0, 0))):
            shape = shape.translate(np.array(node["translate"], dtype=float))
        return shape
    raise ValueError(f"node type {kind!r} is not translated to fogleman/sdf")


def primitive_count(node: dict) -> int:
    children = node.get("children") or ([node["child"]] if "child" in node else [])
    return 1 if not children else sum(primitive_count(c) for c in children)


def our_grid(bounds: dict, resolution: int):
    """(origin, step, samples per axis) exactly as our sdf/mesh/grid.py make_grid builds them."""
    lo, hi = np.array(bounds["min"], float), np.array(bounds["max"], float)
    size = hi - lo
    step = float(size.max()) / resolution
    cells = [max(1, math.ceil(s / step - 1e-9)) for s in size]
    centre = (lo + hi) / 2
    origin = [float(centre[i] - cells[i] * step / 2) for i in range(3)]
    return origin, step, [c + 1 for c in cells]


class Counted:
    """The field, counting the points it is asked for (thread-safe: fogleman uses a pool)."""

    def __init__(self, shape):
        self.shape, self.points, self._lock = shape, 0, threading.Lock()

    def __call__(self, p):
        with self._lock:
            self.points += len(p)
        return self.shape(p)


def _rss_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene", type=Path, help="a /v1/mesh request body (scene, bounds)")
    p.add_argument("--resolution", type=int, default=None, help="default: the request's")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--origin", type=_floats, help="our grid's first sample (x,y,z)")
    p.add_argument("--step", type=float, help="our grid step")
    p.add_argument("--samples", type=lambda t: [int(v) for v in t.split(",")],
                   help="our samples per axis (nx,ny,nz)")
    p.add_argument("--workers", type=int, default=None, help="fogleman's thread pool (default: its own)")
    p.add_argument("--fused", action="store_true",
                   help="mesh the scene's hand-fused numpy function (fused_scenes.py), not its operators")
    args = p.parse_args(argv)

    request = json.loads(args.scene.read_text())
    resolution = args.resolution or request.get("resolution", 128)
    origin, step, samples = our_grid(request["bounds"], resolution)
    if args.step is not None:  # the bench passes the grid it meshed on
        origin, step, samples = args.origin, args.step, args.samples
    lo = tuple(origin)
    hi = tuple(o + (n - 1 + 0.5) * step for o, n in zip(origin, samples))
    if args.fused:
        from fused_scenes import fused  # beside this script

        shape = fused(args.scene.stem, request["scene"])
    else:
        shape = build(request["scene"])
    counted = Counted(shape)
    kwargs = {"step": step, "bounds": (lo, hi), "verbose": False}
    if args.workers:
        kwargs["workers"] = args.workers

    got = [len(np.arange(lo[i], hi[i], step)) for i in range(3)]
    if got != list(samples):
        raise SystemExit(f"grid mismatch: fogleman would sample {got}, ours {samples}")
    fs.generate(shape, step=(hi[0] - lo[0]) / 16, bounds=(lo, hi), verbose=False)  # warm-up
    baseline = _rss_mib()
    seconds, points = [], None
    for _ in range(args.repeat):
        points = None
        counted.points = 0
        started = time.perf_counter()
        points = fs.generate(counted, **kwargs)
        seconds.append(time.perf_counter() - started)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    evaluated = counted.points
    print(json.dumps({
        "seconds": seconds, "median": statistics.median(seconds), "triangles": len(points) // 3,
        "samples": evaluated, "primitive_evaluations": evaluated * primitive_count(request["scene"]),
        "peak_rss_mib": peak, "delta_rss_mib": peak - baseline,
        "grid": {"origin": list(lo), "step": step, "samples": got},
        "smooth_union": ("n-ary quadratic smooth-min (hand-fused)" if args.fused
                         else f"pairwise polynomial smooth-min ({_SMOOTH_KEY}=)"),
        "fogleman_file": fs.__file__, "numpy": np.__version__}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
