"""Taubin smoothing (VTK's windowed-sinc filter through pyvista), moving vertices only.

The filter is a low-pass filter on the surface: it removes the stair-step ripple of marching
cubes without the shrinking of plain Laplacian smoothing. It never changes the connectivity, so a
closed, manifold mesh stays so; what shrinking is left is undone by ``restore_volume``.
"""

from __future__ import annotations

import numpy as np

PASS_BAND = 0.1  # the filter's pass band (0..2; lower smooths more): pyvista's default


def taubin(vertices: np.ndarray, faces: np.ndarray, iterations: int) -> np.ndarray:
    """Smoothed vertex positions (same order, same faces)."""
    import pyvista

    poly = pyvista.PolyData.from_regular_faces(np.asarray(vertices, dtype=np.float64), faces)
    out = poly.smooth_taubin(n_iter=int(iterations), pass_band=PASS_BAND, boundary_smoothing=False,
                             normalize_coordinates=True)
    if out.n_points != len(vertices) or not np.array_equal(out.regular_faces, faces):
        raise ValueError("Taubin smoothing changed the mesh's connectivity")  # not seen; guarded
    return np.asarray(out.points, dtype=np.float64)
