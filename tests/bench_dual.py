"""Seconds of ``extractor="dual"`` against marching cubes on the benchmark scenes, side by side.

Run from the repository root: ``python tests/bench_dual.py [--resolutions 128,256] [--repeat 3]
[--scenes S1 S2 S4]``. Each scene is meshed once at 32³ first (imports, compiled kernels), then,
per resolution, marching cubes and dual alternate ``--repeat`` times in the same process (so both
see the same machine load) and the medians are printed as a Markdown table with their ratio
(issue 14's target: dual at 256³ within 3× marching cubes). Whole ``sdf.mesh`` calls, the
default (sparse) method and executor. Not a test (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchkit import bench_scenes, timed  # noqa: E402

import sdf  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", default="128,256")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scenes", nargs="*", default=["S1", "S2", "S4"], help="name prefixes (S1 … S5)")
    args = parser.parse_args(argv)
    resolutions = [int(r) for r in args.resolutions.split(",")]
    print(f"median of {args.repeat}, seconds; marching cubes and dual alternating in one process")
    print("| scene | res | marching cubes s | dual s | dual / MC | MC triangles | dual triangles |")
    print("|---|---|---|---|---|---|---|")
    for name, case in bench_scenes(args.scenes):
        bounds = case.get("bounds")
        bounds = None if bounds is None else (bounds["min"], bounds["max"])
        node = sdf.load(case["scene"])
        sdf.mesh(node, 32, bounds, extractor="dual")
        for res in resolutions:
            times = {"marching_cubes": [], "dual": []}
            faces = {}
            for _ in range(args.repeat):
                for extractor in times:
                    seconds, mesh = timed(1, lambda: sdf.mesh(node, res, bounds, extractor=extractor))
                    times[extractor] += seconds
                    faces[extractor] = len(mesh.faces)
            mc, dual = (statistics.median(times[e]) for e in ("marching_cubes", "dual"))
            print(f"| {name} | {res} | {mc:.3f} | {dual:.3f} | {dual / mc:.1f} | "
                  f"{faces['marching_cubes']:,} | {faces['dual']:,} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
