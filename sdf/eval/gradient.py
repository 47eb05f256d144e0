"""Field gradients (for vertex normals): analytic where the node allows, central differences
of the subtree otherwise.

``value_gradient(node, p, eps)`` returns the field and its gradient in one pass. Booleans pass
the gradient of the child that wins at each point (for a smooth one, the blend of the two
smallest), so a union of 200 capsules costs about one capsule's gradient per point instead of
six evaluations of the whole union; a skeleton takes the gradient of its closest segment, and a
blend sums its children's potential gradients (the kernels' derivatives times the children's
own gradients). Subtrees without an analytic rule (warps that bend space, …) fall back to
central differences with step ``eps``.

Every rule is elementwise in the winning child, so a pruned tree (sdf.prune) gives the same
gradient, bit for bit, as the whole tree: sparse normals equal dense normals.
"""

from __future__ import annotations

from functools import singledispatch

import numpy as np

from sdf import nodes as n
from sdf.eval import batch_kernels, blend_kernels, lattice_kernels
from sdf.eval.batch import BATCH_EVALUATORS, _parameters, smallest_two_indexed, union_gradient
from sdf.eval.kernels import kernel_slope, kernel_value, surface_level
from sdf.eval.point import (
    IDENTITY,
    LATTICE_AXES_MIN_POINTS,
    LATTICE_KINDS,
    TAU,
    axis_tables,
    boolean_rows,
    child_values,
    chunk_size,
    evaluate,
    field,
    graded_lattice,
    lattice_trig,
    reduce_min,
    smooth_min,
)
from sdf.eval.sampling import grid_axes
from sdf.eval.segments import skeleton_gradient, skeleton_ratio_gradient
from sdf.eval.tape import tape_for
from sdf.jit import ENABLED as JIT
from sdf.nodes.graded import is_graded
from sdf.nodes.lattices import LATTICE_GRADIENT
from sdf.nodes.warps import AXIS_INDEX

_OFFSETS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)

PROBE_CHUNK = 1 << 16  # points per batch of probes (6 probes each): bounded memory for any mesh
TAPE = JIT  # trees whose every node has an instruction: one compiled pass (sdf.eval.tape)


def _tape(node: n.Node):
    """The tree's float64 tape where it has one (and the tape is on), else None."""
    return tape_for(node, np.dtype(np.float64)) if TAPE else None


def central_difference(node: n.Node, points: np.ndarray, eps: float) -> np.ndarray:
    """∇f by central differences with step ``eps`` (six evaluations a point)."""
    p = np.asarray(points, dtype=np.float64)
    out = np.empty_like(p)
    for start in range(0, len(p), PROBE_CHUNK):
        chunk = p[start : start + PROBE_CHUNK]
        probes = (chunk[:, None, :] + eps * _OFFSETS[None, :, :]).reshape(-1, 3)
        v = evaluate(node, probes).reshape(-1, 3, 2)
        out[start : start + PROBE_CHUNK] = (v[:, :, 0] - v[:, :, 1]) / (2.0 * eps)
    return out


def value_gradient(node: n.Node, points: np.ndarray, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Field (N,) and gradient (N, 3) of ``node`` at ``points``, chunked like ``evaluate``."""
    p = np.asarray(points, dtype=np.float64)
    tape = _tape(node)
    if tape is not None:
        return tape.gradients(p, eps=eps)
    values, grads = np.empty(len(p)), np.empty_like(p)
    chunk = chunk_size(node)
    for start in range(0, len(p), chunk):
        part = slice(start, start + chunk)
        values[part], grads[part] = _vg(node, p[part], eps)
    return values, grads


def gradient(node: n.Node, points: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """∇f at ``points`` (N, 3) → (N, 3); analytic where the node allows, else central
    differences with step ``eps``.

    Booleans pass on the gradient of the child that wins at each point (for a smooth one, the
    blend of the two smallest). A boolean root skips its own value: only its children's are
    needed to pick the winner.

    Parameters
    ----------
    node : Node
        The root of the tree.
    points : array_like
        (N, 3) coordinates, computed in float64.
    eps : float, optional
        Step of the central differences for subtrees without an analytic rule (default 1e-4).

    Returns
    -------
    numpy.ndarray
        (N, 3) float64 gradients. Not normalised: an exact distance has unit gradients, other
        fields need not (see :func:`normals` for unit outward normals). Zero where the field
        has no defined direction, such as a sphere's centre.

    Examples
    --------
    >>> from sdf.nodes import Box, Sphere, Twist
    >>> gradient(Sphere(radius=1.0), [[2.0, 0.0, 0.0], [0.0, 0.0, -3.0], [0.0, 0.0, 0.0]])
    array([[ 1.,  0.,  0.],
           [ 0.,  0., -1.],
           [ 0.,  0.,  0.]])
    >>> gradient(Sphere(radius=1.0) | Box(size=(1.0, 1.0, 4.0)), [[0.0, 0.0, 1.8]])
    array([[0., 0., 1.]])

    A twist has no analytic rule: central differences, close to the exact value.

    >>> g = gradient(Twist(child=Sphere(radius=1.0), rate=10.0), [[0.0, 2.0, 0.0]])
    >>> bool(abs(g[0, 1] - 1.0) < 0.05)
    True
    """
    if not isinstance(node, BOOLEANS):
        return value_gradient(node, points, eps)[1]
    p = np.asarray(points, dtype=np.float64)
    tape = _tape(node)
    if tape is not None:
        return tape.gradients(p, eps=eps)[1]
    grads = np.empty_like(p)
    chunk = chunk_size(node)
    for start in range(0, len(p), chunk):
        grads[start : start + chunk] = _boolean_value_gradient(node, p[start : start + chunk], eps)[1]
    return grads


def normals(node: n.Node, points: np.ndarray, eps: float) -> np.ndarray:
    """Unit outward normals from the field gradient (zero gradients fall back to +z)."""
    tape = _tape(node)
    if tape is not None:
        return tape.gradients(np.asarray(points, dtype=np.float64), unit=True, eps=eps)[1]
    return unit_normals(gradient(node, points, eps))


def leaf_value_gradient(node: n.Node, p: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """A tape's input (sdf.eval.tape.EXTERNAL) at float64 points: its own value and gradient rule."""
    return _vg(node, p, eps)


def unit_normals(g: np.ndarray) -> np.ndarray:
    """Gradients (N, 3) made unit length; zero ones (and NaN) become +z."""
    length = np.sqrt(_dot(g, g))
    flat = ~(length > 0)
    unit = g / np.where(flat, 1.0, length)[:, None]
    unit[flat] = (0.0, 0.0, 1.0)
    return unit


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (N, 3) arrays, written out: the same bits for any N (einsum and
    BLAS pick kernels by size)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _unit(v: np.ndarray, length: np.ndarray) -> np.ndarray:
    """v / length, with 0 where the length is 0 (the medial axis of a primitive)."""
    safe = np.where(length > 0, length, 1.0)
    return np.where((length > 0)[:, None], v / safe[:, None], 0.0)


@singledispatch
def _vg(node: n.Node, p: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Value and gradient of one node on one chunk; by default central differences."""
    return field(node, p), central_difference(node, p, eps)


# --- primitives -------------------------------------------------------------------------------


def _batched_gradient(children: tuple[n.Node, ...], rows: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Gradient of sphere or capsule ``children[rows[i]]`` at ``p[i]`` (all of one type)."""
    if JIT:
        out = np.empty((len(p), 3))
        batch_kernels.gradients(_parameters(children), np.ascontiguousarray(p, dtype=np.float64),
                                np.ascontiguousarray(rows, dtype=np.int64), isinstance(children[0], n.Capsule), out)
        return out
    q = _parameters(children)[rows]
    d = p - q[:, 0:3]
    if isinstance(children[0], n.Capsule):  # from the closest point of the segment
        h = np.clip(_dot(d, q[:, 3:6]) * q[:, 6], 0.0, 1.0)
        d = d - h[:, None] * q[:, 3:6]
    return _unit(d, np.sqrt(_dot(d, d)))


@_vg.register
def _sphere_or_capsule(node: n.Sphere | n.Capsule, p, eps):
    return field(node, p), _batched_gradient((node,), np.zeros(len(p), dtype=np.int64), p)


@_vg.register
def _skeleton(node: n.Skeleton, p, eps):
    return skeleton_gradient(node, p)


@_vg.register
def _plane(node: n.Plane, p, eps):
    return field(node, p), np.broadcast_to(np.asarray(node.normal, dtype=np.float64), p.shape).copy()


@_vg.register
def _box(node: n.Box, p, eps):
    d = p - np.asarray(node.center)
    q = np.abs(d) - (np.asarray(node.size) * 0.5 - node.rounding)
    outside = np.maximum(q, 0.0)
    length = np.sqrt(_dot(outside, outside))
    g = _unit(outside, length)
    inner = length <= 0  # inside the (unrounded) core: the gradient of the nearest face
    if inner.any():
        axis = np.argmax(q[inner], axis=1)
        g[np.flatnonzero(inner), axis] = 1.0
    return field(node, p), g * np.where(d < 0, -1.0, 1.0)


@_vg.register
def _cylinder(node: n.Cylinder, p, eps):
    q = p - np.asarray(node.center)
    rho = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1])
    dx, dz = rho - node.radius, np.abs(q[:, 2]) - node.height * 0.5
    radial = _unit(np.stack([q[:, 0], q[:, 1], np.zeros_like(rho)], axis=1), rho)
    axial = np.zeros_like(q)
    axial[:, 2] = np.where(q[:, 2] < 0, -1.0, 1.0)
    ox, oz = np.maximum(dx, 0.0), np.maximum(dz, 0.0)
    length = np.sqrt(ox * ox + oz * oz)
    safe = np.where(length > 0, length, 1.0)
    g = (ox / safe)[:, None] * radial + (oz / safe)[:, None] * axial
    inner = length <= 0
    g[inner] = np.where((dx > dz)[inner, None], radial[inner], axial[inner])
    return field(node, p), g


@_vg.register
def _torus(node: n.Torus, p, eps):
    q = p - np.asarray(node.center)
    rho = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1])
    radial = _unit(np.stack([q[:, 0], q[:, 1], np.zeros_like(rho)], axis=1), rho)
    t = rho - node.major_radius
    d = np.sqrt(t * t + q[:, 2] * q[:, 2])
    safe = np.where(d > 0, d, 1.0)
    g = (t / safe)[:, None] * radial
    g[:, 2] = q[:, 2] / safe
    return field(node, p), g


def _lattice_function_gradient(node: n.Lattice, x, y, z) -> tuple[np.ndarray, np.ndarray]:
    """g and ∇g (with respect to the angles) of the lattice's periodic function, from one set
    of sines and cosines; g is written as sdf.evaluate.lattice_function writes it."""
    (sx, cx), (sy, cy), (sz, cz) = lattice_trig(x), lattice_trig(y), lattice_trig(z)
    if isinstance(node, n.Gyroid):
        value = sx * cy + sy * cz + sz * cx
        grad = (cx * cy - sz * sx, cy * cz - sx * sy, cz * cx - sy * sz)
    elif isinstance(node, n.SchwarzP):
        value = cx + cy + cz
        grad = (-sx, -sy, -sz)
    else:
        value = sx * sy * sz + sx * cy * cz + cx * sy * cz + cx * cy * sz
        grad = (cx * sy * sz + cx * cy * cz - sx * sy * cz - sx * cy * sz,
                sx * cy * sz - sx * sy * cz + cx * cy * cz - cx * sy * sz,
                sx * sy * cz - sx * cy * sz - cx * sy * sz + cx * cy * cz)
    return value, np.stack(grad, axis=1)


@_vg.register
def _lattice(node: n.Lattice, p, eps):
    if node.graded:
        return _graded_lattice(node, p, eps)
    w = TAU / node.period
    if JIT and len(p) >= LATTICE_AXES_MIN_POINTS and p.dtype == np.float64 and grid_axes() is not None:
        return _lattice_on_axes(node, p, w, grid_axes())
    g, grad = _lattice_function_gradient(node, w * p[:, 0], w * p[:, 1], w * p[:, 2])
    f = (g - node.offset) / (LATTICE_GRADIENT[type(node)] * w)  # as sdf.evaluate's _lattice
    grad = grad / LATTICE_GRADIENT[type(node)]
    if node.thickness > 0:
        return np.abs(f) - node.thickness * 0.5, grad * np.where(f < 0, -1.0, 1.0)[:, None]
    return f, grad


def _lattice_on_axes(node: n.Lattice, p: np.ndarray, w: float, axes: list[np.ndarray], sheet: bool = True):
    """``_lattice``'s value and gradient (without ``sheet``, the network's: f before |·|), bit for
    bit, with the sines and cosines of coordinates that are the sampled grid's axis values looked
    up (sdf.eval.lattice_kernels): at a vertex on a grid edge, one coordinate of three is computed."""
    p = np.ascontiguousarray(p)
    bits, axis_bits, origin, inverse, tables = axis_tables(p, w, axes)
    index, off = np.empty((len(p), 3), dtype=np.int64), np.empty(3 * len(p))
    count = lattice_kernels.off_axes(p, bits, *axis_bits, origin, inverse, index, off)
    off_sin, off_cos = lattice_trig(w * off[:count])
    value, grad = np.empty(len(p)), np.empty((len(p), 3))
    lattice_kernels.value_gradient(LATTICE_KINDS[type(node)], index, *tables, off_sin, off_cos, float(node.offset),
                                   LATTICE_GRADIENT[type(node)] * w, LATTICE_GRADIENT[type(node)],
                                   node.thickness * 0.5 if sheet else 0.0, sheet and node.thickness > 0,
                                   value, grad)
    return value, grad


def _parameter_vg(value, p, eps):
    """A parameter at the points and its gradient (None for a plain number): the chain rule
    through the map, dP = P'(f)·∇f."""
    if not is_graded(value):
        return value, None
    f, g = _vg(value.field, p, eps)
    return value.at(f), value.derivative(f)[:, None] * g


def _graded_lattice(node: n.Lattice, p, eps):
    """f = P·(g(θ) − O)/(2π·LG) with θ = 2πp/P and ∇g taken in the angles:
    ∇f = ∇g/LG + ∇P·((g − O) − θ·∇g)/(2π·LG) − ∇O·P/(2π·LG); a sheet: ±∇f − ∇T/2."""
    if (JIT and node.thickness_graded and len(p) >= LATTICE_AXES_MIN_POINTS
            and p.dtype == np.float64 and grid_axes() is not None):
        return _graded_thickness_on_axes(node, p, eps)
    (period, d_period), (thickness, d_thickness), (offset, d_offset) = (
        _parameter_vg(k, p, eps) for k in (node.period, node.thickness, node.offset))
    value = graded_lattice(node, p, period, thickness, offset)  # the field, bit for bit
    w = TAU / np.asarray(period, dtype=np.float64)
    theta = p * (w[:, None] if w.ndim else w)
    g, grad = _lattice_function_gradient(node, theta[:, 0], theta[:, 1], theta[:, 2])
    scale = LATTICE_GRADIENT[type(node)]
    out = grad / scale
    if d_period is not None:
        out = out + d_period * (((g - offset) - _dot(theta, grad)) / (TAU * scale))[:, None]
    if d_offset is not None:
        out = out - d_offset * (np.asarray(period, dtype=np.float64) / (TAU * scale))[..., None]
    sheet = np.broadcast_to(np.asarray(thickness) > 0, (len(p),))
    network = (g - offset) / (scale * w)  # f before the sheet's |·|, as evaluate computes it
    out = np.where(sheet[:, None], out * np.where(network < 0, -1.0, 1.0)[:, None], out)
    if d_thickness is not None:
        out = out - np.where(sheet[:, None], 0.5 * d_thickness, 0.0)
    return value, out


def _graded_thickness_on_axes(node: n.Lattice, p: np.ndarray, eps: float):
    """``_graded_lattice`` where only the thickness varies, bit for bit: the network's value and
    gradient on the grid's axes, then the sheet as ``graded_lattice`` and the rule above make it."""
    thickness, d_thickness = _parameter_vg(node.thickness, p, eps)
    f, grad = _lattice_on_axes(node, p, TAU / node.period, grid_axes(), sheet=False)
    sheet = thickness > 0
    value = np.where(sheet, np.abs(f) - (thickness * 0.5).astype(f.dtype, copy=False), f)
    out = np.where(sheet[:, None], grad * np.where(f < 0, -1.0, 1.0)[:, None], grad)
    return value, out - np.where(sheet[:, None], 0.5 * d_thickness, 0.0)


# --- operators --------------------------------------------------------------------------------


def _children_gradient(children: tuple[n.Node, ...], index: np.ndarray, p: np.ndarray,
                       eps: float) -> np.ndarray:
    """Gradient of ``children[index[i]]`` at ``p[i]``: batched types gathered, others per child."""
    out = np.empty_like(p)
    batchable = np.array([type(c) in BATCH_EVALUATORS for c in children])
    for kind in {type(c) for c in children if type(c) in BATCH_EVALUATORS}:
        of_kind = np.array([type(c) is kind for c in children])
        rows = np.flatnonzero(of_kind[index])
        if len(rows):
            members = np.flatnonzero(of_kind)
            local = np.searchsorted(members, index[rows])
            out[rows] = _batched_gradient(tuple(children[i] for i in members), local, p[rows])
    for i in np.unique(index[~batchable[index]]):
        rows = np.flatnonzero(index == i)
        out[rows] = _vg(children[i], p[rows], eps)[1]
    return out


def _two_smallest(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the smallest and second smallest row at each column (first one on ties)."""
    first = np.argmin(rows, axis=0)
    if len(rows) == 1:
        return first, first
    masked = rows.copy()
    masked[first, np.arange(rows.shape[1])] = np.inf
    return first, np.argmin(masked, axis=0)


def _boolean_value_gradient(node: n.Union | n.Intersection | n.Difference, p, eps):
    """The boolean's value (as sdf.evaluate computes it) and its gradient."""
    k = node.smooth
    fused = smallest_two_indexed(node.children, p) if isinstance(node, n.Union) else None
    if fused is not None:  # a union of spheres or of capsules: no (C, N) array
        first, second, m, m2 = fused
        sign = np.ones(len(node.children))
        f = smooth_min(m, m2, k) if k > 0 else m  # as reduce_min
    else:
        rows = boolean_rows(node, child_values(node, p))
        sign = boolean_rows(node, np.ones((len(node.children), 1)))[:, 0]  # d(row)/d(child)
        first, second = _two_smallest(rows)
        columns = np.arange(len(p))
        m, m2 = rows[first, columns], rows[second, columns]
        f = reduce_min(rows, k)  # as sdf.evaluate's _boolean
    if fused is not None:  # the whole gradient in one compiled pass
        g = np.empty((len(p), 3))
        union_gradient(node.children, p, first, second, m, m2, k, g)
        return f, g
    g = _children_gradient(node.children, first, p, eps) * sign[first][:, None]
    if k > 0 and len(node.children) > 1:
        h = np.maximum(k - (m2 - m), 0.0) / k
        blended = np.flatnonzero(h > 0)
        if len(blended):  # d(m − k/4·h²) = (1 − h/2)·dm + (h/2)·dm₂
            hb = h[blended][:, None]
            g2 = _children_gradient(node.children, second[blended], p[blended], eps)
            g[blended] = (1.0 - 0.5 * hb) * g[blended] + 0.5 * hb * (g2 * sign[second[blended]][:, None])
    if isinstance(node, n.Union):
        return f, g
    return -f, -g


@_vg.register
def _boolean(node: n.Union | n.Intersection | n.Difference, p, eps):
    return _boolean_value_gradient(node, p, eps)


BOOLEANS = (n.Union, n.Intersection, n.Difference)


@_vg.register
def _complement(node: n.Complement, p, eps):
    f, g = _vg(node.child, p, eps)
    return -f, -g


@_vg.register
def _offset(node: n.Offset, p, eps):
    f, g = _vg(node.child, p, eps)
    if is_graded(node.distance):
        distance, d_distance = _parameter_vg(node.distance, p, eps)
        return f - distance, g - d_distance  # as sdf.evaluate's _offset (float64 here)
    return f - node.distance, g


@_vg.register
def _shell(node: n.Shell, p, eps):
    f, g = _vg(node.child, p, eps)
    if is_graded(node.thickness):
        thickness, d_thickness = _parameter_vg(node.thickness, p, eps)
        return np.abs(f) - thickness * 0.5, g * np.where(f < 0, -1.0, 1.0)[:, None] - 0.5 * d_thickness
    return np.abs(f) - node.thickness * 0.5, g * np.where(f < 0, -1.0, 1.0)[:, None]


@_vg.register
def _blend(node: n.Blend, p, eps):
    if JIT and blend_kernels.fusible(node):  # short skeletons only: value and gradient in one pass
        return blend_kernels.potentials_gradient(node, p)
    total, grad = np.zeros(len(p)), np.zeros_like(p)
    for child in node.children:  # as sdf.evaluate's _blend, child after child
        value, d_value = _potential_gradient(child, p, node, eps)
        total += value
        grad += d_value
    return (node.iso - total) * node.scale, grad * -node.scale


def _potential_gradient(child: n.Node, p: np.ndarray, blend: n.Blend, eps: float):
    """sdf.eval.point.potential of ``child`` (the same operations) and its gradient:
    level·w·k'(u)·∇u, with u the skeleton's ratio over its falloff, or the child's own field
    mapped onto the blend's reach."""
    if isinstance(child, n.Skeleton):
        ratio, d_ratio = skeleton_ratio_gradient(child, p)
        u = ratio / child.falloff
        level = child.weight * surface_level(child.kernel, 1.0 / child.falloff, blend.iso)
        slope = level * kernel_slope(child.kernel, u) / child.falloff
        return level * kernel_value(child.kernel, u), slope[:, None] * d_ratio
    f, g = _vg(child, p, eps)
    u = (f + blend.reach) / (2.0 * blend.reach)
    level = surface_level(blend.kernel, 0.5, blend.iso)
    slope = level * kernel_slope(blend.kernel, u) / (2.0 * blend.reach)
    return level * kernel_value(blend.kernel, u), slope[:, None] * g


@_vg.register
def _morph(node: n.Morph, p, eps):
    (fa, ga), (fb, gb) = (_vg(c, p, eps) for c in node.children)
    return (1.0 - node.t) * fa + node.t * fb, (1.0 - node.t) * ga + node.t * gb


@_vg.register
def _mirror(node: n.Mirror, p, eps):
    q = p.copy()
    flips = np.ones_like(p)
    for axis in node.axes:
        i = AXIS_INDEX[axis]
        flips[:, i] = np.where(p[:, i] < 0, -1.0, 1.0)
        q[:, i] = np.abs(q[:, i])
    f, g = _vg(node.child, q, eps)
    return f, g * flips


@_vg.register
def _transform(node: n.Transform, p, eps):
    q = p - np.asarray(node.translate)
    rotated = node.rotation != IDENTITY
    if rotated:
        (a, b, c), (d, e, f), (g, h, i) = node.rotation  # q ← Rᵀ q, as evaluate writes it
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        q = np.stack([a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z], axis=1)
    scale = np.asarray(node.scale)
    if node.scale != (1.0, 1.0, 1.0):
        q = q / scale
    value, grad = _vg(node.child, q, eps)
    grad = grad * (min(node.scale) / scale)
    if rotated:  # back to world axes: R · g, written out (no BLAS)
        (a, b, c), (d, e, f), (g, h, i) = node.rotation
        x, y, z = grad[:, 0], grad[:, 1], grad[:, 2]
        grad = np.stack([a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z], axis=1)
    return min(node.scale) * value, grad
