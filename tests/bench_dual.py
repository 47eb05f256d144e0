"""Seconds of ``extractor="dual"`` against marching cubes on the benchmark scenes, side by side.

Run from the repository root: ``python tests/bench_dual.py [--resolutions 128,256] [--repeat 3]
[--scenes S1 S2 S4]``. Each scene is meshed once at 32³ first (imports, compiled kernels), then,
per resolution, marching cubes and dual alternate ``--repeat`` times in the same process (so both
see the same machine load) and the medians are printed as a Markdown table with their ratio
(issue 14's target: dual at 256³ within 3× marching cubes). Whole ``sdf.mesh`` calls, the
default (sparse) method and executor; last, the dual mesh's faces that turn against the field
(untimed; tests/test_dual.py asks for none on a sphere and S2). Not a test (pytest collects
``test_*.py`` only).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchkit import bench_scenes, timed  # noqa: E402

import sdf  # noqa: E402
from sdf.eval.gradient import gradient  # noqa: E402


def turned_faces(node, mesh) -> int:
    """Faces whose normal (cross product) points against the field's gradient at their centroid."""
    corners = mesh.vertices[mesh.faces]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return int((np.einsum("ij,ij->i", normal, gradient(node, corners.mean(axis=1))) < 0).sum())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", default="128,256")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scenes", nargs="*", default=["S1", "S2", "S4"], help="name prefixes (S1 … S5)")
    args = parser.parse_args(argv)
    resolutions = [int(r) for r in args.resolutions.split(",")]
    print(f"median of {args.repeat}, seconds; marching cubes and dual alternating in one process")
    print("| scene | res | marching cubes s | dual s | dual / MC | MC triangles | dual triangles | dual turned |")
    print("|---|---|---|---|---|---|---|---|")
    for name, case in bench_scenes(args.scenes):
        bounds = case.get("bounds")
        bounds = None if bounds is None else (bounds["min"], bounds["max"])
        node = sdf.load(case["scene"])
        sdf.mesh(node, 32, bounds, extractor="dual")
        for res in resolutions:
            times = {"marching_cubes": [], "dual": []}
            meshes = {}
            for _ in range(args.repeat):
                for extractor in times:
                    seconds, meshes[extractor] = timed(1, lambda: sdf.mesh(node, res, bounds, extractor=extractor))
                    times[extractor] += seconds
            mc, dual = (statistics.median(times[e]) for e in ("marching_cubes", "dual"))
            print(f"| {name} | {res} | {mc:.3f} | {dual:.3f} | {dual / mc:.1f} | "
                  f"{len(meshes['marching_cubes'].faces):,} | {len(meshes['dual'].faces):,} | "
                  f"{turned_faces(node, meshes['dual']):,} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
