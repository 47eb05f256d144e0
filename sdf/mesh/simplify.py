"""``simplify`` (SPEC 6.4): flat parts of a dual mesh in few triangles, within a tolerance in cells.

manifold3d's ``Manifold.simplify(tolerance)`` collapses edges where the surface moves by less than
the tolerance, keeps a subset of the vertices (so the dual extractor's vertices on sharp edges and
corners stay where they are) and returns a manifold. It is a well-kept library doing exactly this,
so it is used rather than a merge of octree cells written here. Its result is then held to every
guarantee of the dual mesh — closed, consistently oriented, no degenerate face and no two faces
crossing (sdf.mesh.crossing, exactly) — or the unsimplified mesh is kept.
"""

from __future__ import annotations

import logging

import numpy as np

from sdf.mesh.crossing import self_intersections
from sdf.mesh.indexed import Mesh


def simplified(vertices: np.ndarray, faces: np.ndarray, tolerance: float):
    """(vertices, faces) simplified by manifold3d to ``tolerance`` (a length), or the input where
    the result would break a guarantee."""
    import manifold3d

    if tolerance <= 0 or not len(faces):
        return vertices, faces
    source = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(vertices, np.float64),
                                                   tri_verts=np.ascontiguousarray(faces, np.uint64)))
    out = source.simplify(tolerance).to_mesh64()
    v = np.asarray(out.vert_properties[:, :3], dtype=np.float64)
    f = np.asarray(out.tri_verts, dtype=np.int64)
    check = Mesh(vertices=v, faces=f, normals=np.zeros_like(v))
    if (len(f) and check.is_closed() and check.degenerate_faces() == 0
            and not len(self_intersections(v, f))):
        return v, f
    logging.getLogger(__name__).warning("simplify %.3g broke a guarantee: the mesh is kept as it is", tolerance)
    return vertices, faces
