"""Mesh post-processing: decimation and smoothing that keep a mesh closed, manifold and of its
volume, and recompute its normals (from the field when the node is at hand).

>>> import sdf
>>> from sdf.post import decimate
>>> m = sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), resolution=32)
>>> d = decimate(m, 0.1)
>>> d.is_closed(), abs(d.volume / m.volume - 1) < 1e-6, abs(len(d.faces) / len(m.faces) - 0.1) < 0.01
(True, True, True)
"""

from __future__ import annotations

from sdf.eval.gradient import normals as field_normals
from sdf.mesh.indexed import Mesh
from sdf.mesh.settings import check_decimate, check_smooth
from sdf.post.decimators import collapse, sound
from sdf.post.smoothing import taubin
from sdf.post.volume import restore_volume, vertex_normals

__all__ = ["check_options", "decimate", "postprocess", "smooth"]

MIN_TRIANGLES = 4  # the smallest closed mesh (a tetrahedron) per component


def check_options(decimate: float | None, smooth: int | None) -> None:
    """``ValueError`` naming the bad value unless 0 < decimate ≤ 1 and smooth is an integer ≥ 0."""
    check_decimate(decimate)
    check_smooth(smooth)


def _normals(vertices, faces, node, eps):
    if node is None:
        return vertex_normals(vertices, faces)
    return field_normals(node, vertices, eps)


def decimate(mesh: Mesh, fraction: float, node=None, eps: float | None = None) -> Mesh:
    """About ``fraction`` of the triangles, still closed, manifold, of the same genus and
    components, and of the input's volume.

    The quadric collapse places vertices close to the input surface (a Newton step back onto the
    field's zero set was tried and made the surface deviate more, not less); the volume lost to
    the coarser chords is then given back by ``restore_volume``. With the ``node`` the mesh was
    made from, normals come from its gradient (central differences of step ``eps``), otherwise
    from the mesh. A fraction of 1 returns ``mesh`` as is.
    """
    check_options(fraction, None)
    if fraction >= 1 or len(mesh.faces) == 0:
        return mesh
    target = max(int(round(fraction * len(mesh.faces))), MIN_TRIANGLES * max(mesh.components, 1))
    if target >= len(mesh.faces):
        return mesh
    reduced, _ = collapse(mesh, target)
    if reduced is mesh:
        return mesh
    faces = reduced.faces
    vertices = restore_volume(reduced.vertices, faces, mesh.volume)
    return Mesh(vertices, faces, _normals(vertices, faces, node, eps or 1e-4))


def smooth(mesh: Mesh, iterations: int) -> Mesh:
    """Taubin-smoothed for ``iterations``, its volume restored to the input's, normals from the
    smoothed mesh (the surface has left the field's zero set). 0 iterations returns ``mesh``, and
    so would a result that is not sound (never seen: the filter only moves vertices)."""
    check_options(None, iterations)
    if iterations == 0 or len(mesh.faces) == 0:
        return mesh
    vertices = restore_volume(taubin(mesh.vertices, mesh.faces, iterations), mesh.faces, mesh.volume)
    out = Mesh(vertices, mesh.faces, vertex_normals(vertices, mesh.faces))
    return out if sound(out, mesh) else mesh


_decimate, _smooth = decimate, smooth  # postprocess's keywords shadow the functions


def postprocess(mesh: Mesh, decimate: float | None = None, smooth: int | None = None, node=None,
                eps: float | None = None) -> Mesh:
    """``smooth`` then ``decimate`` (smoothing the dense mesh works better than the coarse one).

    The field's ``node`` gives the normals only when nothing was smoothed (smoothing moves the
    surface off the field's zero set)."""
    check_options(decimate, smooth)
    out = _smooth(mesh, smooth) if smooth else mesh
    if decimate is not None and decimate < 1:
        out = _decimate(out, decimate, node=None if smooth else node, eps=eps)
    return out
