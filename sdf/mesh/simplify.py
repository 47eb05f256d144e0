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

LOCK_CELLS = 3.0  # faces within this many cells of a defect are kept out of the next try
TRIES = 4  # simplifications tried, each with more faces held, before the mesh is kept as it is


def simplified(vertices: np.ndarray, faces: np.ndarray, tolerance: float, step: float = 0.0):
    """(vertices, faces) simplified by manifold3d to ``tolerance`` (a length), or the input where
    the result would break a guarantee. manifold3d's collapses do cross faces now and then (18
    crossing pairs on S2 at 128³ and 0.05 cells): the faces within ``LOCK_CELLS`` cells (of
    ``step``) of each defect get face ids of their own, which manifold3d does not collapse across,
    and it is tried again."""
    import manifold3d
    from scipy.spatial import cKDTree

    if tolerance <= 0 or not len(faces):
        return vertices, faces
    vertices = np.ascontiguousarray(vertices, np.float64)
    face_id = np.zeros(len(faces), dtype=np.uint32)
    centres = None
    for _ in range(TRIES):
        source = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=vertices, face_id=face_id,
                                                       tri_verts=np.ascontiguousarray(faces, np.uint64)))
        out = source.simplify(tolerance).to_mesh64()
        v = np.asarray(out.vert_properties[:, :3], dtype=np.float64)
        f = np.asarray(out.tri_verts, dtype=np.int64)
        check = Mesh(vertices=v, faces=f, normals=np.zeros_like(v))
        if not len(f) or not check.is_closed():
            break
        bad = np.concatenate([self_intersections(v, f).ravel(), np.flatnonzero(_degenerate(v, f))])
        if not len(bad):
            return v, f
        centres = cKDTree(vertices[faces].mean(axis=1)) if centres is None else centres
        spots = v[f[np.unique(bad)]].mean(axis=1)
        near = centres.query_ball_point(spots, LOCK_CELLS * max(step, tolerance))
        near = np.unique(np.concatenate(near)).astype(np.int64)
        face_id[near] = face_id.max() + 1 + np.arange(len(near), dtype=np.uint32)
    logging.getLogger(__name__).warning("simplify %.3g broke a guarantee: the mesh is kept as it is",
                                        tolerance)
    return vertices, faces


def _degenerate(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Mesh.degenerate_faces' rule, per face: a repeated index or area ≤ 1e-14 · mean edge²."""
    e = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2)
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) / 2
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    return repeated | (area <= 1e-14 * float(e.mean()) ** 2)
