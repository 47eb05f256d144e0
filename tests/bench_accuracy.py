"""S2 (the CSG benchmark scene) meshed by marching cubes, dual and, where it is built, libfive,
against manifold3d's boolean of the exact primitives: issue 14's accuracy table.

Run from the repository root: ``python tests/bench_accuracy.py [--resolution 128]
[--libfive DIR]``. ``DIR`` is libfive's Python bindings (``build/libfive/bind/python`` of a
libfive build; without it the libfive row is left out). libfive is no dependency of ours; it
builds from its repository with Debian's cmake, libeigen3-dev, libboost-dev and libpng-dev:
``cmake .. -DBUILD_STUDIO_APP=OFF -DBUILD_GUILE_BINDINGS=OFF -DCMAKE_BUILD_TYPE=Release && make
libfive libfive-stdlib libfive-python`` (about 10 minutes on 2 cores), and its bindings find
``libfive.so`` and ``libfive-stdlib.so`` through ``LD_LIBRARY_PATH``
(``build/libfive/src:build/libfive/stdlib``). Per mesher: its
triangles, the median of ``--repeat`` wall-clock runs, the volume against the exact CSG's
(manifold3d, 1024 segments a circle), the distance from 200,000 points spread by area over the
exact surface to the mesh (libigl's point–mesh distance), in cells of the grid, and the pairs of
faces that cross (``sdf.mesh.crossing``'s exact test). libfive meshes the same box, at the same
cells per unit (its ``resolution``), with its default dual contouring. Not a test (pytest
collects ``test_*.py`` only).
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
from sdf.mesh.crossing import self_intersections  # noqa: E402

SEGMENTS = 1024  # manifold3d's segments a circle for the exact CSG
SURFACE_POINTS = 200_000


def exact_s2():
    """S2 as manifold3d's boolean of fine primitives: (box ∩ sphere) − three cylinders."""
    from manifold3d import Manifold

    solid = Manifold.cube([1.5, 1.5, 1.5], center=True) ^ Manifold.sphere(1.0, SEGMENTS)
    along_z = Manifold.cylinder(4.0, 0.5, 0.5, SEGMENTS, center=True)
    holes = along_z + along_z.rotate([90, 0, 0]) + along_z.rotate([0, 90, 0])
    out = (solid - holes).to_mesh()
    return np.asarray(out.vert_properties)[:, :3].astype(np.float64), np.asarray(out.tri_verts, dtype=np.int64)


def volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed, outward-oriented triangle mesh (divergence theorem)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def surface_points(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` points spread uniformly by area over the triangles."""
    rng = np.random.default_rng(seed)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    pick = rng.choice(len(faces), count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return a[pick] + u[:, None] * (b[pick] - a[pick]) + v[:, None] * (c[pick] - a[pick])


def libfive_s2(bindings: Path):
    """S2 written with libfive's standard library (exact box, sphere, cylinders along z, y, x)."""
    sys.path.insert(0, str(bindings))
    from libfive.stdlib import (
        box_exact,
        cylinder_z,
        difference,
        intersection,
        rotate_x,
        rotate_y,
        sphere,
        union,
    )

    cylinder = cylinder_z(0.5, 4.0, (0, 0, -2.0))
    holes = union(cylinder, rotate_x(cylinder, np.pi / 2), rotate_y(cylinder, np.pi / 2))
    return difference(intersection(box_exact((-0.75,) * 3, (0.75,) * 3), sphere(1.0)), holes)


def libfive_mesh(shape, lo, hi, per_unit: float):
    verts, tris = shape.get_mesh(tuple(lo), tuple(hi), per_unit)
    return np.asarray(verts, dtype=np.float64), np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def main(argv: list[str] | None = None) -> int:
    import igl

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--libfive", type=Path, help="libfive's Python bindings (bind/python of a build)")
    args = parser.parse_args(argv)
    (_, case), = bench_scenes(["S2"])
    lo, hi = np.array(case["bounds"]["min"]), np.array(case["bounds"]["max"])
    cell = float((hi - lo).max()) / args.resolution
    node = sdf.load(case["scene"])
    exact_v, exact_f = exact_s2()
    exact_volume = volume(exact_v, exact_f)
    probes = surface_points(exact_v, exact_f, SURFACE_POINTS)
    runs = {e: (lambda e=e: (lambda m: (m.vertices, m.faces))(
        sdf.mesh(node, args.resolution, (lo, hi), extractor=e))) for e in ("marching_cubes", "dual")}
    if args.libfive:
        shape = libfive_s2(args.libfive)
        runs["libfive (dual contouring)"] = lambda: libfive_mesh(shape, lo, hi, args.resolution / float((hi - lo).max()))
    for run in runs.values():
        run()  # imports, compiled kernels
    print(f"S2 at {args.resolution}³ (cell {cell:.5f}); exact CSG: manifold3d, {SEGMENTS} segments, "
          f"volume {exact_volume:.6f}; median of {args.repeat}")
    print("| mesher | triangles | seconds | volume error | exact → mesh, 99.9th pct | max | crossing pairs |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, run in runs.items():
        seconds, (vertices, faces) = timed(args.repeat, run)
        error = (volume(vertices, faces) - exact_volume) / exact_volume * 100
        distance = np.sqrt(igl.point_mesh_squared_distance(probes, vertices, faces)[0]) / cell
        crossing = len(self_intersections(vertices, faces))
        print(f"| {name} | {len(faces):,} | {statistics.median(seconds):.3f} | {error:+.4f} % | "
              f"{np.percentile(distance, 99.9):.3f} cells | {distance.max():.3f} cells | {crossing:,} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
