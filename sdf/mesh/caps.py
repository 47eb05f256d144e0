"""Caps exactly at the bounds (SPEC 3): a surface that leaves the bounds is closed on their planes.

The mesher samples ``max(f, box)``, the scene intersected with the signed distance of the
bounds' box, whenever the scene's own conservative bounds are not strictly inside them. The cap
then lies on the planes (the box's field is linear across them, so marching cubes' linear
interpolation puts every cap vertex on its plane up to rounding), no vertex can lie outside (an
edge is outside only where the box's field is positive at both ends), the field's gradient on the
cap is the plane's outward normal, and tiles meshed side by side meet on their common plane
instead of overlapping. ``snap_to_bounds`` then removes the rounding: coordinates within
``SNAP_CELLS`` of a plane (the zero nudge moves a sample on the plane by 0.001 cells) go onto it,
and every vertex is clamped into the box. Both are per node and per vertex, so sparse and dense
meshes stay identical.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sdf import nodes as n
from sdf.eval import primitive_kernels
from sdf.eval.bounds import bounds as node_bounds
from sdf.jit import ENABLED as JIT
from sdf.mesh.extract import ZERO_BAND
from sdf.mesh.indexed import Mesh

SNAP_CELLS = 2 * ZERO_BAND  # coordinates this close to a bounds plane (in cells) are put on it


def capped(node: n.Node, lo: np.ndarray, hi: np.ndarray) -> n.Node:
    """``node`` intersected with the box [lo, hi], or ``node`` itself when its own bounds lie
    strictly inside the box (no surface can reach the planes: nothing to cap)."""
    own = node_bounds(node)
    if own is not None and np.all(np.asarray(own[0]) > lo) and np.all(np.asarray(own[1]) < hi):
        return node
    box = n.Box(size=tuple(float(x) for x in hi - lo), center=tuple(float(x) for x in (lo + hi) / 2))
    return n.Intersection(children=(node, box))


def snap_to_bounds(vertices: np.ndarray, lo: np.ndarray, hi: np.ndarray, step: float) -> np.ndarray:
    """Vertices (in place) with coordinates near a bounds plane put on it, all clamped inside."""
    tol = SNAP_CELLS * step
    if JIT and vertices.flags.c_contiguous and vertices.dtype == np.float64:
        primitive_kernels.snap(vertices, np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64),
                               float(tol))
        return vertices
    for a in range(3):
        x = vertices[:, a]
        x[np.abs(x - lo[a]) <= tol] = lo[a]
        x[np.abs(x - hi[a]) <= tol] = hi[a]
        np.clip(x, lo[a], hi[a], out=x)
    return vertices


def _well_inside(vertices: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> bool:
    """Whether no coordinate lies within ``tol`` of a bounds plane or beyond it (nor is NaN)."""
    if JIT and vertices.flags.c_contiguous and vertices.dtype == np.float64:
        return bool(primitive_kernels.well_inside(vertices, lo, hi, float(tol)))
    return bool(np.all((np.abs(vertices - lo) > tol) & (np.abs(vertices - hi) > tol) & (vertices >= lo)
                       & (vertices <= hi)))


def on_bounds(mesh: Mesh, lo: np.ndarray, hi: np.ndarray, step: float) -> Mesh:
    """``mesh`` with its vertices snapped onto the bounds' planes and clamped inside them; the
    mesh itself where no vertex is within the snap's reach of a plane or beyond one (most scenes:
    one read-only pass instead of a copy and a pass, 11 → 2 ms on S4's 790k vertices)."""
    if not len(mesh.faces):
        return mesh
    if _well_inside(mesh.vertices, np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64),
                    SNAP_CELLS * step):
        return mesh
    return dataclasses.replace(mesh, vertices=snap_to_bounds(mesh.vertices.copy(), lo, hi, step))
