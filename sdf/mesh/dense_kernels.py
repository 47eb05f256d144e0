"""Compiled plumbing of ``sdf.mesh.dense`` (``sdf.jit``): slab points and the store of a slab's
values, nudged, into the padded grid, to the bits of the numpy code (which stays the reference)."""

from __future__ import annotations

from sdf.jit import kernel


@kernel
def slab_points(points, ax0, ax1, zs):
    """``sample_grid``'s points of one slab, z slowest, then x, then y (cast to ``points``'
    dtype)."""
    nx, ny = len(ax0) - 2, len(ax1) - 2
    p = 0
    for kz in range(len(zs)):
        for i in range(nx):
            for j in range(ny):
                points[p, 0], points[p, 1], points[p, 2] = ax0[1 + i], ax1[1 + j], zs[kz]
                p += 1


@kernel
def store_slab(values, slab, k0, band):
    """values[1 + i, 1 + j, 1 + k0 + kz] = slab[kz·nx·ny + i·ny + j], cast to the grid's dtype,
    then nudged as ``nudge_zeros`` nudges it (|v| < band → band)."""
    nx, ny = values.shape[0] - 2, values.shape[1] - 2
    p = 0
    for kz in range(len(slab) // (nx * ny)):
        for i in range(nx):
            for j in range(ny):
                values[1 + i, 1 + j, 1 + k0 + kz] = slab[p]
                if abs(values[1 + i, 1 + j, 1 + k0 + kz]) < band:
                    values[1 + i, 1 + j, 1 + k0 + kz] = band
                p += 1
