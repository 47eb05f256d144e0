"""Measures the mesh node (a script, not a test): points/s of its field near the surface and in the
bulk for icospheres of about 10k, 100k and 1M triangles, and an ~80k-triangle icosphere meshed at
256³ against the analytic sphere at 256³ in the same run.

    python tests/bench_triangles.py [--skip-million]
"""

from __future__ import annotations

import sys
import time

import numpy as np
import trimesh

import sdf
from sdf.eval.point import evaluate
from sdf.eval.triangles import accel
from sdf.nodes import Sphere, TriangleMesh


def rate(node, points) -> float:
    evaluate(node, points[:1000])  # warm: the acceleration structures are built once
    start = time.perf_counter()
    evaluate(node, points)
    return len(points) / (time.perf_counter() - start)


def main() -> None:
    rng = np.random.default_rng(0)
    count = 200_000
    near = rng.normal(size=(count, 3))
    near *= (1 + rng.uniform(-0.01, 0.01, (count, 1))) / np.linalg.norm(near, axis=1)[:, None]
    bulk = rng.uniform(-1.5, 1.5, (count, 3))
    levels = (5, 6) if "--skip-million" in sys.argv else (5, 6, 8)  # 10k, 82k (100k), 1.3M triangles
    for level in levels:
        m = trimesh.creation.icosphere(subdivisions=level)
        soup = m.vertices[m.faces].reshape(-1, 3)  # as an STL gives it: TriangleMesh.of welds it
        start = time.perf_counter()
        node = TriangleMesh.of(soup, np.arange(len(soup)).reshape(-1, 3))
        welded = time.perf_counter() - start
        start = time.perf_counter()
        TriangleMesh.of(soup.copy(), np.arange(len(soup)).reshape(-1, 3))  # the same bytes: cached
        again = time.perf_counter() - start
        start = time.perf_counter()
        accel(node)
        built = time.perf_counter() - start
        print(f"{len(m.faces):>9} triangles: of {welded:5.2f} s (again {again:5.3f} s), build {built:6.2f} s, "
              f"near {rate(node, near):>9.0f} points/s, bulk {rate(node, bulk):>9.0f} points/s", flush=True)
    m = trimesh.creation.icosphere(subdivisions=6)
    node = TriangleMesh.of(m.vertices, m.faces)
    accel(node)
    times = {}
    for name, shape in (("analytic sphere", Sphere(radius=1.0)), (f"mesh ({len(m.faces)} triangles)", node)):
        runs = sorted(_timed(shape) for _ in range(5))
        times[name] = runs[2]
        print(f"{name:>28} at 256³: median {runs[2]:6.2f} s, min {runs[0]:6.2f} s (of 5)", flush=True)
    sphere, meshed = times.values()
    print(f"{'mesh / sphere':>28}: {meshed / sphere:6.1f}×", flush=True)


def _timed(shape) -> float:
    start = time.perf_counter()
    sdf.mesh(shape, 256, bounds=([-1.1] * 3, [1.1] * 3))
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
