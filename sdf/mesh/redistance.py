"""``redistance``: the Euclidean distance to a child's surface, from the child's own mesh.

The child is meshed once per process at the node's resolution over the child's bounds (closed by
construction: capped at the bounds), and the node's field is that mesh's signed distance
(``sdf.eval.triangles``): a true distance, slope 1, with the mesh's sound intervals and analytic
gradients. Its error against the child's exact surface is the mesh's: marching cubes puts its
vertices on the surface's crossings of the grid edges, so the mesh lies within a fraction of a
cell of the surface (chords sag by h²/8r on a curve of radius r; caps cut at the bounds),
and the distance is within that of the exact distance everywhere.

The rules live here, not in ``sdf.eval``, because they need the mesher; they are registered with
the evaluators when ``sdf.mesh`` is imported (``import sdf`` does).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict

import numpy as np

from sdf import nodes as n
from sdf.eval.bounds import bounds
from sdf.eval.gradient import _vg
from sdf.eval.interval import _interval
from sdf.eval.point import field
from sdf.eval.slope import lipschitz
from sdf.mesh.grid import Grid, make_grid, mesh_bounds

CACHE_SURFACES = 8  # child meshes a process keeps by content key (least recently used go)
_BY_KEY: OrderedDict[str, n.TriangleMesh] = OrderedDict()
_BY_NODE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # nodes made without a key
_LOCK = threading.Lock()


def _grid(node: n.Redistance) -> Grid:
    return make_grid(*mesh_bounds(node.child, node.resolution), node.resolution)


def surface(node: n.Redistance) -> n.TriangleMesh:
    """The child's mesh as a triangle field, made once per process (by content key)."""
    with _LOCK:
        found = _BY_KEY.get(node.key) if node.key else _BY_NODE.get(node)
        if found is not None:
            if node.key:
                _BY_KEY.move_to_end(node.key)
            return found
    from sdf.mesh import MeshSettings, mesh_with  # the package imports this module

    mesh = mesh_with(node.child, MeshSettings(resolution=node.resolution), colors=False)  # on _grid(node)
    if len(mesh.faces) == 0:
        raise ValueError("redistance: the child has no surface inside its bounds at resolution "
                         f"{node.resolution}")
    made = n.TriangleMesh.of(mesh.vertices, mesh.faces)
    with _LOCK:
        if node.key:
            _BY_KEY[node.key] = made
            while len(_BY_KEY) > CACHE_SURFACES:
                _BY_KEY.popitem(last=False)
        else:
            _BY_NODE[node] = made
    return made


@field.register
def _field(node: n.Redistance, p):
    return field(surface(node), p)


@_vg.register
def _value_gradient(node: n.Redistance, p, eps):
    return _vg(surface(node), p, eps)


@_interval.register
def _interval_rule(node: n.Redistance, center, half):
    return _interval(surface(node), center, half)


@bounds.register
def _bounds(node: n.Redistance, pad: float = 0.0):
    """The child's meshing grid with its pad layer (the mesh lies inside it), grown by ``pad``:
    {f ≤ pad} is the mesh's inside and the points within ``pad`` of it. Needs no meshing."""
    if bounds(node.child) is None:
        return None
    grid = _grid(node)
    lo = np.asarray(grid.origin) - grid.step
    hi = np.asarray(grid.origin) + grid.step * np.asarray(grid.samples)
    return lo - max(pad, 0.0), hi + max(pad, 0.0)


@lipschitz.register
def _slope(node: n.Redistance):
    return 1.0  # the distance to a closed mesh
