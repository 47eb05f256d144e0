"""Sharp booleans built exactly by manifold3d (``booleans="exact"``), and the manifold3d adapter.

The children of every sharp boolean are meshed on the grid of the whole scene and combined by
manifold3d's mesh booleans, so intersection curves stay crisp instead of being rounded by the
grid; everything else is the field's own mesh. Remember manifold3d's level sets are positive
inside: meshes cross over as indexed triangles, never as fields.
"""

from __future__ import annotations

from collections.abc import Callable

import manifold3d
import numpy as np

from sdf import nodes as n
from sdf.eval.gradient import normals
from sdf.mesh.grid import Grid
from sdf.mesh.indexed import Mesh

BOOLEAN_TYPES = (n.Union, n.Intersection, n.Difference)
_OPS = {n.Union: manifold3d.OpType.Add, n.Intersection: manifold3d.OpType.Intersect,
        n.Difference: manifold3d.OpType.Subtract}
FieldMesher = Callable[[n.Node], Mesh]  # a node → its field's mesh on the scene's grid


def to_manifold(mesh: Mesh) -> manifold3d.Manifold:
    return mesh.to_manifold() if len(mesh.faces) else manifold3d.Manifold()


def from_manifold(manifold: manifold3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    out = manifold.to_mesh()
    return np.asarray(out.vert_properties[:, :3], dtype=np.float64), np.asarray(out.tri_verts, dtype=np.int64)


def combine(node: n.Node, parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    """manifold3d's boolean of the children's manifolds, as the node's type says."""
    op = next(op for kind, op in _OPS.items() if isinstance(node, kind))
    return manifold3d.Manifold.batch_boolean(parts, op)


def exact_manifold(node: n.Node, field_mesh: FieldMesher) -> manifold3d.Manifold:
    """Sharp booleans by manifold3d from their children; everything else from its field mesh."""
    if isinstance(node, BOOLEAN_TYPES) and node.smooth == 0:
        return combine(node, [exact_manifold(c, field_mesh) for c in node.children])
    return to_manifold(field_mesh(node))


def mesh_exact(node: n.Node, grid: Grid, field_mesh: FieldMesher) -> Mesh:
    """The mesh with sharp booleans built by manifold3d, so intersection curves stay crisp.

    Every part is meshed by ``field_mesh`` on ``grid``, the grid of the whole scene, so parts
    meet consistently; normals come from the scene's field gradient. The result is manifold by
    construction.
    """
    vertices, faces = from_manifold(exact_manifold(node, field_mesh))
    if len(faces) == 0:
        return Mesh.empty()
    return Mesh(vertices=vertices, faces=faces, normals=normals(node, vertices, grid.normal_eps))
