"""Lattices on grid samples: each axis value's sine and cosine taken once, not once per point.

On a mesher's grid (``sdf.eval.sampling``) a lattice's six trigonometric calls per point repeat
the same few hundred angles, one per axis value. Here numpy's own ``lattice_trig`` runs on each
axis's values alone, and one compiled pass finds each point's axis values (an index from the
coordinate, accepted only if the axis value there has the coordinate's exact bits) and combines
the looked-up sines and cosines with ``lattice_function``'s operations in its order and dtype —
so the values equal numpy's to the last bit (tests/test_lattice_kernels.py). A point off the grid
is marked and left to numpy.
"""

from __future__ import annotations

from sdf.jit import kernel


@kernel
def _index(bits, a, axis_bits, origin, inverse):
    """The index k of the axis value whose bits are ``bits`` (the coordinate ``a``), or −1."""
    n = axis_bits.shape[0]
    k = int((a - origin) * inverse + 0.5)
    if k < 0 or k >= n:
        return -1
    if axis_bits[k] == bits:
        return k
    for j in (k - 1, k + 1):  # the rounding of (a − origin)·inverse can land one off
        if 0 <= j < n and axis_bits[j] == bits:
            return j
    return -1


@kernel
def on_axes(kind, p, bits, x_bits, y_bits, z_bits, origin, inverse, sx, cx, sy, cy, sz, cz, offset,
            denom, half_thickness, sheet, out, missed):
    """out[i]: the lattice's field at point i from its axes' sines and cosines — g as
    ``lattice_function`` sums it (kind 0 gyroid, 1 Schwarz P, 2 diamond), (g − offset) / denom,
    and |f| − thickness/2 for a sheet. Returns how many points are not on the axes; their
    indices go to ``missed`` (their ``out`` is left unwritten)."""
    missing = 0
    for i in range(p.shape[0]):
        a = _index(bits[i, 0], p[i, 0], x_bits, origin[0], inverse[0])
        b = _index(bits[i, 1], p[i, 1], y_bits, origin[1], inverse[1])
        c = _index(bits[i, 2], p[i, 2], z_bits, origin[2], inverse[2])
        if a < 0 or b < 0 or c < 0:
            missed[missing] = i
            missing += 1
            continue
        if kind == 0:
            g = sx[a] * cy[b] + sy[b] * cz[c] + sz[c] * cx[a]
        elif kind == 1:
            g = cx[a] + cy[b] + cz[c]
        else:
            g = sx[a] * sy[b] * sz[c] + sx[a] * cy[b] * cz[c] + cx[a] * sy[b] * cz[c] + cx[a] * cy[b] * sz[c]
        f = (g - offset) / denom
        out[i] = abs(f) - half_thickness if sheet else f
    return missing
