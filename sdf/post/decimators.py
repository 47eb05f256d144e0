"""Decimation that keeps the mesh closed, manifold and of the same topology.

The decimators, tried in turn until one's result passes :func:`sound`:

1. pymeshlab's quadric edge collapse (VCG) with ``preservetopology``: it refuses every collapse
   that would change the topology, so it reaches the target on thin parts, handles and many
   components alike (measured on every example and benchmark scene: closed, same genus and
   components, exactly the target count);
2. fast-simplification (Fast-Quadric-Mesh-Simplification): fast, but without a link-condition
   test it sometimes pinches handles into non-manifold edges, which :func:`sound` rejects;
3. manifold3d's ``simplify``, whose output is always manifold but cannot be steered to a
   triangle count (it stops where its tolerance says), at a tolerance of one mean edge length.

If none passes, the input is returned unchanged: never a broken mesh.
"""

from __future__ import annotations

import logging

import numpy as np

from sdf.mesh.indexed import Mesh

log = logging.getLogger(__name__)


def _pymeshlab(vertices, faces, target):
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertices, faces))
    meshes.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target), preservetopology=True, preservenormal=True, optimalplacement=True)
    out = meshes.current_mesh()
    return out.vertex_matrix(), out.face_matrix()


def _fast_simplification(vertices, faces, target):
    import fast_simplification

    return fast_simplification.simplify(vertices, faces, target_reduction=1.0 - target / len(faces))


def _manifold3d(vertices, faces, target):
    edges = vertices[faces[:, [1, 2, 0]]] - vertices[faces]
    solid = Mesh(vertices, faces, vertices).to_manifold()
    out = solid.simplify(float(np.linalg.norm(edges, axis=2).mean())).to_mesh()
    return out.vert_properties[:, :3], out.tri_verts


DECIMATORS = {"pymeshlab": _pymeshlab, "fast-simplification": _fast_simplification,
              "manifold3d": _manifold3d}


def sound(mesh: Mesh, like: Mesh) -> bool:
    """Closed, consistently oriented, accepted by manifold3d, of the same genus and components
    as ``like``, with outward (positive) volume and no degenerate triangle."""
    if len(mesh.faces) < 4 or not mesh.is_closed() or mesh.volume <= 0 or mesh.degenerate_faces():
        return False
    if (mesh.genus, mesh.components) != (like.genus, like.components):
        return False
    try:
        mesh.check_manifold3d()
    except ValueError:
        return False
    return True


def _compact(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Drops vertices that no face uses (and renumbers the faces)."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    used, inverse = np.unique(faces, return_inverse=True)
    return np.asarray(vertices, dtype=np.float64)[used], inverse.reshape(-1, 3)


def collapse(mesh: Mesh, target: int) -> tuple[Mesh, str]:
    """The mesh decimated to about ``target`` triangles by the first decimator whose result is
    sound, and that decimator's name (``"none"``: no decimator gave a sound mesh)."""
    for name, decimator in DECIMATORS.items():
        try:
            vertices, faces = _compact(*decimator(mesh.vertices, mesh.faces, target))
        except ImportError:
            continue
        except Exception as exc:  # noqa: BLE001 - a decimator's failure is a reason to try the next
            log.warning("decimator %s failed: %s", name, exc)
            continue
        candidate = Mesh(vertices, faces, np.zeros_like(vertices))
        if sound(candidate, mesh):
            return candidate, name
        log.info("decimator %s broke the mesh; trying the next", name)
    return mesh, "none"
