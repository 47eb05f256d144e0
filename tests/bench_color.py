"""What colours cost: S3 (64 spheres in one smooth union) meshed and exported with and without a
colour on every sphere, side by side in one run (alternating, so machine load hits both alike).

Run from the repository root: ``python tests/bench_color.py [--resolution 256] [--repeat 5]
[--format glb]``. Prints the median and min wall time of each (the mesher's default executor) and
their ratio; the CPU time of each (``time.process_time`` with the blocks on one thread of this
process, so that every cycle is counted: on a shared machine wall times swing with the load, CPU
times much less); and the time of the colour evaluation itself (``sdf.eval.color.colors`` at the
final vertices). Not a test.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sdf  # noqa: E402
from sdf.eval.color import colors  # noqa: E402

S3 = Path(__file__).resolve().parents[1] / "sdf" / "bench" / "scenes" / "S3_blobs.json"


def painted(scene: dict, seed: int = 0) -> dict:
    """The scene with a random colour on each child of its root."""
    rng = np.random.default_rng(seed)
    children = [{**c, "color": "#%02x%02x%02x" % tuple(rng.integers(0, 256, 3))} for c in scene["children"]]
    return {**scene, "children": children}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--format", default="glb")
    args = parser.parse_args()
    request = json.loads(S3.read_text())
    nodes = {"plain": sdf.load(request["scene"]), "coloured": sdf.load(painted(request["scene"]))}
    times: dict[str, list[float]] = {name: [] for name in nodes}
    cpu: dict[str, list[float]] = {name: [] for name in nodes}
    sizes = {}
    for _ in range(args.repeat):
        for name, node in nodes.items():
            start = time.perf_counter()
            mesh = sdf.mesh(node, args.resolution, request["bounds"])
            data = mesh.export(args.format)
            times[name].append(time.perf_counter() - start)
            sizes[name] = (len(mesh.vertices), len(data))
            with ThreadPoolExecutor(1) as one:
                start = time.process_time()
                sdf.mesh(node, args.resolution, request["bounds"], executor=one).export(args.format)
                cpu[name].append(time.process_time() - start)
    mesh = sdf.mesh(nodes["coloured"], args.resolution, request["bounds"])
    evaluation = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        colors(nodes["coloured"], mesh.vertices)
        evaluation.append(time.perf_counter() - start)
    print(f"S3 at {args.resolution}³, mesh + {args.format} export, {args.repeat} runs alternating\n")
    print("| scene | wall median (s) | wall min (s) | CPU median (s) | CPU min (s) | vertices | bytes |\n"
          "| --- | --- | --- | --- | --- | --- | --- |")
    for name in nodes:
        print(f"| {name} | {statistics.median(times[name]):.3f} | {min(times[name]):.3f} | "
              f"{statistics.median(cpu[name]):.3f} | {min(cpu[name]):.3f} | {sizes[name][0]} | "
              f"{sizes[name][1]} |")
    cpu_ratio = statistics.median(cpu["coloured"]) / statistics.median(cpu["plain"])
    print(f"\nCPU coloured / plain (medians): {cpu_ratio:.3f}")
    ratio = statistics.median(times["coloured"]) / statistics.median(times["plain"])
    print(f"\ncoloured / plain (medians): {ratio:.3f}; min / min: "
          f"{min(times['coloured']) / min(times['plain']):.3f}")
    print(f"colours alone at {len(mesh.vertices)} vertices: median {statistics.median(evaluation):.3f} s, "
          f"min {min(evaluation):.3f} s")


if __name__ == "__main__":
    main()
