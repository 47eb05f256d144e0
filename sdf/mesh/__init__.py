"""Polygonization: ``mesh(node, resolution, bounds, method)`` → an indexed, closed ``Mesh``.

The stages, each in its module: ``settings`` (``MeshSettings``, every knob), ``grid`` (bounds and
resolution → sample positions), ``dense`` or ``sparse`` + ``leaves`` (sampling, interval-pruned
blocks), ``cubes`` and ``extract`` (marching cubes per block, welding), ``exact`` (sharp booleans
by manifold3d), ``indexed`` (the ``Mesh`` type) and ``cluster`` (blocks on a Dask cluster).
Decimation and smoothing come after, from ``sdf.post``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from concurrent.futures import Executor

import numpy as np

from sdf import nodes as n
from sdf.eval.color import colors as field_colors
from sdf.eval.gradient import normals as field_normals
from sdf.eval.sampling import sampling
from sdf.mesh import redistance as _redistance  # noqa: F401 - registers its rules
from sdf.mesh.caps import capped, on_bounds
from sdf.mesh.dense import mesh_dense
from sdf.mesh.dual import dual_surface
from sdf.mesh.exact import mesh_exact
from sdf.mesh.grid import Grid, make_grid, mesh_bounds
from sdf.mesh.indexed import Mesh
from sdf.mesh.settings import BOOLEANS, METHODS, MeshSettings
from sdf.mesh.simplify import simplified
from sdf.mesh.sparse import SparseStats, mesh_sparse, parallel_threads

__all__ = ["BOOLEANS", "METHODS", "Mesh", "MeshSettings", "grid_for", "mesh", "mesh_with"]


def mesh(node: n.Node, resolution: int = 128, bounds=None, method: str = "auto", *,
         booleans: str = "field", decimate: float | None = None, smooth: int | None = None,
         extractor: str = "marching_cubes", simplify: float = 0.0, dtype=np.float64, progress=None,
         executor: Executor | None = None,
         stats: SparseStats | None = None) -> Mesh:
    """Polygonize ``node`` over ``bounds`` with ``resolution`` cells along the longest side.

    The keyword form of :func:`mesh_with`: the settings become one :class:`MeshSettings`.

    Parameters
    ----------
    node : sdf.Node
        The scene (``sdf.load`` gives one).
    resolution : int
        Cells along the longest side of the bounds, at least 2.
    bounds : dict or pair of vectors, optional
        ``{"min": [x, y, z], "max": [x, y, z]}``; by default the scene's own bounds plus 3.5 cells.
        The surface is capped where it leaves them.
    method : {"auto", "sparse", "dense"}
        ``"sparse"`` (and ``"auto"``) prunes by interval bounds and gives the same mesh as
        ``"dense"``, bit for bit.
    booleans : {"field", "exact"}
        ``"exact"`` builds sharp booleans with manifold3d (crisp intersection curves).
    decimate : float, optional
        Fraction of the triangles to keep, in (0, 1]; the mesh stays closed and of its volume.
    smooth : int, optional
        Taubin smoothing iterations before decimation.
    extractor : {"marching_cubes", "dual"}
        ``"dual"`` keeps sharp edges and corners (``sdf.mesh.dual``), never self-intersecting.
    simplify : float
        With ``"dual"``: a tolerance in cells; flat parts take few triangles (``sdf.mesh.simplify``).
    dtype : numpy dtype
        Precision of the samples (float64 by default).
    progress : callable, optional
        Called with the fraction of the work done.
    executor : concurrent.futures.Executor, optional
        Runs the sparse mesher's blocks (by default ``sdf.mesh.sparse.default_executor``).
    stats : SparseStats, optional
        Receives what the pruning saved.

    Returns
    -------
    Mesh
        Closed, outward-oriented, welded, without degenerate triangles, normals from the field
        gradient (or ``Mesh.empty()`` when the scene has no surface in the bounds).

    Raises
    ------
    ValueError
        A setting out of range (the message names it).
    sdf.SceneError
        The scene is unbounded and no ``bounds`` were given.

    Examples
    --------
    >>> from sdf.nodes import Sphere
    >>> m = mesh(Sphere(radius=1.0), resolution=32)
    >>> round(m.volume, 1), m.genus, m.is_closed()
    (4.2, 0, True)
    >>> mesh(Sphere(radius=1.0), resolution=32, method="dense").faces.shape == m.faces.shape
    True
    """
    settings = MeshSettings(resolution=resolution, bounds=bounds, method=method, booleans=booleans,
                            dtype=dtype, decimate=decimate, smooth=smooth, extractor=extractor,
                            simplify=simplify)
    return mesh_with(node, settings, progress=progress, executor=executor, stats=stats)


def grid_for(node: n.Node, settings: MeshSettings) -> Grid:
    """The sampling grid of ``settings`` for ``node`` (its bounds when the settings have none)."""
    return make_grid(*mesh_bounds(node, settings.resolution, settings.bounds), settings.resolution)


def mesh_with(node: n.Node, settings: MeshSettings, *, progress=None, executor: Executor | None = None,
              stats: SparseStats | None = None, on_extracted: Callable[[], None] | None = None,
              colors: bool = True) -> Mesh:
    """Polygonize ``node`` as ``settings`` say, then decimate and smooth (see :func:`mesh`).

    ``on_extracted`` is called between the extraction and the post-processing (the service
    times the two stages apart with it). ``colors=False`` leaves out the vertex colours (a mesh
    made only for its geometry: redistance's).

    >>> from sdf.nodes import Box
    >>> full = mesh_with(Box(size=(1.0, 1.0, 1.0)), MeshSettings(resolution=24))
    >>> half = mesh_with(Box(size=(1.0, 1.0, 1.0)), MeshSettings(resolution=24, decimate=0.5))
    >>> round(len(half.faces) / len(full.faces), 2), half.is_closed(), round(half.volume / full.volume, 6)
    (0.5, True, 1.0)
    """
    lo, hi = mesh_bounds(node, settings.resolution, settings.bounds)  # the scene's bounds: one walk
    grid = make_grid(lo, hi, settings.resolution)
    surface = capped(node, lo, hi)  # capped exactly at the bounds (SPEC 3)

    if settings.booleans == "exact":  # many parts: no single progress to report
        out = mesh_exact(surface, grid, lambda part: _extract(part, grid, settings, None, executor, stats))
    else:
        out = _extract(surface, grid, settings, progress, executor, stats)
    out = on_bounds(out, lo, hi, grid.step)
    if on_extracted is not None:
        on_extracted()
    if settings.post_processed and len(out.faces):
        from sdf.post import postprocess  # post-processing sits on top of the mesher

        # An exact-boolean mesh is not the field's zero set at its crisp edges: normals from the mesh.
        field = None if settings.booleans == "exact" else surface
        out = postprocess(out, settings.decimate, settings.smooth, node=field, eps=grid.normal_eps)
    return with_colors(out, node, parallel_threads(grid)) if colors else out


def with_colors(mesh: Mesh, node: n.Node, threads: int = 1) -> Mesh:
    """``mesh`` with the colours of ``node`` at its final vertices (SPEC §6.3), when the scene has
    any: after exact booleans, decimation and smoothing, so each keeps them (on ``threads``)."""
    colors = field_colors(node, mesh.vertices, threads=threads) if len(mesh.faces) else None
    return mesh if colors is None else dataclasses.replace(mesh, colors=colors)


def _extract(node: n.Node, grid: Grid, settings: MeshSettings, progress, executor, stats) -> Mesh:
    """The field's zero set on ``grid``, by the settings' method, with normals from the field."""
    dual = dual_surface(node, grid, settings, progress, executor) if settings.extractor == "dual" else None
    if dual is not None:
        (vertices, faces), normals = simplified(*dual, settings.simplify * grid.step, grid.step), None
    elif settings.method == "dense":
        vertices, faces, normals = mesh_dense(node, grid, settings.dtype, progress)
    else:
        vertices, faces, normals = mesh_sparse(node, grid, settings.dtype, progress, executor, stats)
    if len(faces) == 0:
        return Mesh.empty()
    if normals is None:
        with sampling(grid.axes()):  # marching cubes' vertices: two coordinates of three are axis values
            normals = field_normals(node, vertices, grid.normal_eps)
    return Mesh(vertices=vertices, faces=faces, normals=normals)
