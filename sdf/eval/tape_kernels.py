"""The tape interpreter (sdf.jit): a whole tree's field, and its gradient, in one compiled pass.

``sdf.eval.tape`` flattens a tree of the node types below into instructions, children before
parents. These kernels take the points ``BLOCK`` at a time and run each instruction over the whole
block, every node's values (and gradients) in a row of a scratch array: one specialised loop per
instruction and block, where numpy makes a call and a temporary per operation. (Point by point,
the dispatch cost five times the arithmetic.)

Every instruction performs exactly the operations of the node's numpy reference (``sdf.eval.point``
for values, in the points' dtype; ``sdf.eval.gradient`` for gradients, in float64), in the same
order, with numpy's ``maximum``/``minimum`` semantics (``_max``/``_min``), so the results agree to
the last bit (tests/test_tape.py). The constants come in ``params`` in the values' dtype, made by
the same numpy operations the reference performs on them; ``params[0:4]`` are 0, 1, inf and -1.

An instruction is a row of ``ops``: (opcode, destination, a, b, c, parameter offset). Scratch:
values V (slots, BLOCK), gradients G (slots, 3, BLOCK), point frames F (frames, 3, BLOCK); frame 0
is the points themselves. External leaves' values X (inputs, N), gradients XG (inputs, N, 3) and
box bounds XLO, XHI (inputs, M) come in whole, computed by their own evaluators at frame 0.
"""

from __future__ import annotations

import math

import numpy as np

from sdf.eval.batch_kernels import _capsule, _sphere, _unit_vector
from sdf.eval.primitive_kernels import _max, _min, box_at, cylinder_at
from sdf.jit import kernel

BLOCK = 128  # points per block: the scratch rows stay in the L1 cache
SPHERE, CAPSULE, BOX, CYLINDER, TORUS, PLANE = 0, 1, 2, 3, 4, 5  # (slot, frame, row or params)
ENTER_TRANSFORM, LEAVE_TRANSFORM, ENTER_MIRROR, LEAVE_MIRROR = 6, 7, 8, 9
BOOLEAN, COMPLEMENT, OFFSET, SHELL, MORPH = 10, 11, 12, 13, 14
EXTERNAL = 15  # (slot, input row): a leaf evaluated outside the tape (a lattice), its values passed in
GRADED_SHEET = 16  # (slot, network, map, -, constants a, b − a, u, v − u, v, (v − u)/(b − a), slack): float64
UNION, INTERSECTION, DIFFERENCE = 0, 1, 2  # a BOOLEAN's kind (column c)
ROTATED, SCALED = 1, 2  # a transform's flags (column c)


@kernel(inline="always")
def _row(kind, j, value):
    """A boolean child's row of the minimum: intersections and differences (first child) negate."""
    if kind == INTERSECTION or (kind == DIFFERENCE and j == 0):
        return -value
    return value


@kernel(inline="always")
def _boolean_values(V, kids, start, count, kind, params, o, d, n):
    """V[d, :n] = ``sdf.eval.point._boolean``: ``reduce_min`` of the rows, child by child (the
    running minimum numpy's reduction keeps); params at o: k, k/4 and 1 where the boolean is
    smooth (0 where sharp)."""
    first = kids[start]
    for j in range(n):
        V[d, j] = _row(kind, 0, V[first, j])
    for q in range(1, count):
        c = kids[start + q]
        negate = kind == INTERSECTION
        for j in range(n):
            V[d, j] = _min(V[d, j], -V[c, j] if negate else V[c, j])
    k, zero, inf = params[o], params[0], params[2]
    if params[o + 2] > zero and count > 1:  # smooth (k > 0 as a Python float)
        for j in range(n):
            second, low = inf, inf
            for q in range(count):
                r = _row(kind, q, V[kids[start + q], j])
                second = _min(second, _max(low, r))
                low = _min(low, r)
            h = _max(k - (second - V[d, j]), zero) / k
            V[d, j] = V[d, j] - params[o + 1] * (h * h)
    if kind != UNION:
        for j in range(n):
            V[d, j] = -V[d, j]


@kernel(inline="always")
def _torus(x, y, z, params, o):
    """``sdf.eval.point._torus``."""
    qx, qy, qz = x - params[o], y - params[o + 1], z - params[o + 2]
    t = math.sqrt(qx * qx + qy * qy) - params[o + 3]
    return math.sqrt(t * t + qz * qz) - params[o + 4]


@kernel(inline="always")
def _primitive_values(op, F, a, b, o, rows, params, V, d, n):
    """V[d, :n] = one primitive's values at frame a (row b of ``rows`` or the params at o)."""
    zero, one = params[0], params[1]
    if op == SPHERE:
        for j in range(n):
            V[d, j] = _sphere(rows, b, F[a, 0, j], F[a, 1, j], F[a, 2, j])
    elif op == CAPSULE:
        for j in range(n):
            V[d, j] = _capsule(rows, b, F[a, 0, j], F[a, 1, j], F[a, 2, j], zero, one)
    elif op == BOX:
        for j in range(n):
            V[d, j] = box_at(F[a, 0, j], F[a, 1, j], F[a, 2, j], params[o], params[o + 1], params[o + 2],
                             params[o + 3], params[o + 4], params[o + 5], params[o + 6], zero)
    elif op == CYLINDER:
        for j in range(n):
            V[d, j] = cylinder_at(F[a, 0, j], F[a, 1, j], F[a, 2, j], params[o], params[o + 1], params[o + 2],
                                  params[o + 3], params[o + 4], zero)
    elif op == TORUS:
        for j in range(n):
            V[d, j] = _torus(F[a, 0, j], F[a, 1, j], F[a, 2, j], params, o)
    else:  # PLANE
        nx, ny, nz, offset = params[o], params[o + 1], params[o + 2], params[o + 3]
        for j in range(n):
            V[d, j] = F[a, 0, j] * nx + F[a, 1, j] * ny + F[a, 2, j] * nz - offset


@kernel(inline="always")
def _enter_transform(F, d, a, flags, params, o, n):
    """Frame d = S⁻¹ Rᵀ (frame a − t), as ``transform_points`` writes it."""
    r = o + 3  # R row by row
    for j in range(n):
        x, y, z = F[a, 0, j] - params[o], F[a, 1, j] - params[o + 1], F[a, 2, j] - params[o + 2]
        if flags & ROTATED:
            x, y, z = (params[r] * x + params[r + 3] * y + params[r + 6] * z,
                       params[r + 1] * x + params[r + 4] * y + params[r + 7] * z,
                       params[r + 2] * x + params[r + 5] * y + params[r + 8] * z)
        if flags & SCALED:
            x, y, z = x / params[o + 12], y / params[o + 13], z / params[o + 14]
        F[d, 0, j], F[d, 1, j], F[d, 2, j] = x, y, z


@kernel(inline="always")
def _enter_mirror(F, d, a, axes, n):
    """Frame d = frame a with |·| on the mirrored axes (bit i: axis i)."""
    for i in range(3):
        mirrored = axes & (1 << i)
        for j in range(n):
            F[d, i, j] = abs(F[a, i, j]) if mirrored else F[a, i, j]


@kernel(inline="always")
def _graded(params, o, m):
    """``Graded.at`` of map value m (constants from ``params[o]``), in its float64 operations."""
    t = (m - params[o]) / params[o + 1]
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)  # np.clip (a NaN stays NaN)
    return params[o + 4] if t >= 1.0 else params[o + 2] + params[o + 3] * t


@kernel(inline="always")
def _step_values(ops, t, kids, params, rows, V, F, n, X, start):
    """Runs instruction t over the block's first n points (values only); the block starts at
    point ``start`` of the external inputs X."""
    op, d, a, b, c, o = ops[t, 0], ops[t, 1], ops[t, 2], ops[t, 3], ops[t, 4], ops[t, 5]
    if op <= PLANE:
        _primitive_values(op, F, a, b, o, rows, params, V, d, n)
    elif op == ENTER_TRANSFORM:
        _enter_transform(F, d, a, c, params, o, n)
    elif op == LEAVE_TRANSFORM:
        scale = params[o + 15]
        for j in range(n):
            V[d, j] = scale * V[a, j]
    elif op == ENTER_MIRROR:
        _enter_mirror(F, d, a, c, n)
    elif op == LEAVE_MIRROR:
        for j in range(n):
            V[d, j] = V[a, j]
    elif op == BOOLEAN:
        _boolean_values(V, kids, a, b, c, params, o, d, n)
    elif op == COMPLEMENT:
        for j in range(n):
            V[d, j] = -V[a, j]
    elif op == OFFSET or op == SHELL:
        shift = params[o]
        for j in range(n):
            V[d, j] = (V[a, j] if op == OFFSET else abs(V[a, j])) - shift
    elif op == EXTERNAL:
        for j in range(n):
            V[d, j] = X[a, start + j]
    elif op == GRADED_SHEET:  # |f| − T/2 where T > 0, else the network f (point.py's graded lattice)
        for j in range(n):
            thickness = _graded(params, o, V[b, j])
            V[d, j] = abs(V[a, j]) - thickness * 0.5 if thickness > 0 else V[a, j]
    else:  # MORPH: (1 − t)·a + t·b
        wa, wb = params[o], params[o + 1]
        for j in range(n):
            V[d, j] = wa * V[a, j] + wb * V[b, j]


@kernel(error_model="numpy")  # a division by 0 gives inf or NaN, as in numpy
def values(ops, kids, params, rows, root, p, X, V, F, out):
    """out[i] = the tree's value at point i."""
    for start in range(0, p.shape[0], V.shape[1]):
        n = min(V.shape[1], p.shape[0] - start)
        for j in range(n):
            F[0, 0, j], F[0, 1, j], F[0, 2, j] = p[start + j, 0], p[start + j, 1], p[start + j, 2]
        for t in range(ops.shape[0]):
            _step_values(ops, t, kids, params, rows, V, F, n, X, start)
        for j in range(n):
            out[start + j] = V[root, j]


# --- gradients (float64) ----------------------------------------------------------------------


@kernel(inline="always")
def _box_gradient(F, a, params, o, G, d, j):
    """``sdf.eval.gradient._box``: the outside part's direction, or the nearest face's axis."""
    dx, dy, dz = F[a, 0, j] - params[o], F[a, 1, j] - params[o + 1], F[a, 2, j] - params[o + 2]
    qx, qy, qz = abs(dx) - params[o + 3], abs(dy) - params[o + 4], abs(dz) - params[o + 5]
    ox, oy, oz = _max(qx, 0.0), _max(qy, 0.0), _max(qz, 0.0)
    length = math.sqrt(ox * ox + oy * oy + oz * oz)
    gx, gy, gz = 0.0, 0.0, 0.0
    if length > 0:
        gx, gy, gz = ox / length, oy / length, oz / length
    elif length <= 0:  # np.argmax: the first largest (no NaN can get here)
        if qx >= qy and qx >= qz:
            gx = 1.0
        elif qy >= qz:
            gy = 1.0
        else:
            gz = 1.0
    G[d, 0, j] = gx * (-1.0 if dx < 0 else 1.0)
    G[d, 1, j] = gy * (-1.0 if dy < 0 else 1.0)
    G[d, 2, j] = gz * (-1.0 if dz < 0 else 1.0)


@kernel(inline="always")
def _cylinder_gradient(F, a, params, o, G, d, j):
    """``sdf.eval.gradient._cylinder``: radial and axial parts weighted by the outside distance,
    or the nearer of the two inside."""
    qx, qy, qz = F[a, 0, j] - params[o], F[a, 1, j] - params[o + 1], F[a, 2, j] - params[o + 2]
    rho = math.sqrt(qx * qx + qy * qy)
    dx, dz = rho - params[o + 3], abs(qz) - params[o + 4]
    rx, ry, rz = 0.0, 0.0, 0.0
    if rho > 0:
        rx, ry, rz = qx / rho, qy / rho, 0.0 / rho
    az = -1.0 if qz < 0 else 1.0
    ox, oz = _max(dx, 0.0), _max(dz, 0.0)
    length = math.sqrt(ox * ox + oz * oz)
    if length <= 0:
        if dx > dz:
            G[d, 0, j], G[d, 1, j], G[d, 2, j] = rx, ry, rz
        else:
            G[d, 0, j], G[d, 1, j], G[d, 2, j] = 0.0, 0.0, az
        return
    safe = length if length > 0 else 1.0
    wr, wa = ox / safe, oz / safe
    G[d, 0, j] = wr * rx + wa * 0.0
    G[d, 1, j] = wr * ry + wa * 0.0
    G[d, 2, j] = wr * rz + wa * az


@kernel(inline="always")
def _torus_gradient(F, a, params, o, G, d, j):
    """``sdf.eval.gradient._torus``: from the nearest point of the circle of centres."""
    qx, qy, qz = F[a, 0, j] - params[o], F[a, 1, j] - params[o + 1], F[a, 2, j] - params[o + 2]
    rho = math.sqrt(qx * qx + qy * qy)
    rx, ry = 0.0, 0.0
    if rho > 0:
        rx, ry = qx / rho, qy / rho
    t = rho - params[o + 3]
    length = math.sqrt(t * t + qz * qz)
    safe = length if length > 0 else 1.0
    w = t / safe
    G[d, 0, j], G[d, 1, j], G[d, 2, j] = w * rx, w * ry, qz / safe


@kernel(inline="always")
def _primitive_gradients(op, F, a, b, o, rows, params, G, d, n):
    """G[d, :, :n] = one primitive's gradients at frame a."""
    if op == SPHERE or op == CAPSULE:
        capsule = op == CAPSULE
        for j in range(n):
            G[d, 0, j], G[d, 1, j], G[d, 2, j] = _unit_vector(rows, b, F[a, 0, j], F[a, 1, j], F[a, 2, j], capsule)
    elif op == BOX:
        for j in range(n):
            _box_gradient(F, a, params, o, G, d, j)
    elif op == CYLINDER:
        for j in range(n):
            _cylinder_gradient(F, a, params, o, G, d, j)
    elif op == TORUS:
        for j in range(n):
            _torus_gradient(F, a, params, o, G, d, j)
    else:  # PLANE
        for j in range(n):
            G[d, 0, j], G[d, 1, j], G[d, 2, j] = params[o], params[o + 1], params[o + 2]


@kernel(inline="always")
def _sign(kind, j):
    """d(row)/d(child) of a boolean's child j."""
    return -1.0 if kind == INTERSECTION or (kind == DIFFERENCE and j == 0) else 1.0


@kernel(inline="always")
def _argmin(V, kids, start, count, kind, masked, best, low, n):
    """best[:n] = np.argmin over the rows (the first smallest, a NaN first of all), child by
    child; ``masked`` (per point, or None) is taken as inf, as ``_two_smallest`` computes it."""
    for j in range(n):
        best[j] = 0
        low[j] = math.inf if masked is not None and masked[j] == 0 else _row(kind, 0, V[kids[start], j])
    for q in range(1, count):
        c = kids[start + q]
        for j in range(n):
            r = math.inf if masked is not None and masked[j] == q else _row(kind, q, V[c, j])
            if low[j] == low[j] and (r < low[j] or r != r):
                best[j], low[j] = q, r


@kernel(inline="always")
def _boolean_gradients(V, G, kids, start, count, kind, params, o, d, n, S, L):
    """``sdf.eval.gradient._boolean_value_gradient``: the smallest row's gradient (signed),
    blended with the second smallest's by the smooth minimum's h where h > 0. S (2, BLOCK)
    int and L (BLOCK,) float are scratch."""
    first, second = S[0], S[1]
    _argmin(V, kids, start, count, kind, None, first, L, n)
    smooth = params[o + 2] > 0 and count > 1
    if smooth:
        _argmin(V, kids, start, count, kind, first, second, L, n)
    k = params[o]
    for j in range(n):
        c1 = kids[start + first[j]]
        s1 = _sign(kind, first[j])
        gx, gy, gz = G[c1, 0, j] * s1, G[c1, 1, j] * s1, G[c1, 2, j] * s1
        if smooth:
            c2 = kids[start + second[j]]
            m, m2 = _row(kind, first[j], V[c1, j]), _row(kind, second[j], V[c2, j])
            h = _max(k - (m2 - m), 0.0) / k
            if h > 0:
                s2 = _sign(kind, second[j])
                keep, half = 1.0 - 0.5 * h, 0.5 * h
                gx = keep * gx + half * (G[c2, 0, j] * s2)
                gy = keep * gy + half * (G[c2, 1, j] * s2)
                gz = keep * gz + half * (G[c2, 2, j] * s2)
        if kind != UNION:
            gx, gy, gz = -gx, -gy, -gz
        G[d, 0, j], G[d, 1, j], G[d, 2, j] = gx, gy, gz


@kernel(inline="always")
def _leave_transform_gradients(G, d, a, flags, params, o, n):
    """The child's gradients scaled by min(s)/s, then rotated back to world axes (R · g)."""
    r = o + 3
    for j in range(n):
        x, y, z = G[a, 0, j] * params[o + 16], G[a, 1, j] * params[o + 17], G[a, 2, j] * params[o + 18]
        if flags & ROTATED:
            x, y, z = (params[r] * x + params[r + 1] * y + params[r + 2] * z,
                       params[r + 3] * x + params[r + 4] * y + params[r + 5] * z,
                       params[r + 6] * x + params[r + 7] * y + params[r + 8] * z)
        G[d, 0, j], G[d, 1, j], G[d, 2, j] = x, y, z


@kernel(inline="always")
def _step_gradients(ops, t, kids, params, rows, V, G, F, n, S, L, X, XG, start):
    """Runs instruction t over the block's first n points: values, then gradients."""
    _step_values(ops, t, kids, params, rows, V, F, n, X, start)
    op, d, a, b, c, o = ops[t, 0], ops[t, 1], ops[t, 2], ops[t, 3], ops[t, 4], ops[t, 5]
    if op <= PLANE:
        _primitive_gradients(op, F, a, b, o, rows, params, G, d, n)
    elif op == LEAVE_TRANSFORM:
        _leave_transform_gradients(G, d, a, c, params, o, n)
    elif op == LEAVE_MIRROR:  # b: the mirror's own frame, whose signs flip the gradient
        for i in range(3):
            mirrored = c & (1 << i)
            for j in range(n):
                G[d, i, j] = G[a, i, j] * (-1.0 if mirrored and F[b, i, j] < 0 else 1.0)
    elif op == BOOLEAN:
        _boolean_gradients(V, G, kids, a, b, c, params, o, d, n, S, L)
    elif op == COMPLEMENT:
        for i in range(3):
            for j in range(n):
                G[d, i, j] = -G[a, i, j]
    elif op == OFFSET:
        for i in range(3):
            for j in range(n):
                G[d, i, j] = G[a, i, j]
    elif op == SHELL:
        for i in range(3):
            for j in range(n):
                G[d, i, j] = G[a, i, j] * (-1.0 if V[a, j] < 0 else 1.0)
    elif op == MORPH:  # (1 − t)·a + t·b
        for i in range(3):
            for j in range(n):
                G[d, i, j] = params[o] * G[a, i, j] + params[o + 1] * G[b, i, j]
    elif op == EXTERNAL:
        for i in range(3):
            for j in range(n):
                G[d, i, j] = XG[a, start + j, i]
    elif op == GRADED_SHEET:  # ±∇f − ∇T/2 where T > 0 (gradient.py's graded lattice rule)
        for j in range(n):
            m = V[b, j]
            if not _graded(params, o, m) > 0:
                for i in range(3):
                    G[d, i, j] = G[a, i, j]
                continue
            r = (m - params[o]) / params[o + 1]
            slope = params[o + 5] if r > 0.0 and r < 1.0 else 0.0
            sign = -1.0 if V[a, j] < 0 else 1.0
            for i in range(3):
                G[d, i, j] = G[a, i, j] * sign - 0.5 * (slope * G[b, i, j])


@kernel(error_model="numpy")
def gradients(ops, kids, params, rows, root, p, X, XG, V, G, F, unit, out_values, out):
    """out[i] = the tree's gradient at point i (float64) and out_values[i] its value; with
    ``unit``, ``sdf.eval.gradient.normals``' unit normal instead (+z where the gradient is 0)."""
    S, L = np.empty((2, V.shape[1]), dtype=np.int64), np.empty(V.shape[1])  # booleans' scratch
    for start in range(0, p.shape[0], V.shape[1]):
        n = min(V.shape[1], p.shape[0] - start)
        for j in range(n):
            F[0, 0, j], F[0, 1, j], F[0, 2, j] = p[start + j, 0], p[start + j, 1], p[start + j, 2]
        for t in range(ops.shape[0]):
            _step_gradients(ops, t, kids, params, rows, V, G, F, n, S, L, X, XG, start)
        for j in range(n):
            x, y, z = G[root, 0, j], G[root, 1, j], G[root, 2, j]
            out_values[start + j] = V[root, j]
            if unit:
                length = math.sqrt(x * x + y * y + z * z)
                if length > 0:
                    x, y, z = x / length, y / length, z / length
                else:
                    x, y, z = 0.0, 0.0, 1.0
            out[start + j, 0], out[start + j, 1], out[start + j, 2] = x, y, z


# --- interval bounds over boxes (float64, sdf.eval.prune.assess) -------------------------------


@kernel(inline="always")
def _abs_range(lo, hi):
    """Range of |x| for x in [lo, hi] (``sdf.eval.interval._abs_range``)."""
    if lo <= 0 and hi >= 0:
        return 0.0, max(abs(lo), abs(hi))
    return min(abs(lo), abs(hi)), max(abs(lo), abs(hi))


@kernel(inline="always")
def _enter_transform_box(F, d, a, params, o, n):
    """Box frame d: the box (M (c − t), |M| h), M = S⁻¹ Rᵀ (params at o + 19, row by row)."""
    m = o + 19
    for j in range(n):
        x, y, z = F[a, 0, j] - params[o], F[a, 1, j] - params[o + 1], F[a, 2, j] - params[o + 2]
        hx, hy, hz = F[a, 3, j], F[a, 4, j], F[a, 5, j]
        for i in range(3):
            r = m + 3 * i
            F[d, i, j] = x * params[r] + y * params[r + 1] + z * params[r + 2]
            F[d, 3 + i, j] = hx * abs(params[r]) + hy * abs(params[r + 1]) + hz * abs(params[r + 2])


@kernel(inline="always")
def _boolean_ranges(LO, HI, kids, start, count, kind, params, o, d, n):
    """``min_interval`` of the children's rows (negated ranges for intersections and the first
    child of a difference), negated back for those."""
    k = params[o]
    smooth = params[o + 2] > 0
    for j in range(n):
        lowest, highest = math.inf, math.inf
        for q in range(count):
            c = kids[start + q]
            lo, hi = (-HI[c, j], -LO[c, j]) if _sign(kind, q) < 0 else (LO[c, j], HI[c, j])
            lowest, highest = min(lowest, lo), min(highest, hi)
        if smooth:
            total = 0.0
            for q in range(count):
                c = kids[start + q]
                lo = -HI[c, j] if _sign(kind, q) < 0 else LO[c, j]
                bound = min(max((k - (lo - highest)) / k, 0.0), 1.0)
                total += bound * bound
            lowest = lowest - min(0.25 * k * max(total - 1.0, 0.0), 0.25 * k)
        if kind == UNION:
            LO[d, j], HI[d, j] = lowest, highest
        else:
            LO[d, j], HI[d, j] = -highest, -lowest


@kernel(inline="always")
def _step_ranges(ops, t, kids, params, rows, LO, HI, F, n, XLO, XHI, start):
    """Runs instruction t over the block's first n boxes (frames: centre and half-extent)."""
    op, d, a, b, c, o = ops[t, 0], ops[t, 1], ops[t, 2], ops[t, 3], ops[t, 4], ops[t, 5]
    if op <= PLANE:  # exact distances: the centre's value ± the half diagonal
        for j in range(n):
            F[a, 6, j] = math.sqrt(F[a, 3, j] * F[a, 3, j] + F[a, 4, j] * F[a, 4, j] + F[a, 5, j] * F[a, 5, j])
        _primitive_values(op, F, a, b, o, rows, params, LO, d, n)
        for j in range(n):
            LO[d, j], HI[d, j] = LO[d, j] - F[a, 6, j], LO[d, j] + F[a, 6, j]
    elif op == ENTER_TRANSFORM:
        _enter_transform_box(F, d, a, params, o, n)
    elif op == LEAVE_TRANSFORM:
        s = params[o + 15]
        for j in range(n):
            LO[d, j], HI[d, j] = s * LO[a, j], s * HI[a, j]
    elif op == ENTER_MIRROR:
        for i in range(3):
            mirrored = c & (1 << i)
            for j in range(n):
                if mirrored:
                    lo, hi = _abs_range(F[a, i, j] - F[a, 3 + i, j], F[a, i, j] + F[a, 3 + i, j])
                    F[d, i, j], F[d, 3 + i, j] = (lo + hi) / 2, (hi - lo) / 2
                else:
                    F[d, i, j], F[d, 3 + i, j] = F[a, i, j], F[a, 3 + i, j]
    elif op == LEAVE_MIRROR or op == OFFSET:
        shift = params[o] if op == OFFSET else 0.0
        for j in range(n):
            LO[d, j], HI[d, j] = LO[a, j] - shift, HI[a, j] - shift
    elif op == BOOLEAN:
        _boolean_ranges(LO, HI, kids, a, b, c, params, o, d, n)
    elif op == COMPLEMENT:
        for j in range(n):
            LO[d, j], HI[d, j] = -HI[a, j], -LO[a, j]
    elif op == SHELL:
        for j in range(n):
            lo, hi = _abs_range(LO[a, j], HI[a, j])
            LO[d, j], HI[d, j] = lo - params[o], hi - params[o]
    elif op == EXTERNAL:
        for j in range(n):
            LO[d, j], HI[d, j] = XLO[a, start + j], XHI[a, start + j]
    elif op == GRADED_SHEET:  # interval.sheet_range of the network's and the thickness's ranges
        for j in range(n):
            x, y = _graded(params, o, LO[b, j]), _graded(params, o, HI[b, j])  # Graded.over
            t_lo, t_hi = min(x, y) - params[o + 6], max(x, y) + params[o + 6]
            pad = 1e-12 * (abs(LO[a, j]) + abs(HI[a, j]))
            f_lo, f_hi = LO[a, j] - pad, HI[a, j] + pad
            if t_hi <= 0:
                LO[d, j], HI[d, j] = f_lo, f_hi
                continue
            a_lo, a_hi = _abs_range(f_lo, f_hi)
            lo, hi = a_lo - t_hi * 0.5, a_hi - t_lo * 0.5
            if t_lo <= 0:
                lo, hi = min(lo, f_lo), max(hi, f_hi)
            LO[d, j], HI[d, j] = lo, hi
    else:  # MORPH
        for j in range(n):
            LO[d, j] = params[o] * LO[a, j] + params[o + 1] * LO[b, j]
            HI[d, j] = params[o] * HI[a, j] + params[o + 1] * HI[b, j]


@kernel(error_model="numpy")
def ranges(ops, kids, params, rows, root, center, half, XLO, XHI, LO, HI, F, margin, low, high, mask):
    """low[b] ≤ the tree's field ≤ high[b] over box b (centre, half-extent); where the root is a
    boolean, mask[q, b] marks the children whose row can come within its smooth radius (+ margin)
    of the smallest upper bound: those that may affect the box (``sdf.eval.prune.assess``)."""
    top = ops.shape[0] - 1
    boolean = ops[top, 0] == BOOLEAN
    for start in range(0, center.shape[0], LO.shape[1]):
        n = min(LO.shape[1], center.shape[0] - start)
        for j in range(n):
            for i in range(3):
                F[0, i, j], F[0, 3 + i, j] = center[start + j, i], half[start + j, i]
        for t in range(ops.shape[0]):
            _step_ranges(ops, t, kids, params, rows, LO, HI, F, n, XLO, XHI, start)
        for j in range(n):
            low[start + j], high[start + j] = LO[root, j], HI[root, j]
        if boolean:
            s, count, kind, o = ops[top, 2], ops[top, 3], ops[top, 4], ops[top, 5]
            for j in range(n):
                highest = math.inf
                for q in range(count):
                    c = kids[s + q]
                    highest = min(highest, -LO[c, j] if _sign(kind, q) < 0 else HI[c, j])
                for q in range(count):
                    c = kids[s + q]
                    lo = -HI[c, j] if _sign(kind, q) < 0 else LO[c, j]
                    mask[q, start + j] = lo <= highest + params[o] + margin
