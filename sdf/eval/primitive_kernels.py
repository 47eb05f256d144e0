"""Compiled boxes, cylinders and rigid transforms (sdf.jit), numpy's operations point by point.

Each kernel performs ``sdf.eval.point``'s numpy formula for one point, in the same order and the
points' dtype; ``_max`` and ``_min`` are numpy's ``maximum`` and ``minimum`` exactly (a NaN
wins; of two equal values, signed zeros included, the second), so the values agree to the last
bit (tests/test_primitive_kernels.py). The parameters come as arrays in the points' dtype, made
by the same numpy operations the reference performs on them.
"""

from __future__ import annotations

import math

from sdf.jit import kernel


@kernel(inline="always")
def _max(a, b):
    return a if (a > b or a != a) else b


@kernel(inline="always")
def _min(a, b):
    return a if (a < b or a != a) else b


@kernel(inline="always")
def box_at(x, y, z, cx, cy, cz, hx, hy, hz, rounding, zero):
    """The rounded box's field at one point: q = |p − c| − half, |max(q, 0)| + min(max q, 0) − r."""
    qx = abs(x - cx) - hx
    qy = abs(y - cy) - hy
    qz = abs(z - cz) - hz
    ox, oy, oz = _max(qx, zero), _max(qy, zero), _max(qz, zero)
    inside = _min(_max(_max(qx, qy), qz), zero)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + inside - rounding


@kernel
def box(p, centre, half, rounding, zero, out):
    """out[i] = ``box_at`` point i."""
    for i in range(p.shape[0]):
        out[i] = box_at(p[i, 0], p[i, 1], p[i, 2], centre[0], centre[1], centre[2], half[0], half[1], half[2],
                        rounding, zero)


@kernel(inline="always")
def cylinder_at(x, y, z, cx, cy, cz, radius, half_height, zero):
    """The capped cylinder's field (axis z) at one point, as ``_cylinder`` computes it."""
    qx, qy, qz = x - cx, y - cy, z - cz
    dx = math.sqrt(qx * qx + qy * qy) - radius
    dz = abs(qz) - half_height
    ex, ez = _max(dx, zero), _max(dz, zero)
    return _min(_max(dx, dz), zero) + math.sqrt(ex * ex + ez * ez)


@kernel
def cylinder(p, centre, radius, half_height, zero, out):
    """out[i] = ``cylinder_at`` point i."""
    for i in range(p.shape[0]):
        out[i] = cylinder_at(p[i, 0], p[i, 1], p[i, 2], centre[0], centre[1], centre[2], radius, half_height, zero)


@kernel
def rigid(p, translate, r, out):
    """out[i] = Rᵀ (p − t), written out as ``transform_points`` writes it."""
    for i in range(p.shape[0]):
        x, y, z = p[i, 0] - translate[0], p[i, 1] - translate[1], p[i, 2] - translate[2]
        out[i, 0] = r[0, 0] * x + r[1, 0] * y + r[2, 0] * z
        out[i, 1] = r[0, 1] * x + r[1, 1] * y + r[2, 1] * z
        out[i, 2] = r[0, 2] * x + r[1, 2] * y + r[2, 2] * z


@kernel
def well_inside(vertices, lo, hi, tol):
    """Whether ``snap`` would change nothing: every coordinate more than ``tol`` from both
    planes (``snap``'s own test) and between them; False at the first that is not (or a NaN)."""
    for i in range(vertices.shape[0]):
        for a in range(3):
            x = vertices[i, a]
            if not (abs(x - lo[a]) > tol and abs(x - hi[a]) > tol and lo[a] <= x <= hi[a]):
                return False
    return True


@kernel
def snap(vertices, lo, hi, tol):
    """``sdf.mesh.caps.snap_to_bounds`` in one pass (in place): coordinates within ``tol`` of a
    bounds plane put on it, then clipped as np.clip does (numpy's maximum, then minimum)."""
    for i in range(vertices.shape[0]):
        for a in range(3):
            x = vertices[i, a]
            if abs(x - lo[a]) <= tol:
                x = lo[a]
            if abs(x - hi[a]) <= tol:
                x = hi[a]
            vertices[i, a] = _min(_max(x, lo[a]), hi[a])
