"""Time our exporters against trimesh's on a ~1 M triangle gyroid mesh.

Run from the repository root: ``python tests/bench_export.py [--cells N] [--repeat R]``.
Prints a Markdown table: format, ours (s), trimesh (s), trimesh / ours.
Not a test (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sdf.io.export import EXPORTERS  # noqa: E402
from sdf.mesh.indexed import Mesh  # noqa: E402


def gyroid_mesh(cells: int) -> Mesh:
    """A gyroid network clipped to a ball: marching cubes, analytic normals."""
    from skimage.measure import marching_cubes

    x = np.linspace(-3.0, 3.0, cells + 1, dtype=np.float32)
    h = float(x[1] - x[0])
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    w = 2.0 * np.pi / 2.0  # period 2
    g = np.sin(w * X) * np.cos(w * Y) + np.sin(w * Y) * np.cos(w * Z)
    g += np.sin(w * Z) * np.cos(w * X)
    f = np.maximum(g / w, np.sqrt(X * X + Y * Y + Z * Z) - 2.8)
    f[f == 0] = 1e-7
    f = np.pad(f, 1, constant_values=1.0)
    verts, faces, normals, _ = marching_cubes(f, 0.0, spacing=(h, h, h))
    return Mesh(verts - 3.0 - h, faces.astype(np.int64), normals)


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _trimesh_exporters(mesh: Mesh):
    """trimesh's exporters, each given a fresh Trimesh (its caches start empty)."""
    import trimesh
    from trimesh.exchange import gltf

    def fresh() -> trimesh.Trimesh:
        return trimesh.Trimesh(
            mesh.vertices, mesh.faces, vertex_normals=mesh.normals, process=False
        )

    return {
        "glb": lambda: gltf.export_glb(trimesh.Scene(fresh()), include_normals=True),
        "gltf": lambda: gltf.export_gltf(
            trimesh.Scene(fresh()), include_normals=True, embed_buffers=True
        ),
        "obj": lambda: fresh().export(file_type="obj", include_normals=True),
        "stl": lambda: fresh().export(file_type="stl"),
        "ply": lambda: fresh().export(file_type="ply", encoding="binary", vertex_normal=True),
        "off": lambda: fresh().export(file_type="off"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=250, help="grid cells per side")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    mesh = gyroid_mesh(args.cells)
    print(f"mesh: {len(mesh.vertices):,} vertices, {len(mesh.faces):,} triangles\n")
    theirs = _trimesh_exporters(mesh)
    print("| format | ours (s) | trimesh (s) | trimesh / ours |")
    print("| --- | --- | --- | --- |")
    for fmt, ours in EXPORTERS.items():
        t_ours = _best(lambda: ours(mesh), args.repeat)
        t_theirs = _best(theirs[fmt], args.repeat)
        print(f"| {fmt} | {t_ours:.3f} | {t_theirs:.3f} | {t_theirs / t_ours:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
