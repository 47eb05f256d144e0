"""Sphere tracing against meshing + the VTK mesh renderer, on the benchmark scenes, same camera.

Run from the repository root: ``python tests/bench_trace.py [--scenes S3 S5] [--sizes 400x300 1024x768]
[--resolution 128] [--repeat 2]``. Per scene and picture size, best of ``--repeat``: mesh (sdf.mesh
at ``--resolution``, what /v1/render's default does) + render, against trace (sdf.io.trace, the
surface box included), and the silhouettes' IoU. Prints a Markdown table. Not a test.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchkit import bench_scenes, best_of  # noqa: E402

import sdf  # noqa: E402
from sdf.io.render import render  # noqa: E402
from sdf.io.trace import trace_image  # noqa: E402
from sdf.mesh.grid import mesh_bounds  # noqa: E402


def main(argv=None) -> int:
    from PIL import Image

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="*", default=["S3", "S5"])
    parser.add_argument("--sizes", nargs="*", default=["400x300", "1024x768"])
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args(argv)
    print(f"mesh resolution {args.resolution}, best of {args.repeat}, seconds")
    print("| scene | size | mesh | render | mesh + render | trace | trace / (mesh + render) | IoU |")
    print("|---|---|---|---|---|---|---|---|")
    for name, case in bench_scenes(args.scenes):
        node = sdf.load(case["scene"])
        b = case.get("bounds")
        bounds = None if b is None else (b["min"], b["max"])
        for size in args.sizes:
            width, height = map(int, size.split("x"))
            view = {"width": width, "height": height}
            t_mesh, mesh = best_of(args.repeat, lambda: sdf.mesh(node, resolution=args.resolution, bounds=bounds))
            t_render, png = best_of(args.repeat, lambda: render(mesh, **view))
            box = mesh_bounds(node, args.resolution, bounds)
            t_trace, image = best_of(args.repeat, lambda: trace_image(node, box, **view))
            drawn = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            a, c = (drawn != 255).any(axis=2), (image != 255).any(axis=2)
            iou = (a & c).sum() / (a | c).sum()
            total = t_mesh + t_render
            print(f"| {name} | {size} | {t_mesh:.2f} | {t_render:.2f} | {total:.2f} | {t_trace:.2f} | "
                  f"{t_trace / total:.2f} | {iou:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
