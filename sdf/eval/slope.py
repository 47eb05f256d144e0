"""Slope (Lipschitz) bounds: ``lipschitz(node)`` ≥ |∇f| over the region that matters.

Exact distances have slope 1. Warps that are not isometries measure their map's largest stretch
over their own bounds with a margin (``stretch``), and divide by it, so the bound carries over.
``math.inf`` means no bound is known (pruning must then rely on interval bounds alone).
"""

from __future__ import annotations

import math
from functools import singledispatch

import numpy as np

from sdf import nodes as n
from sdf.eval.bounds import bounds, radial_extent
from sdf.eval.interval import LATTICE_G_BOUND
from sdf.eval.kernels import MAX_SLOPE, surface_level
from sdf.eval.point import TAU
from sdf.nodes.graded import is_graded
from sdf.nodes.lattices import LATTICE_GRADIENT
from sdf.nodes.warps import TAPER_MIN_SCALE

REGION_MARGIN = 0.25  # the stretch is measured over the warp's bounds grown by this fraction


@singledispatch
def lipschitz(node: n.Node) -> float:
    """An upper bound of |∇f| (inf when unknown)."""
    raise TypeError(f"no slope bound for node type {type(node).__name__}")


@lipschitz.register
def _exact(node: n.Sphere | n.Box | n.Cylinder | n.Cone | n.Capsule | n.Torus | n.Plane | n.Ellipsoid):
    return 1.0


@lipschitz.register
def _superellipsoid(node: n.Superellipsoid):
    return 1.0 if max(node.exponents) <= 2.0 else math.inf


@lipschitz.register
def _lattice(node: n.Lattice):
    if node.graded:
        return graded_lattice_slope(node)
    return math.sqrt(3.0) / LATTICE_GRADIENT[type(node)]


def map_slope(value) -> float:
    """Bound of |∇P| for a parameter: 0 for a number, |v − u|/|b − a| × the map field's slope
    (the clamp is 1-Lipschitz); inf when the map's slope is unknown."""
    if not is_graded(value):
        return 0.0
    slope = lipschitz(value.field)
    return value.gain * slope if value.gain > 0 else 0.0


def _high(value) -> float:
    return value.high if is_graded(value) else value


def _low(value) -> float:
    return value.low if is_graded(value) else value


def graded_lattice_slope(node: n.Lattice) -> float:
    """|∇f| for f = P·(g(θ) − O)/(2π·LG), θ = 2πp/P (sdf.eval.gradient._graded_lattice):
    ≤ √3/LG · (1 + |∇P|·|p|/P) + |∇P|·(|g| + |O|)/(2π·LG) + P·|∇O|/(2π·LG) + |∇T|/2.

    |p| is bounded where ∇P can be non-zero, where the period map is not clamped: there its
    field is below max(a, b), inside bounds(map field, max(a, b)) (inf if that is unbounded).
    A graded thickness that can be both 0 and positive switches between network and sheet, a
    jump: inf.
    """
    scale = LATTICE_GRADIENT[type(node)]
    thickness = node.thickness
    if is_graded(thickness) and thickness.low <= 0 < thickness.high:
        return math.inf
    s_period, s_thickness, s_offset = (map_slope(k) for k in (node.period, thickness, node.offset))
    slope = math.sqrt(3.0) / scale + 0.5 * s_thickness + _high(node.period) * s_offset / (TAU * scale)
    if s_period > 0:
        period = node.period
        box = bounds(period.field, max(period.a, period.b))
        if box is None:
            return math.inf
        reach = float(np.linalg.norm(np.maximum(np.abs(box[0]), np.abs(box[1]))))
        top = max(abs(_low(node.offset)), abs(_high(node.offset)))
        slope += s_period * (math.sqrt(3.0) * reach / (period.low * scale)
                             + (LATTICE_G_BOUND[type(node)] + top) / (TAU * scale))
    return slope if math.isfinite(slope) else math.inf


@lipschitz.register
def _skeleton(node: n.Skeleton):
    return 1.0 + node.radius_slope


def potential_slope(child: n.Node, blend: n.Blend) -> float:
    """Bound of |∇(potential)| of one blend child, before the blend's scale."""
    if isinstance(child, n.Skeleton):
        level = surface_level(child.kernel, 1.0 / child.falloff, blend.iso)
        r_min = float(child.radii.min())
        grad_u = (1.0 + child.falloff * child.radius_slope) / (child.falloff * r_min)
        return abs(child.weight) * level * MAX_SLOPE[child.kernel] * grad_u
    level = surface_level(blend.kernel, 0.5, blend.iso)
    return level * MAX_SLOPE[blend.kernel] * lipschitz(child) / (2.0 * blend.reach)


def blend_scale(blend: n.Blend) -> float:
    """The blend's field scale: a lone child's potential gets slope at most 1."""
    slopes = [potential_slope(c, blend) for c in blend.children]
    return 1.0 / max(slopes) if all(math.isfinite(s) for s in slopes) else 1.0


@lipschitz.register
def _blend(node: n.Blend):
    return node.scale * sum(potential_slope(c, node) for c in node.children)


@lipschitz.register
def _booleans(node: n.Union | n.Intersection | n.Difference):
    return max(lipschitz(c) for c in node.children)


@lipschitz.register
def _pass_through(node: n.Complement | n.Transform | n.Mirror | n.Repeat):
    return lipschitz(node.child)


@lipschitz.register
def _shell(node: n.Shell):
    return lipschitz(node.child) + 0.5 * map_slope(node.thickness)  # |c| − T/2


@lipschitz.register
def _offset(node: n.Offset):
    return lipschitz(node.child) + map_slope(node.distance)  # c − D


@lipschitz.register
def _morph(node: n.Morph):
    # A child with no weight adds nothing (not 0·inf = nan for an unbounded slope).
    return sum(w * lipschitz(c) for w, c in zip((1.0 - node.t, node.t), node.children) if w > 0)


@lipschitz.register
def _warp(node: n.Twist | n.Bend | n.Taper):
    return lipschitz(node.child) if bounds(node.child) is not None else math.inf


def _region(node: n.Node):
    """The node's own bounds grown by REGION_MARGIN of their largest side (None if unbounded)."""
    box = bounds(node)
    if box is None:
        return None
    margin = REGION_MARGIN * float(np.max(box[1] - box[0])) + 1e-9
    return box[0] - margin, box[1] + margin


def stretch(node: n.Twist | n.Bend | n.Taper) -> float:
    """Largest stretch ‖J‖ of the warp's map p ↦ p_child over the region that matters: the warp's
    own (world) bounds with a margin, where the mesher samples. 1 if it is unbounded.

    The region is taken in world space because a world point near the surface can map far from
    the child's own bounds (a taper that pinches maps small world radii to large child radii).
    """
    region = _region(node)  # bounds(node) at pad 0 do not depend on the stretch itself
    if region is None:
        return 1.0
    if isinstance(node, n.Twist):
        c = abs(math.radians(node.rate)) * radial_extent(region, (0, 1))
        return math.sqrt(1.0 + c * c / 2.0 + c * math.sqrt(1.0 + c * c / 4.0))
    if isinstance(node, n.Bend):
        return 1.0 + abs(math.radians(node.rate)) * radial_extent(region, (0, 2))
    # p_child = (x/s, y/s, z): ‖J‖ ≤ max(1, 1/s) + |rate|·ρ/s² with ρ the world radius.
    ends = 1.0 + node.rate * np.array([region[0][2], region[1][2]])
    s_min = max(float(ends.min()), TAPER_MIN_SCALE)
    return max(1.0, 1.0 / s_min) + abs(node.rate) * radial_extent(region, (0, 1)) / (s_min * s_min)
