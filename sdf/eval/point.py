"""Point evaluation: ``evaluate(node, points)`` → field values, one small function per node type.

Points are processed in chunks of ``CHUNK`` so memory stays bounded for any number of points
(chunks of 2^16–2^18 beat whole arrays: sdf/bench/MEASUREMENTS.md, Evaluation in chunks). The
dtype of ``points`` is kept (float64 by default; float32 is allowed by callers that measured it
to be exact enough).
"""

from __future__ import annotations

import math
from functools import lru_cache, singledispatch
from itertools import product

import numpy as np

from sdf import nodes as n
from sdf.eval import blend_kernels, lattice_kernels, primitive_kernels
from sdf.eval.batch import batched_values, capsules, spheres, union_values
from sdf.eval.kernels import kernel_value, surface_level
from sdf.eval.sampling import grid_axes
from sdf.eval.segments import skeleton_minimum
from sdf.eval.tape import tape_for
from sdf.jit import ENABLED as JIT
from sdf.nodes.graded import is_graded
from sdf.nodes.lattices import LATTICE_GRADIENT
from sdf.nodes.warps import AXIS_INDEX, repeat_cell, repeat_range, taper_scale

CHUNK = 1 << 17
TAU = 2.0 * math.pi
TAPE = JIT  # trees whose every node has an instruction run as one compiled pass (sdf.eval.tape)
TAPE_DTYPES = (np.float32, np.float64)


def evaluate(node: n.Node, points, dtype=None, chunk: int = CHUNK) -> np.ndarray:
    """Field values of ``node`` at ``points`` (N, 3) → (N,); f < 0 inside.

    Points are evaluated in chunks (of at most ``chunk`` points, fewer for wide trees), so
    memory stays bounded for any number of points.

    Parameters
    ----------
    node : Node
        The root of the tree to evaluate (for example from :func:`sdf.load`).
    points : array_like
        (N, 3) coordinates; any array-like of numbers.
    dtype : numpy.dtype, optional
        The dtype to compute in. By default the points' own floating dtype, at least float64;
        float32 is allowed where it was measured to be exact enough.
    chunk : int, optional
        Points per chunk (default ``CHUNK``, 2^17).

    Returns
    -------
    numpy.ndarray
        (N,) field values in ``dtype``: negative inside, zero on the surface, positive outside.

    Raises
    ------
    ValueError
        If ``points`` does not have shape (N, 3).

    Examples
    --------
    >>> from sdf.nodes import Box, Sphere
    >>> evaluate(Sphere(radius=1.0), [[2.0, 0.0, 0.0]])
    array([1.])
    >>> hollow = Sphere(radius=1.0) - Box(size=(1.0, 1.0, 1.0))
    >>> evaluate(hollow, [[0.0, 0.0, 0.0], [0.75, 0.0, 0.0]])
    array([ 0.5 , -0.25])
    >>> evaluate(Sphere(radius=1.0), [[0.0, 0.0, 0.0]], dtype="float32").dtype
    dtype('float32')
    >>> evaluate(Sphere(radius=1.0), [0.0, 0.0, 0.0])
    Traceback (most recent call last):
      ...
    ValueError: points must have shape (N, 3), got (3,)
    """
    pts = np.asarray(points, dtype=dtype or np.result_type(np.asarray(points).dtype, np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if TAPE and pts.dtype.type in TAPE_DTYPES:
        tape = tape_for(node, pts.dtype)
        if tape is not None:
            return tape.values(pts)
    out = np.empty(len(pts), dtype=pts.dtype)
    chunk = chunk_size(node, chunk)
    for start in range(0, len(pts), chunk):
        out[start : start + chunk] = field(node, pts[start : start + chunk])
    return out


def chunk_size(node: n.Node, chunk: int = CHUNK) -> int:
    """Points per chunk for ``node``: batches are (children × chunk) arrays, so wide nodes take
    fewer points at a time."""
    return max(1024, chunk // max(1, widest(node) // 8))


@lru_cache(maxsize=1024)
def widest(node: n.Node) -> int:
    """The largest number of children of any node in the tree (sizes the batches)."""
    children = node.children_nodes()
    return max([len(children)] + [widest(c) for c in children])


def _vec(v, p: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=p.dtype)


IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _hypot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(a * a + b * b)  # np.hypot guards overflow we never meet, at twice the cost


def _length(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", v, v))


@singledispatch
def field(node: n.Node, p: np.ndarray) -> np.ndarray:
    """Field of one node on one chunk of points (no chunking here)."""
    raise TypeError(f"no evaluator for node type {type(node).__name__}")


# --- primitives -------------------------------------------------------------------------------


@field.register
def _sphere(node: n.Sphere, p):
    return spheres((node,), p)[0]


@field.register
def _ellipsoid(node: n.Ellipsoid, p):
    q = (p - _vec(node.center, p)) / _vec(node.radii, p)
    return min(node.radii) * (_length(q) - 1.0)


@field.register
def _box(node: n.Box, p):
    if JIT:
        out, zero = np.empty(len(p), dtype=p.dtype), p.dtype.type(0.0)
        half = _vec(node.size, p) * 0.5 - node.rounding
        primitive_kernels.box(np.ascontiguousarray(p), _vec(node.center, p), half, p.dtype.type(node.rounding),
                              zero, out)
        return out
    q = np.abs(p - _vec(node.center, p)) - (_vec(node.size, p) * 0.5 - node.rounding)
    qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
    ox, oy, oz = np.maximum(qx, 0.0), np.maximum(qy, 0.0), np.maximum(qz, 0.0)
    inside = np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0)
    return np.sqrt(ox * ox + oy * oy + oz * oz) + inside - node.rounding


@field.register
def _cylinder(node: n.Cylinder, p):
    if JIT:
        out, scalar = np.empty(len(p), dtype=p.dtype), p.dtype.type
        primitive_kernels.cylinder(np.ascontiguousarray(p), _vec(node.center, p), scalar(node.radius),
                                   scalar(node.height * 0.5), scalar(0.0), out)
        return out
    q = p - _vec(node.center, p)
    dx = _hypot(q[:, 0], q[:, 1]) - node.radius
    dz = np.abs(q[:, 2]) - node.height * 0.5
    return np.minimum(np.maximum(dx, dz), 0.0) + _hypot(np.maximum(dx, 0.0), np.maximum(dz, 0.0))


@field.register
def _cone(node: n.Cone, p):
    # Exact capped cone (Quilez) with bottom radius r and top radius 0, in the (ρ, z) half-plane.
    q = p - _vec(node.center, p)
    rho, z = _hypot(q[:, 0], q[:, 1]), q[:, 2]
    h, r = node.height * 0.5, node.radius
    cap_r = np.where(z < 0.0, r, 0.0)
    ca_x, ca_y = rho - np.minimum(rho, cap_r), np.abs(z) - h
    k2x, k2y = -r, 2.0 * h
    t = np.clip(((-rho) * k2x + (h - z) * k2y) / (k2x * k2x + k2y * k2y), 0.0, 1.0)
    cb_x, cb_y = rho + k2x * t, z - h + k2y * t
    sign = np.where((cb_x < 0.0) & (ca_y < 0.0), -1.0, 1.0)
    return sign * np.sqrt(np.minimum(ca_x * ca_x + ca_y * ca_y, cb_x * cb_x + cb_y * cb_y))


@field.register
def _capsule(node: n.Capsule, p):
    return capsules((node,), p)[0]


@field.register
def _torus(node: n.Torus, p):
    q = p - _vec(node.center, p)
    return _hypot(_hypot(q[:, 0], q[:, 1]) - node.major_radius, q[:, 2]) - node.minor_radius


@field.register
def _plane(node: n.Plane, p):
    nx, ny, nz = _vec(node.normal, p)  # in the points' dtype, whatever the normal's numbers are
    return p[:, 0] * nx + p[:, 1] * ny + p[:, 2] * nz - node.offset


def superellipsoid_gauge(q: np.ndarray, e1: float, e2: float) -> np.ndarray:
    """G = F^(e1/2) for the scaled point q: homogeneous of degree 1, G = 1 on the surface.

    Computed on q divided by its largest component so that q^(2/e) cannot overflow.
    """
    a = np.abs(q)
    m = np.maximum(a.max(axis=1), np.finfo(q.dtype).tiny)
    a = a / m[:, None]
    xy = (a[:, 0] ** (2.0 / e2) + a[:, 1] ** (2.0 / e2)) ** (e2 / e1)
    return m * (xy + a[:, 2] ** (2.0 / e1)) ** (e1 / 2.0)


@field.register
def _superellipsoid(node: n.Superellipsoid, p):
    q = (p - _vec(node.center, p)) / _vec(node.radii, p)
    return node.scale * (superellipsoid_gauge(q, *node.exponents) - 1.0)


# --- lattices ---------------------------------------------------------------------------------

# Lattice sines and cosines are taken in float32, of the angle reduced to [−π, π] in the points'
# precision: numpy's SIMD float32 trig is about 7× faster than its float64 trig here, and each
# value is within LATTICE_TRIG_ERROR of the exact one (the cast: π·2⁻²⁴; float32 sin and cos:
# under 1.5 ulp). g sums products of two or three of them, so it is within LATTICE_G_ERROR.
LATTICE_TRIG_DTYPE = np.float32  # (tests of the gradient rules set float64: exact references)
LATTICE_TRIG_ERROR = 3e-7
LATTICE_G_ERROR = {n.Gyroid: 6 * LATTICE_TRIG_ERROR, n.SchwarzP: 3 * LATTICE_TRIG_ERROR,
                   n.Diamond: 12 * LATTICE_TRIG_ERROR}


def lattice_trig(angle: np.ndarray, need_sin: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
    """sin and cos of ``angle`` within LATTICE_TRIG_ERROR, in its dtype (sin None if not needed)."""
    reduced = (angle - TAU * np.rint(angle * (1.0 / TAU))).astype(LATTICE_TRIG_DTYPE)
    cos = np.cos(reduced).astype(angle.dtype, copy=False)
    return (np.sin(reduced).astype(angle.dtype, copy=False) if need_sin else None), cos


def lattice_error(node: n.Lattice) -> float:
    """Bound on |computed − exact| of the lattice's field (from LATTICE_G_ERROR)."""
    return LATTICE_G_ERROR[type(node)] * node.period / (TAU * LATTICE_GRADIENT[type(node)])


def lattice_function(node: n.Lattice, x, y, z):
    """The triply periodic function g of the lattice at angles x, y, z (radians), within
    LATTICE_G_ERROR."""
    if isinstance(node, n.SchwarzP):
        return lattice_trig(x, False)[1] + lattice_trig(y, False)[1] + lattice_trig(z, False)[1]
    (sx, cx), (sy, cy), (sz, cz) = lattice_trig(x), lattice_trig(y), lattice_trig(z)
    if isinstance(node, n.Gyroid):
        return sx * cy + sy * cz + sz * cx
    return sx * sy * sz + sx * cy * cz + cx * sy * cz + cx * cy * sz


@field.register
def _lattice(node: n.Lattice, p):
    axes = grid_axes() if JIT and len(p) >= LATTICE_AXES_MIN_POINTS else None
    if node.graded:
        if axes is not None and node.thickness_graded:
            # only the thickness varies: the network f on the axes, then graded_lattice's sheet
            f = _lattice_on_axes(node, p, TAU / node.period, axes, sheet=False)
            thickness = parameter(node.thickness, p)
            return np.where(thickness > 0, np.abs(f) - _in(thickness * 0.5, f), f)
        return graded_lattice(node, p, *(parameter(k, p) for k in (node.period, node.thickness,
                                                                   node.offset)))
    w = TAU / node.period
    if axes is not None:
        return _lattice_on_axes(node, p, w, axes, sheet=node.thickness > 0)
    return _uniform_lattice(node, p, w)


def _network(node: n.Lattice, p, w: float):
    """The lattice's f before a sheet's |·| (uniform period and offset)."""
    g = lattice_function(node, w * p[:, 0], w * p[:, 1], w * p[:, 2])
    return (g - node.offset) / (LATTICE_GRADIENT[type(node)] * w)


def _uniform_lattice(node: n.Lattice, p, w: float):
    f = _network(node, p, w)
    return np.abs(f) - node.thickness * 0.5 if node.thickness > 0 else f


LATTICE_AXES_MIN_POINTS = 256  # fewer points: the axes' tables cost more than they save
LATTICE_KINDS = {n.Gyroid: 0, n.SchwarzP: 1, n.Diamond: 2}


def _lattice_on_axes(node: n.Lattice, p: np.ndarray, w: float, axes: list[np.ndarray],
                     sheet: bool) -> np.ndarray:
    """``_uniform_lattice``'s values (``_network``'s without ``sheet``), bit for bit, from the
    sines and cosines of the sampled grid's axis values (sdf.eval.lattice_kernels); points off
    the grid are computed by numpy."""
    p = np.ascontiguousarray(p)
    bits, axis_bits, origin, inverse, tables = axis_tables(p, w, axes, not isinstance(node, n.SchwarzP))
    scalar = p.dtype.type
    out, missed = np.empty(len(p), dtype=p.dtype), np.empty(len(p), dtype=np.int64)
    missing = lattice_kernels.on_axes(
        LATTICE_KINDS[type(node)], p, bits, *axis_bits, origin, inverse,
        *tables, scalar(node.offset), scalar(LATTICE_GRADIENT[type(node)] * w),
        scalar(node.thickness * 0.5 if sheet else 0.0), sheet, out, missed)
    if missing:
        rest = missed[:missing]
        out[rest] = _uniform_lattice(node, p[rest], w) if sheet else _network(node, p[rest], w)
    return out


def axis_tables(p: np.ndarray, w: float, axes: list[np.ndarray], need_sin: bool = True):
    """What the lattice kernels look a point (C-contiguous ``p``) up with: its coordinates' bits,
    each axis's values' bits in p's dtype, each axis's first value and cells per unit, and the
    sines and cosines of w · each axis value (lattice_trig; cosines again in the sines' place
    where ``need_sin`` is false)."""
    ints = np.int64 if p.itemsize == 8 else np.int32
    on_axes = [np.ascontiguousarray(axis, dtype=p.dtype) for axis in axes]
    tables = []
    for axis in on_axes:
        sin, cos = lattice_trig(w * axis, need_sin)
        tables += [sin if need_sin else cos, cos]
    origin = np.array([axis[0] for axis in axes])
    inverse = np.array([(len(axis) - 1) / (axis[-1] - axis[0]) if len(axis) > 1 else 0.0 for axis in axes])
    return p.view(ints), [axis.view(ints) for axis in on_axes], origin, inverse, tables


# --- graded parameters (SPEC §6.2) ----------------------------------------------------------


def parameter(value, p: np.ndarray):
    """A node's parameter at the points: the number itself, or its map's value at each (float64)."""
    return value.at(field(value.field, p)) if is_graded(value) else value


def _in(x, like: np.ndarray):
    """A per-point float64 parameter in the dtype of ``like``, the array it meets, as numpy casts
    a Python float operand (so a graded node rounds exactly as the uniform one with that point's
    value)."""
    return x.astype(like.dtype, copy=False) if isinstance(x, np.ndarray) else x


def graded_lattice(node: n.Lattice, p, period, thickness, offset):
    """The lattice with per-point keys: at each point, bit for bit the uniform lattice's value
    with that point's keys (the same operations, elementwise)."""
    w = TAU / period
    wp = _in(w, p)
    g = lattice_function(node, wp * p[:, 0], wp * p[:, 1], wp * p[:, 2])
    f = (g - _in(offset, g)) / _in(LATTICE_GRADIENT[type(node)] * w, g)
    if not is_graded(node.thickness):
        return np.abs(f) - node.thickness * 0.5 if node.thickness > 0 else f
    return np.where(thickness > 0, np.abs(f) - _in(thickness * 0.5, f), f)


# --- skeletons and blends ---------------------------------------------------------------------


@field.register
def _skeleton(node: n.Skeleton, p):
    return skeleton_minimum(node, p, "field")


def potential(child: n.Node, p: np.ndarray, blend: n.Blend) -> np.ndarray:
    """The child's potential in ``blend``: its kernel, scaled so that it alone keeps its surface."""
    if isinstance(child, n.Skeleton):
        u = skeleton_minimum(child, p, "ratio") / child.falloff
        level = surface_level(child.kernel, 1.0 / child.falloff, blend.iso)
        return (child.weight * level) * kernel_value(child.kernel, u)
    u = (field(child, p) + blend.reach) / (2.0 * blend.reach)
    level = surface_level(blend.kernel, 0.5, blend.iso)
    return level * kernel_value(blend.kernel, u)


@field.register
def _blend(node: n.Blend, p):
    if JIT and blend_kernels.fusible(node):  # short skeletons only: one compiled pass
        total = blend_kernels.potentials(node, p)
    else:
        total = np.zeros(len(p), p.dtype)
        for child in node.children:
            total += potential(child, p, node)
    return (node.iso - total) * node.scale


# --- operators --------------------------------------------------------------------------------


def reduce_min(values: np.ndarray, k: float) -> np.ndarray:
    """Minimum over the rows of ``values`` (C, N): sharp (k = 0) or the n-ary smooth minimum.

    The smooth minimum is the classic quadratic smooth-min of the two smallest values m ≤ m₂:
    m − k/4·h², h = max(k − (m₂ − m), 0)/k. Order statistics keep the children's slope bound
    (a sum of hᵢ² over every child within k of m does not: it reached slope 2.4 with 8 spheres),
    the blend never reaches further than k/4, and it is exactly m wherever the others are k or
    more above m. A child with aᵢ ≥ m + k never changes the result, so a pruned child list
    (sdf.prune) gives bit-identical values.
    """
    m = values.min(axis=0)
    if k <= 0 or len(values) == 1:
        return m
    second = np.full_like(m, np.inf)  # the second smallest, by a running pass (exact, and far
    low = np.full_like(m, np.inf)     # faster than np.partition across rows)
    for row in values:
        second = np.minimum(second, np.maximum(low, row))
        low = np.minimum(low, row)
    return smooth_min(m, second, k)


def smooth_min(m: np.ndarray, second: np.ndarray, k: float) -> np.ndarray:
    """``reduce_min``'s smooth minimum from the smallest and second-smallest values (k > 0)."""
    h = np.maximum(k - (second - m), 0.0) / k
    return m - (k * 0.25) * (h * h)


def child_values(node: n.Union | n.Intersection | n.Difference | n.Blend, p) -> np.ndarray:
    """(C, N) values of the node's children (batched where their type allows)."""
    return batched_values(node.children, p, field)


def boolean_rows(node: n.Union | n.Intersection | n.Difference, values: np.ndarray) -> np.ndarray:
    """Children's values as rows of a minimum: intersections and differences negate."""
    if isinstance(node, n.Union):
        return values
    if isinstance(node, n.Intersection):
        return -values
    values = values.copy()
    values[0] = -values[0]
    return values


@field.register
def _boolean(node: n.Union | n.Intersection | n.Difference, p):
    if isinstance(node, n.Union):
        fused = union_values(node.children, p, node.smooth)  # spheres or capsules only: no (C, N) array
        if fused is not None:
            return fused
    result = reduce_min(boolean_rows(node, child_values(node, p)), node.smooth)
    return result if isinstance(node, n.Union) else -result


@field.register
def _complement(node: n.Complement, p):
    return -field(node.child, p)


@field.register
def _morph(node: n.Morph, p):
    a, b = node.children
    return (1.0 - node.t) * field(a, p) + node.t * field(b, p)


@field.register
def _shell(node: n.Shell, p):
    if is_graded(node.thickness):
        f = np.abs(field(node.child, p))
        return f - _in(parameter(node.thickness, p) * 0.5, f)
    return np.abs(field(node.child, p)) - node.thickness * 0.5


@field.register
def _offset(node: n.Offset, p):
    if is_graded(node.distance):
        f = field(node.child, p)
        return f - _in(parameter(node.distance, p), f)
    return field(node.child, p) - node.distance


# --- warps ------------------------------------------------------------------------------------


def transform_points(node: n.Transform, p):
    """The points in the child's frame: q = S⁻¹ Rᵀ (p − t)."""
    if JIT and node.rotation != IDENTITY:
        q = np.empty((len(p), 3), dtype=p.dtype)
        primitive_kernels.rigid(np.ascontiguousarray(p), _vec(node.translate, p), _vec(node.rotation, p), q)
        return q / _vec(node.scale, p) if node.scale != (1.0, 1.0, 1.0) else q
    q = p - _vec(node.translate, p)
    if node.rotation != IDENTITY:
        (a, b, c), (d, e, f), (g, h, i) = node.rotation  # q ← Rᵀ q, written out (no BLAS)
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        q = np.stack([a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z], axis=1)
    if node.scale != (1.0, 1.0, 1.0):
        q = q / _vec(node.scale, p)
    return q


@field.register
def _transform(node: n.Transform, p):
    return min(node.scale) * field(node.child, transform_points(node, p))


def _rotate_pair(u, v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return c * u + s * v, c * v - s * u


def warp_points(node: n.Twist | n.Bend | n.Taper | n.Mirror, p):
    """The points where a warp samples its child (the field and the colours use the same)."""
    if isinstance(node, n.Twist):
        x, y = _rotate_pair(p[:, 0], p[:, 1], math.radians(node.rate) * p[:, 2])
        return np.stack([x, y, p[:, 2]], axis=1)
    if isinstance(node, n.Bend):
        x, z = _rotate_pair(p[:, 0], p[:, 2], math.radians(node.rate) * p[:, 0])
        return np.stack([x, p[:, 1], z], axis=1)
    if isinstance(node, n.Taper):
        s = taper_scale(node, p[:, 2])
        return np.stack([p[:, 0] / s, p[:, 1] / s, p[:, 2]], axis=1)
    q = p.copy()
    for axis in node.axes:
        i = AXIS_INDEX[axis]
        q[:, i] = np.abs(q[:, i])
    return q


@field.register
def _stretching_warp(node: n.Twist | n.Bend | n.Taper, p):
    return field(node.child, warp_points(node, p)) / node.lipschitz


@field.register
def _mirror(node: n.Mirror, p):
    return field(node.child, warp_points(node, p))


def repeat_points(node: n.Repeat, p):
    """The points in the frames of the copies that can reach each point's cell (one when the
    child stays in its cell): the repeat is the union of the child at each."""
    spacing, cell = _vec(node.spacing, p), repeat_cell(node, p)
    if not any(node.neighbours):
        yield p - spacing * cell
        return
    # The child overflows its cell: the union of the copies that can reach this cell.
    low, high = (-np.inf, np.inf) if node.count is None else repeat_range(node, p)
    for offset in product(*(range(-k, k + 1) for k in node.neighbours)):
        yield p - spacing * np.clip(cell + _vec(offset, p), low, high)


@field.register
def _repeat(node: n.Repeat, p):
    out = None
    for q in repeat_points(node, p):
        value = field(node.child, q)
        out = value if out is None else np.minimum(out, value)
    return out

