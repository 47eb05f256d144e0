"""Sound interval bounds over many boxes at once: ``interval(node, center, half)`` → (lo, hi).

Boxes are given by centres (M, 3) and half-extents (M, 3). For every point p of a box,
lo ≤ f(p) ≤ hi. Exact distances use their slope: f(centre) ∓ |half|. Other nodes use interval
arithmetic on their formula (monotone gauges, kernel ranges, boxes mapped through warps), never
assuming a field is a distance unless its node guarantees it.
"""

from __future__ import annotations

import math
from functools import singledispatch
from itertools import product

import numpy as np

from sdf import nodes as n
from sdf.eval.batch import BATCH_EVALUATORS, batched_values
from sdf.eval.kernels import kernel_value, surface_level
from sdf.eval.point import (
    LATTICE_G_ERROR,
    TAU,
    field,
    lattice_error,
    lattice_function,
    superellipsoid_gauge,
)
from sdf.eval.segments import skeleton_minimum
from sdf.nodes.graded import is_graded
from sdf.nodes.lattices import LATTICE_GRADIENT
from sdf.nodes.warps import AXIS_INDEX, TAPER_MIN_SCALE, repeat_cell, repeat_range

Interval = tuple[np.ndarray, np.ndarray]


def interval(node: n.Node, center: np.ndarray, half: np.ndarray) -> Interval:
    """Bounds of ``node``'s field over each box (centre, half-extent).

    ``center`` and ``half`` are (M, 3); the result is two (M,) arrays ``lo``, ``hi`` such that
    lo ≤ f(p) ≤ hi for every point p of each box.

    >>> from sdf.nodes import Sphere
    >>> lo, hi = interval(Sphere(radius=1.0), [[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    ...                   [[0.5, 0.0, 0.0], [0.25, 0.25, 0.25]])
    >>> float(lo[0]), float(hi[0])  # a segment 2.5 to 3.5 from the centre
    (1.5, 2.5)
    >>> bool(hi[1] < 0)  # a small box around the centre is all inside: pruning drops no surface
    True
    """
    return _interval(node, np.asarray(center, np.float64), np.asarray(half, np.float64))


def _lipschitz_interval(node: n.Node, center, half, slope: float = 1.0) -> Interval:
    value = field(node, center)
    reach = slope * np.sqrt(np.einsum("ij,ij->i", half, half))
    return value - reach, value + reach


@singledispatch
def _interval(node: n.Node, center, half) -> Interval:
    raise TypeError(f"no interval evaluator for node type {type(node).__name__}")


@_interval.register
def _exact(node: n.Sphere | n.Box | n.Cylinder | n.Cone | n.Capsule | n.Torus | n.Plane | n.Ellipsoid,
           center, half):
    return _lipschitz_interval(node, center, half)


@_interval.register
def _lattice(node: n.Lattice, center, half):
    if node.thickness_graded:
        return sheet_range(*_interval(node.network, center, half),
                           *parameter_range(node.thickness, center, half))
    if node.graded:
        return graded_lattice_interval(node, center, half)
    lo, hi = _lipschitz_interval(node, center, half, math.sqrt(3.0) / LATTICE_GRADIENT[type(node)])
    slack = 2.0 * lattice_error(node)  # the centre's and any point's rounding (float32 trig)
    # and within the range of the network f = (g − offset)/(LG·w) for |g| ≤ its bound
    scale = node.period / (TAU * LATTICE_GRADIENT[type(node)])
    bound = LATTICE_G_BOUND[type(node)] + LATTICE_G_ERROR[type(node)]
    f_lo, f_hi = (-bound - node.offset) * scale, (bound - node.offset) * scale
    if node.thickness > 0:  # the sheet |f| − T/2
        f_lo, f_hi = -node.thickness * 0.5, max(-f_lo, f_hi) - node.thickness * 0.5
    return np.maximum(lo, f_lo) - slack, np.minimum(hi, f_hi) + slack


def parameter_range(value, center, half):
    """Range of a node's parameter over each box: the number itself (twice), or its map's range
    from the interval of the map's field (``Graded.over``: the map is monotone in f)."""
    if not is_graded(value):
        return value, value
    return value.over(*_interval(value.field, center, half))


# Bounds of |g| for the three lattices by the triangle inequality (each term a product of sines
# and cosines), plus the float32 trig error; the exact maxima are 1.5, 3 and √2.
LATTICE_G_BOUND = {n.Gyroid: 3.0, n.SchwarzP: 3.0, n.Diamond: 4.0}
ANGLE_SLACK = 1e-12  # relative slack on the angle box (the rounding of w·x in float64)


def graded_lattice_interval(node: n.Lattice, center, half) -> Interval:
    """A graded lattice over boxes: with P ∈ [P₀, P₁], the angles θ = 2πx/P of the box lie in a
    box of angles (interval division), over which g is bounded by its slope √3 from the centre
    (and by LATTICE_G_BOUND); then f = P·(g − O)/(2π·LG) by interval products, and the sheet
    |f| − T/2 where T can be > 0, the network f where T can be 0."""
    (p_lo, p_hi), (t_lo, t_hi), (o_lo, o_hi) = (
        parameter_range(k, center, half) for k in (node.period, node.thickness, node.offset))
    tiny = np.finfo(np.float64).tiny
    w_lo = (TAU / np.maximum(p_hi, tiny))[..., None] if np.ndim(p_hi) else TAU / p_hi
    w_hi = (TAU / np.maximum(p_lo, tiny))[..., None] if np.ndim(p_lo) else TAU / p_lo
    x_lo, x_hi = center - half, center + half
    ends = np.stack([x_lo * w_lo, x_lo * w_hi, x_hi * w_lo, x_hi * w_hi])
    a_lo, a_hi = ends.min(axis=0), ends.max(axis=0)
    a_mid, a_half = (a_lo + a_hi) * 0.5, (a_hi - a_lo) * 0.5 + ANGLE_SLACK * np.abs(ends).max(axis=0)
    g = lattice_function(node, a_mid[:, 0], a_mid[:, 1], a_mid[:, 2])
    reach = math.sqrt(3.0) * np.sqrt(np.einsum("ij,ij->i", a_half, a_half))
    error = LATTICE_G_ERROR[type(node)]
    bound = LATTICE_G_BOUND[type(node)] + error
    g_lo = np.maximum(g - reach - 2.0 * error, -bound)  # the centre's and any point's rounding
    g_hi = np.minimum(g + reach + 2.0 * error, bound)
    d_lo, d_hi = g_lo - o_hi, g_hi - o_lo  # g − O; then times P/(2π·LG) > 0
    s_lo, s_hi = (np.asarray(p_lo) / (TAU * LATTICE_GRADIENT[type(node)]),
                  np.asarray(p_hi) / (TAU * LATTICE_GRADIENT[type(node)]))
    f_lo = np.minimum(d_lo * s_lo, d_lo * s_hi)
    f_hi = np.maximum(d_hi * s_lo, d_hi * s_hi)
    pad = 1e-12 * (np.abs(f_lo) + np.abs(f_hi))  # the rounding of the point's own arithmetic
    f_lo, f_hi = f_lo - pad, f_hi + pad
    if not np.any(np.asarray(t_hi) > 0):
        return f_lo, f_hi
    a_lo, a_hi = _abs_range(f_lo, f_hi)
    sheet_lo, sheet_hi = a_lo - np.asarray(t_hi) * 0.5, a_hi - np.asarray(t_lo) * 0.5
    network = np.asarray(t_lo) <= 0  # T can be 0 here: the network f as well
    return (np.where(network, np.minimum(sheet_lo, f_lo), sheet_lo),
            np.where(network, np.maximum(sheet_hi, f_hi), sheet_hi))


def sheet_range(f_lo, f_hi, t_lo, t_hi) -> Interval:
    """Range of a thickness-graded lattice's value — |f| − T/2 where T > 0, else f — for its
    network f in [f_lo, f_hi] and its thickness T in [t_lo, t_hi], box by box (the tape's
    GRADED_SHEET bounds repeat these operations)."""
    pad = 1e-12 * (np.abs(f_lo) + np.abs(f_hi))  # the rounding of the point's own arithmetic
    f_lo, f_hi = f_lo - pad, f_hi + pad
    a_lo, a_hi = _abs_range(f_lo, f_hi)
    sheet_lo, sheet_hi = a_lo - t_hi * 0.5, a_hi - t_lo * 0.5
    network = t_lo <= 0  # T can be 0 here: the network f as well
    lo = np.where(network, np.minimum(sheet_lo, f_lo), sheet_lo)
    hi = np.where(network, np.maximum(sheet_hi, f_hi), sheet_hi)
    never = t_hi <= 0  # T is never above 0: the network alone
    return np.where(never, f_lo, lo), np.where(never, f_hi, hi)


def _abs_range(lo, hi) -> Interval:
    """Range of |x| for x in [lo, hi], elementwise."""
    a_lo = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return a_lo, np.maximum(np.abs(lo), np.abs(hi))


@_interval.register
def _superellipsoid(node: n.Superellipsoid, center, half):
    # G is increasing in every |q_i|: evaluate it at the nearest and farthest corner magnitudes.
    radii = np.asarray(node.radii)
    q = (center - np.asarray(node.center)) / radii
    q_lo, q_hi = _abs_range(q - half / radii, q + half / radii)
    g_lo = superellipsoid_gauge(q_lo, *node.exponents)
    g_hi = superellipsoid_gauge(q_hi, *node.exponents)
    return node.scale * (g_lo - 1.0), node.scale * (g_hi - 1.0)


def _skeleton_distance(node: n.Skeleton, center, half) -> tuple[Interval, np.ndarray]:
    distance = skeleton_minimum(node, center, "distance")
    reach = np.sqrt(np.einsum("ij,ij->i", half, half))  # distance to a set is 1-Lipschitz
    return (np.maximum(distance - reach, 0.0), distance + reach), reach


@_interval.register
def _skeleton(node: n.Skeleton, center, half):
    if float(node.radii.min()) == float(node.radii.max()):
        (d_lo, d_hi), _ = _skeleton_distance(node, center, half)
        return d_lo - float(node.radii.max()), d_hi - float(node.radii.min())
    # a varying radius: the field at the centre ± its slope bound (1 + radius slope) × reach
    reach = np.sqrt(np.einsum("ij,ij->i", half, half))
    value, slope = skeleton_minimum(node, center, "field"), 1.0 + node.radius_slope
    return value - slope * reach, value + slope * reach


def potential_interval(child: n.Node, center, half, blend: n.Blend) -> Interval:
    """Range of one child's potential in ``blend`` (kernels decrease in u)."""
    if isinstance(child, n.Skeleton):
        (d_lo, d_hi), _ = _skeleton_distance(child, center, half)
        u_lo = d_lo / (child.falloff * float(child.radii.max()))
        u_hi = d_hi / (child.falloff * float(child.radii.min()))
        level = surface_level(child.kernel, 1.0 / child.falloff, blend.iso)
        k_lo, k_hi = kernel_value(child.kernel, u_hi), kernel_value(child.kernel, u_lo)
        a, b = child.weight * level * k_lo, child.weight * level * k_hi
        return np.minimum(a, b), np.maximum(a, b)
    f_lo, f_hi = _interval(child, center, half)
    level = surface_level(blend.kernel, 0.5, blend.iso)
    u_lo, u_hi = (f_lo + blend.reach) / (2 * blend.reach), (f_hi + blend.reach) / (2 * blend.reach)
    return level * kernel_value(blend.kernel, u_hi), level * kernel_value(blend.kernel, u_lo)


@_interval.register
def _blend(node: n.Blend, center, half):
    total_lo = np.zeros(len(center))
    total_hi = np.zeros(len(center))
    for child in node.children:
        lo, hi = potential_interval(child, center, half, node)
        total_lo += lo
        total_hi += hi
    return (node.iso - total_hi) * node.scale, (node.iso - total_lo) * node.scale


def child_ranges(children: tuple[n.Node, ...], center, half) -> Interval:
    """(C, M) ranges of each child over each box; batchable exact children in one pass."""
    lo = np.empty((len(children), len(center)))
    hi = np.empty_like(lo)
    rows = [i for i, c in enumerate(children) if type(c) in BATCH_EVALUATORS]
    if rows:
        values = batched_values(tuple(children[i] for i in rows), center, field)
        reach = np.sqrt(np.einsum("ij,ij->i", half, half))
        lo[rows], hi[rows] = values - reach, values + reach
    for i, c in enumerate(children):
        if type(c) not in BATCH_EVALUATORS:
            lo[i], hi[i] = _interval(c, center, half)
    return lo, hi


def boolean_ranges(node: n.Union | n.Intersection | n.Difference, center, half) -> Interval:
    """Children's ranges as rows of a minimum: intersections and differences negate."""
    lo, hi = child_ranges(node.children, center, half)
    if isinstance(node, n.Union):
        return lo, hi
    if isinstance(node, n.Intersection):
        return -hi, -lo
    lo, hi = lo.copy(), hi.copy()
    lo[0], hi[0] = -hi[0], -lo[0]
    return lo, hi


def min_interval(lo: np.ndarray, hi: np.ndarray, k: float) -> Interval:
    """Range of the (smooth) minimum of rows with ranges (C, M)."""
    lowest, highest = lo.min(axis=0), hi.min(axis=0)
    if k > 0:
        # The smooth minimum sinks k/4·h² below the sharp one, h from the two smallest values:
        # h ≤ 1, and h = 0 unless a second child can come within k of the smallest, which
        # needs Σ h̄ᵢ² > 1 with h̄ᵢ = clip((k − (loᵢ − hi))/k, 0, 1) ≥ hᵢ.
        bound = np.clip((k - (lo - highest)) / k, 0.0, 1.0)
        total = (bound * bound).sum(axis=0)
        lowest = lowest - np.minimum(0.25 * k * np.maximum(total - 1.0, 0.0), 0.25 * k)
    return lowest, highest


def _negate(i: Interval) -> Interval:
    return -i[1], -i[0]


@_interval.register
def _boolean(node: n.Union | n.Intersection | n.Difference, center, half):
    result = min_interval(*boolean_ranges(node, center, half), node.smooth)
    return result if isinstance(node, n.Union) else _negate(result)


@_interval.register
def _complement(node: n.Complement, center, half):
    return _negate(_interval(node.child, center, half))


@_interval.register
def _morph(node: n.Morph, center, half):
    (a_lo, a_hi), (b_lo, b_hi) = (_interval(c, center, half) for c in node.children)
    return (1 - node.t) * a_lo + node.t * b_lo, (1 - node.t) * a_hi + node.t * b_hi


@_interval.register
def _shell(node: n.Shell, center, half):
    lo, hi = _abs_range(*_interval(node.child, center, half))
    if is_graded(node.thickness):
        t_lo, t_hi = parameter_range(node.thickness, center, half)
        return lo - t_hi * 0.5, hi - t_lo * 0.5
    return lo - node.thickness * 0.5, hi - node.thickness * 0.5


@_interval.register
def _offset(node: n.Offset, center, half):
    lo, hi = _interval(node.child, center, half)
    if is_graded(node.distance):
        d_lo, d_hi = parameter_range(node.distance, center, half)
        return lo - d_hi, hi - d_lo
    return lo - node.distance, hi - node.distance


@_interval.register
def _transform(node: n.Transform, center, half):
    # q = M (p − t) with M = S⁻¹ Rᵀ: the box maps into the box (M c', |M| h).
    matrix = np.asarray(node.rotation).T / np.asarray(node.scale)[:, None]
    q_center = (center - np.asarray(node.translate)) @ matrix.T
    q_half = half @ np.abs(matrix).T
    lo, hi = _interval(node.child, q_center, q_half)
    s = min(node.scale)
    return s * lo, s * hi


def _rotated_box(u_c, v_c, u_h, v_h, angle_lo, angle_hi):
    """Box containing (u, v) rotated by −θ for θ in [angle_lo, angle_hi] (as in evaluate)."""
    mid, spread = (angle_lo + angle_hi) / 2, (angle_hi - angle_lo) / 2
    c, s = np.cos(mid), np.sin(mid)
    ru, rv = c * u_c + s * v_c, c * v_c - s * u_c
    hu = np.abs(c) * u_h + np.abs(s) * v_h
    hv = np.abs(s) * u_h + np.abs(c) * v_h
    radius = np.hypot(np.abs(u_c) + u_h, np.abs(v_c) + v_h)
    drift = radius * 2 * np.sin(np.minimum(spread, np.pi / 2))  # chord of the extra rotation
    return ru, rv, hu + drift, hv + drift


def _rotation_warp(node: n.Twist | n.Bend, center, half, plane: tuple[int, int], along: int):
    """A warp that rotates the ``plane`` axes by rate·p[along]: map the box, bound the child."""
    u, v = plane
    w = math.radians(node.rate)
    a, b = w * (center[:, along] - half[:, along]), w * (center[:, along] + half[:, along])
    ru, rv, hu, hv = _rotated_box(center[:, u], center[:, v], half[:, u], half[:, v],
                                  np.minimum(a, b), np.maximum(a, b))
    q_center, q_half = center.copy(), half.copy()
    q_center[:, u], q_center[:, v], q_half[:, u], q_half[:, v] = ru, rv, hu, hv
    lo, hi = _interval(node.child, q_center, q_half)
    return lo / node.lipschitz, hi / node.lipschitz


@_interval.register
def _twist(node: n.Twist, center, half):
    return _rotation_warp(node, center, half, plane=(0, 1), along=2)


@_interval.register
def _bend(node: n.Bend, center, half):
    return _rotation_warp(node, center, half, plane=(0, 2), along=0)


@_interval.register
def _taper(node: n.Taper, center, half):
    ends = 1.0 + node.rate * np.stack([center[:, 2] - half[:, 2], center[:, 2] + half[:, 2]])
    s_lo = np.maximum(ends.min(axis=0), TAPER_MIN_SCALE)
    s_hi = np.maximum(ends.max(axis=0), TAPER_MIN_SCALE)
    lo_xy, hi_xy = center[:, :2] - half[:, :2], center[:, :2] + half[:, :2]
    quotients = np.stack([lo_xy / s_lo[:, None], lo_xy / s_hi[:, None],
                          hi_xy / s_lo[:, None], hi_xy / s_hi[:, None]])
    q_lo, q_hi = quotients.min(axis=0), quotients.max(axis=0)
    q_center = np.column_stack([(q_lo + q_hi) / 2, center[:, 2]])
    q_half = np.column_stack([(q_hi - q_lo) / 2, half[:, 2]])
    lo, hi = _interval(node.child, q_center, q_half)
    return lo / node.lipschitz, hi / node.lipschitz


@_interval.register
def _mirror(node: n.Mirror, center, half):
    q_center, q_half = center.copy(), half.copy()
    for axis in node.axes:
        i = AXIS_INDEX[axis]
        a_lo, a_hi = _abs_range(center[:, i] - half[:, i], center[:, i] + half[:, i])
        q_center[:, i], q_half[:, i] = (a_lo + a_hi) / 2, (a_hi - a_lo) / 2
    return _interval(node.child, q_center, q_half)


@_interval.register
def _repeat(node: n.Repeat, center, half):
    spacing = np.asarray(node.spacing)
    cell_lo, cell_hi = repeat_cell(node, center - half), repeat_cell(node, center + half)
    low, high = (-np.inf, np.inf) if node.count is None else repeat_range(node, center)
    result = None
    for offset in product(*(range(-k, k + 1) for k in node.neighbours)):
        # The copy index is non-decreasing in p, so q = p − s·copy(p) lies in
        # [lo − s·copy(hi), hi − s·copy(lo)]; the field is the minimum over the offsets.
        copy_lo = np.clip(cell_lo + np.asarray(offset), low, high)
        copy_hi = np.clip(cell_hi + np.asarray(offset), low, high)
        q_lo, q_hi = center - half - spacing * copy_hi, center + half - spacing * copy_lo
        lo, hi = _interval(node.child, (q_lo + q_hi) / 2, (q_hi - q_lo) / 2)
        result = (lo, hi) if result is None else (np.minimum(result[0], lo), np.minimum(result[1], hi))
    return result
