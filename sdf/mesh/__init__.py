"""Polygonization: ``mesh(node, resolution, bounds, method)`` → an indexed, closed ``Mesh``."""

from __future__ import annotations

import numpy as np

from sdf import nodes as n
from sdf.eval.gradient import normals as field_normals
from sdf.mesh.dense import mesh_dense
from sdf.mesh.grid import make_grid, mesh_bounds
from sdf.mesh.indexed import Mesh
from sdf.mesh.sparse import SparseStats, mesh_sparse
from sdf.post import check_options, postprocess

METHODS = ("auto", "dense", "sparse")


def _check(resolution: int, method: str) -> None:
    if not isinstance(resolution, (int, np.integer)) or resolution < 2:
        raise ValueError(f"resolution must be an integer ≥ 2, got {resolution!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")


def mesh(node: n.Node, resolution: int = 128, bounds=None, method: str = "auto",
         progress=None, dtype=np.float64, executor=None, stats: SparseStats | None = None,
         decimate: float | None = None, smooth: int | None = None) -> Mesh:
    """Polygonize ``node`` over ``bounds`` with ``resolution`` cells along the longest side.

    The mesh is closed (capped at the bounds), outward-oriented, welded, without degenerate
    triangles, with normals from the field gradient. ``progress`` is called with the fraction of
    the work done. ``"sparse"`` (and ``"auto"``) prunes by interval bounds and gives the same
    mesh as ``"dense"``; its blocks run on ``executor`` (by default forked worker processes for
    big grids of big trees, threads otherwise: ``sdf.mesh.sparse.default_executor``), and
    ``stats`` (a SparseStats) receives what the pruning saved. ``smooth`` (Taubin iterations)
    and ``decimate`` (fraction of triangles to keep, in (0, 1]) post-process the mesh with
    :func:`sdf.post.postprocess`: it stays closed, manifold and of the same volume.

    >>> from sdf.nodes import Sphere
    >>> m = mesh(Sphere(radius=1.0), resolution=32)
    >>> round(m.volume, 1)
    4.2
    """
    _check(resolution, method)
    check_options(decimate, smooth)
    lo, hi = mesh_bounds(node, int(resolution), bounds)
    grid = make_grid(lo, hi, int(resolution))
    if method == "dense":
        vertices, faces, normals = mesh_dense(node, grid, dtype, progress)
    else:
        vertices, faces, normals = mesh_sparse(node, grid, dtype, progress, executor, stats)
    if len(faces) == 0:
        return Mesh.empty()
    if normals is None:
        normals = field_normals(node, vertices, grid.normal_eps)
    out = Mesh(vertices=vertices, faces=faces, normals=normals)
    if decimate or smooth:
        out = postprocess(out, decimate, smooth, node=node, eps=grid.normal_eps)
    return out
