"""Lattices on grid samples: each axis value's sine and cosine taken once, not once per point.

On a mesher's grid (``sdf.eval.sampling``) a lattice's six trigonometric calls per point repeat
the same few hundred angles, one per axis value. Here numpy's own ``lattice_trig`` runs on each
axis's values alone, and one compiled pass finds each point's axis values (an index from the
coordinate, accepted only if the axis value there has the coordinate's exact bits) and combines
the looked-up sines and cosines with ``lattice_function``'s operations in its order and dtype —
so the values equal numpy's to the last bit (tests/test_lattice_kernels.py). A point off the grid
is marked and left to numpy.

Gradients (the normals at a mesh's vertices) are taken where two of a point's three coordinates
are usually axis values (a vertex on a grid edge): ``off_axes`` lists the coordinates that are
not, numpy takes their sines and cosines, and ``value_gradient`` combines both as
``sdf.eval.gradient``'s lattice rule does, in its order.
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
        out[i] = _field(kind, a, b, c, sx, cx, sy, cy, sz, cz, offset, denom, half_thickness, sheet)
    return missing


@kernel(inline="always")
def _field(kind, a, b, c, sx, cx, sy, cy, sz, cz, offset, denom, half_thickness, sheet):
    """The lattice's field at the axis values of indices a, b, c (``on_axes``' formula)."""
    if kind == 0:
        g = sx[a] * cy[b] + sy[b] * cz[c] + sz[c] * cx[a]
    elif kind == 1:
        g = cx[a] + cy[b] + cz[c]
    else:
        g = sx[a] * sy[b] * sz[c] + sx[a] * cy[b] * cz[c] + cx[a] * sy[b] * cz[c] + cx[a] * cy[b] * sz[c]
    f = (g - offset) / denom
    return abs(f) - half_thickness if sheet else f


@kernel
def off_axes(p, bits, x_bits, y_bits, z_bits, origin, inverse, index, off):
    """index[i, c]: the axis index of point i's coordinate c, or −1 − m where that coordinate is
    not an axis value and goes to off[m]. Returns how many went to ``off``."""
    m = 0
    for i in range(p.shape[0]):
        for c in range(3):
            axis = x_bits if c == 0 else (y_bits if c == 1 else z_bits)
            k = _index(bits[i, c], p[i, c], axis, origin[c], inverse[c])
            if k < 0:
                off[m] = p[i, c]
                k = -1 - m
                m += 1
            index[i, c] = k
    return m


@kernel(error_model="numpy")  # a division by 0 gives inf or NaN, as in numpy
def value_gradient(kind, index, sx, cx, sy, cy, sz, cz, off_sin, off_cos, offset, denom, scale,
                   half_thickness, sheet, value, grad):
    """value[i], grad[i]: ``sdf.eval.gradient._lattice`` at point i from its coordinates' sines
    and cosines (``off_axes``' index): g and ∇g (kind 0 gyroid, 1 Schwarz P, 2 diamond),
    f = (g − offset) / denom, ∇g / scale, and for a sheet |f| − thickness/2 with ∇ signed by f."""
    for i in range(index.shape[0]):  # each coordinate's from its axis's table (k ≥ 0) or the off list
        k, m, q = index[i, 0], index[i, 1], index[i, 2]  # (written out: a helper returning the
        a = sx[k] if k >= 0 else off_sin[-1 - k]         # pair ran 15× slower)
        ca = cx[k] if k >= 0 else off_cos[-1 - k]
        b = sy[m] if m >= 0 else off_sin[-1 - m]
        cb = cy[m] if m >= 0 else off_cos[-1 - m]
        c = sz[q] if q >= 0 else off_sin[-1 - q]
        cc = cz[q] if q >= 0 else off_cos[-1 - q]
        if kind == 0:
            g = a * cb + b * cc + c * ca
            gx, gy, gz = ca * cb - c * a, cb * cc - a * b, cc * ca - b * c
        elif kind == 1:
            g = ca + cb + cc
            gx, gy, gz = -a, -b, -c
        else:
            g = a * b * c + a * cb * cc + ca * b * cc + ca * cb * c
            gx = ca * b * c + ca * cb * cc - a * b * cc - a * cb * c
            gy = a * cb * c - a * b * cc + ca * cb * cc - ca * b * c
            gz = a * b * cc - a * cb * c - ca * b * c + ca * cb * cc
        f = (g - offset) / denom
        gx, gy, gz = gx / scale, gy / scale, gz / scale
        if sheet:
            sign = -1.0 if f < 0 else 1.0
            value[i] = abs(f) - half_thickness
            gx, gy, gz = gx * sign, gy * sign, gz * sign
        else:
            value[i] = f
        grad[i, 0], grad[i, 1], grad[i, 2] = gx, gy, gz
