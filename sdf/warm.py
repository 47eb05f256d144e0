"""Every compiled kernel loaded (or compiled, the first time) before the first real request.

``warm()`` meshes a small scene through every path that runs kernels — both extractors, both
sample dtypes, sparse and dense, dual's simplify — so numba's dispatchers hold machine code for the argument types
that real meshes use. The service calls it once in the fork server its workers come from (so
each worker inherits loaded kernels), and the Docker image's build runs ``python -m sdf warm`` to
leave the compiled cache in the image (sdf/jit.py: ``SDF_JIT_SEED``). Without numba, or with
``SDF_JIT=0``, it only imports and runs the numpy paths once.
"""

from __future__ import annotations

import time

import numpy as np

from sdf.scene import load

SCENE = {"type": "difference", "children": [
    {"type": "box", "size": [1.2, 1.0, 0.8]},
    {"type": "transform", "rotate": {"euler": [90, 0, 0]}, "child": {"type": "cylinder", "radius": 0.1, "height": 2.0}},
    {"type": "union", "smooth": 0.1, "children": [  # all spheres: the fused union
        {"type": "sphere", "radius": 0.45, "center": [0.3, 0.1, 0.0]},
        {"type": "sphere", "radius": 0.2, "center": [0.5, 0.3, 0.2]}]},
    {"type": "union", "children": [  # all capsules
        {"type": "capsule", "a": [-0.5, -0.2, 0.0], "b": [0.5, 0.3, 0.1], "radius": 0.15},
        {"type": "capsule", "a": [-0.5, 0.2, 0.0], "b": [0.5, -0.3, 0.1], "radius": 0.1}]},
    {"type": "blend", "children": [  # a long curve (its segment index) and a lattice
        {"type": "skeleton", "shape": "catmull_rom", "radius": 0.1,
         "points": [[0.0, 0.0, -0.3], [0.2, 0.1, 0.0], [0.0, 0.3, 0.3], [-0.2, 0.1, 0.35]]},
        {"type": "gyroid", "period": 0.5, "thickness": 0.05},
        {"type": "skeleton", "shape": "point", "points": [[-0.3, 0.0, 0.0]], "radius": 0.12}]},
    {"type": "blend", "children": [  # short skeletons only: the fused blend
        {"type": "skeleton", "shape": "point", "points": [[0.0, -0.4, 0.0]], "radius": 0.1},
        {"type": "skeleton", "shape": "segment", "points": [[0.0, -0.4, 0.0], [0.2, -0.4, 0.2]],
         "radius": 0.08}]}]}
RESOLUTION = 12
SPHERES = {"type": "union", "children": [  # a root union of spheres: its compiled pruning bounds
    {"type": "sphere", "radius": 0.5, "center": [-0.3, 0.0, 0.0]},
    {"type": "sphere", "radius": 0.4, "center": [0.4, 0.1, 0.0]}]}
CSG = {"type": "difference", "children": [  # every node on a tape (sdf.eval.tape): its kernels
    {"type": "intersection", "children": [{"type": "box", "size": [1.2, 1.2, 1.2]}, {"type": "sphere", "radius": 0.8}]},
    {"type": "transform", "rotate": {"euler": [0, 90, 0]}, "child": {"type": "cylinder", "radius": 0.3, "height": 2.0}}]}
SCAN = {"type": "shell", "thickness": 0.05, "child": {  # a mesh node: its closest-point search and signs
    "type": "mesh", "vertices": [[-0.5, -0.5, -0.5], [0.6, -0.4, -0.5], [-0.4, 0.6, -0.5], [-0.5, -0.4, 0.6]],
    "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]}}
LATTICE = {"type": "intersection", "children": [  # dual's undo loop runs several rounds on it
    {"type": "gyroid", "period": 0.7, "thickness": 0.07}, {"type": "sphere", "radius": 1.0}]}


def warm() -> float:
    """Runs every kernel path once on a small mesh; returns the seconds it took."""
    from sdf.mesh import mesh

    start = time.perf_counter()
    node, spheres, csg = load(SCENE), load(SPHERES), load(CSG)
    for dtype in (np.float64, np.float32):
        for method in ("sparse", "dense"):
            mesh(node, RESOLUTION, method=method, dtype=dtype)
            mesh(csg, RESOLUTION, method=method, dtype=dtype)
        mesh(node, RESOLUTION, extractor="dual", dtype=dtype)
        mesh(spheres, RESOLUTION, dtype=dtype)
    mesh(load(SCAN), RESOLUTION)
    lattice = mesh(load(LATTICE), 2 * RESOLUTION, extractor="dual")
    mesh(load(LATTICE), 4 * RESOLUTION)  # fine enough that inner leaves prune the sphere: a lattice group
    mesh(csg, 2 * RESOLUTION, extractor="dual", simplify=0.1)  # manifold3d's result checked for crossings
    _ = (lattice.volume, lattice.area)  # the face measures every service answer reports
    return time.perf_counter() - start
