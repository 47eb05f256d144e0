"""Conservative bounding boxes: ``bounds(node, pad)`` contains every point where f ≤ pad.

``None`` means unbounded. The ``pad`` level is what makes the rules sound for fields that are not
distances: an offset asks its child for the set where f ≤ pad + distance, a shell for f ≤ pad + t/2,
a warp that divides by its stretch L for f ≤ pad·L, and so on.
"""

from __future__ import annotations

import math
from functools import singledispatch
from itertools import product

import numpy as np

from sdf import nodes as n
from sdf.nodes.graded import is_graded
from sdf.nodes.warps import AXIS_INDEX, taper_scale

Box = tuple[np.ndarray, np.ndarray]


def _box(lo, hi) -> Box:
    return np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)


def _around(center, half) -> Box:
    c, h = np.asarray(center, dtype=np.float64), np.asarray(half, dtype=np.float64)
    return c - h, c + h


def union_box(boxes: list[Box | None]) -> Box | None:
    if not boxes or any(b is None for b in boxes):
        return None
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def intersect_box(boxes: list[Box | None]) -> Box | None:
    known = [b for b in boxes if b is not None]
    if not known:
        return None
    lo, hi = np.max([b[0] for b in known], axis=0), np.min([b[1] for b in known], axis=0)
    return lo, np.maximum(hi, lo)  # an empty intersection collapses to a point, not an error


def box_corners(box: Box) -> np.ndarray:
    return np.array([[box[i][0], box[j][1], box[k][2]] for i, j, k in product((0, 1), repeat=3)])


@singledispatch
def bounds(node: n.Node, pad: float = 0.0) -> Box | None:
    """A box (lo, hi) containing {p : f(p) ≤ pad}, or None when that set is unbounded.

    The box is conservative (it may be larger than the set, never smaller), and sound for
    fields that are not distances: each rule asks its children for the level that matters.

    Parameters
    ----------
    node : Node
        The root of the tree.
    pad : float, optional
        The level set to bound (default 0: the solid itself). A positive ``pad`` grows the box
        to hold every point where f ≤ pad.

    Returns
    -------
    tuple of numpy.ndarray or None
        ``(lo, hi)``, two float64 arrays of shape (3,), or None when the set is unbounded (a
        plane, lattice, complement or infinite repeat not cut by an intersection).

    Raises
    ------
    TypeError
        If the node's type has no bounds rule.

    Examples
    --------
    >>> from sdf.nodes import Box, Plane, Sphere
    >>> bounds(Sphere(radius=1.0, center=(1.0, 0.0, 0.0)))
    (array([ 0., -1., -1.]), array([2., 1., 1.]))
    >>> bounds(Sphere(radius=1.0), pad=0.5)
    (array([-1.5, -1.5, -1.5]), array([1.5, 1.5, 1.5]))
    >>> bounds(Plane(normal=(0.0, 0.0, 1.0))) is None
    True
    >>> bounds(Plane(normal=(0.0, 0.0, 1.0)) & Box(size=(2.0, 2.0, 2.0)))
    (array([-1., -1., -1.]), array([1., 1., 1.]))
    """
    raise TypeError(f"no bounds for node type {type(node).__name__}")


@bounds.register
def _sphere(node: n.Sphere, pad=0.0):
    return _around(node.center, [max(node.radius + pad, 0.0)] * 3)


@bounds.register
def _ellipsoid(node: n.Ellipsoid, pad=0.0):
    growth = max(1.0 + pad / min(node.radii), 0.0)
    return _around(node.center, np.asarray(node.radii) * growth)


@bounds.register
def _superellipsoid(node: n.Superellipsoid, pad=0.0):
    growth = max(1.0 + pad / node.scale, 0.0)  # the gauge is homogeneous: {G ≤ s} = s·shape
    return _around(node.center, np.asarray(node.radii) * growth)


@bounds.register
def _box_node(node: n.Box, pad=0.0):
    return _around(node.center, np.maximum(np.asarray(node.size) * 0.5 + pad, 0.0))


@bounds.register
def _cylinder(node: n.Cylinder, pad=0.0):
    r = node.radius + pad
    return _around(node.center, np.maximum([r, r, node.height * 0.5 + pad], 0.0))


@bounds.register
def _cone(node: n.Cone, pad=0.0):
    r = node.radius + pad
    return _around(node.center, np.maximum([r, r, node.height * 0.5 + pad], 0.0))


@bounds.register
def _capsule(node: n.Capsule, pad=0.0):
    r = max(node.radius + pad, 0.0)
    ends = np.array([node.a, node.b], dtype=np.float64)
    return ends.min(axis=0) - r, ends.max(axis=0) + r


@bounds.register
def _torus(node: n.Torus, pad=0.0):
    r = max(node.minor_radius + pad, 0.0)
    return _around(node.center, [node.major_radius + r, node.major_radius + r, r])


@bounds.register
def _unbounded(node: n.Plane | n.Lattice | n.Complement, pad=0.0):
    return None


@bounds.register
def _skeleton(node: n.Skeleton, pad=0.0):
    r = max(float(node.radii.max()) + pad, 0.0)
    return node.polyline.min(axis=0) - r, node.polyline.max(axis=0) + r


def potential_support(child: n.Node, blend: n.Blend) -> Box | None:
    """Box outside which the child's potential in ``blend`` is zero (its kernel's support)."""
    if isinstance(child, n.Skeleton):
        r = float(child.radii.max()) * child.falloff  # k(u) = 0 for u = d/(falloff·r) ≥ 1
        return child.polyline.min(axis=0) - r, child.polyline.max(axis=0) + r
    return bounds(child, blend.reach)  # beyond f = reach the kernel is zero


@bounds.register
def _blend(node: n.Blend, pad=0.0):
    # f ≤ pad ⟺ F ≥ iso − pad/scale; that needs some positive potential unless iso − pad/scale ≤ 0.
    if node.iso - pad / node.scale <= 0:
        return None
    positive = [c for c in node.children if not (isinstance(c, n.Skeleton) and c.weight <= 0)]
    if not positive:
        return _around([0, 0, 0], [0, 0, 0])
    return union_box([potential_support(c, node) for c in positive])


@bounds.register
def _union(node: n.Union, pad=0.0):
    return union_box([bounds(c, pad + node.smooth) for c in node.children])


@bounds.register
def _intersection(node: n.Intersection, pad=0.0):
    return intersect_box([bounds(c, pad) for c in node.children])


@bounds.register
def _difference(node: n.Difference, pad=0.0):
    return bounds(node.children[0], pad)


@bounds.register
def _morph(node: n.Morph, pad=0.0):
    # (1−t)a + t·b ≤ pad needs a ≤ pad or b ≤ pad.
    return union_box([bounds(c, pad) for c in node.children])


@bounds.register
def _shell(node: n.Shell, pad=0.0):  # a graded thickness: its largest value (f ≥ |c| − T/2)
    return bounds(node.child, pad + _largest(node.thickness) * 0.5)


@bounds.register
def _offset(node: n.Offset, pad=0.0):  # a graded distance: its largest value (f ≥ c − D)
    return bounds(node.child, pad + _largest(node.distance))


def _largest(value) -> float:
    """A parameter's largest value: the number, or the larger end of its map."""
    return value.high if is_graded(value) else value


def transform_points(node: n.Transform, q: np.ndarray) -> np.ndarray:
    """Maps child-space points to world space (the inverse of the evaluator's map)."""
    return (q * np.asarray(node.scale)) @ np.asarray(node.rotation).T + np.asarray(node.translate)


@bounds.register
def _transform(node: n.Transform, pad=0.0):
    child = bounds(node.child, pad / min(node.scale))
    if child is None:
        return None
    world = transform_points(node, box_corners(child))
    return world.min(axis=0), world.max(axis=0)


def radial_extent(box: Box, axes: tuple[int, int]) -> float:
    """Largest distance from the axis through the origin orthogonal to ``axes``."""
    i, j = axes
    ri = max(abs(box[0][i]), abs(box[1][i]))
    rj = max(abs(box[0][j]), abs(box[1][j]))
    return math.hypot(ri, rj)


@bounds.register
def _twist(node: n.Twist, pad=0.0):
    child = bounds(node.child, pad * node.lipschitz)
    if child is None:
        return None
    r = radial_extent(child, (0, 1))  # the twist keeps the distance from the z axis and z
    return np.array([-r, -r, child[0][2]]), np.array([r, r, child[1][2]])


@bounds.register
def _bend(node: n.Bend, pad=0.0):
    child = bounds(node.child, pad * node.lipschitz)
    if child is None:
        return None
    r = radial_extent(child, (0, 2))  # the bend rotates in xz: keeps |(x, z)| and y
    return np.array([-r, child[0][1], -r]), np.array([r, child[1][1], r])


@bounds.register
def _taper(node: n.Taper, pad=0.0):
    child = bounds(node.child, pad * node.lipschitz)
    if child is None:
        return None
    s = taper_scale(node, np.array([child[0][2], child[1][2]]))
    s_max = float(s.max())  # s(z) is linear in z, so the extremes are at the ends
    xy = np.maximum(np.abs(child[0][:2]), np.abs(child[1][:2])) * s_max
    return np.array([-xy[0], -xy[1], child[0][2]]), np.array([xy[0], xy[1], child[1][2]])


@bounds.register
def _mirror(node: n.Mirror, pad=0.0):
    child = bounds(node.child, pad)
    if child is None:
        return None
    lo, hi = child[0].copy(), child[1].copy()
    for axis in node.axes:
        i = AXIS_INDEX[axis]
        # f(x) = f_child(|x|): the set is the child's part at x ≥ 0 and its reflection.
        extent = max(hi[i], 0.0)
        lo[i], hi[i] = -extent, extent
    return lo, hi


@bounds.register
def _repeat(node: n.Repeat, pad=0.0):
    if node.count is None:
        return None
    child = bounds(node.child, pad)
    if child is None:
        return None
    # float64 from the start: a count past int64 (2**64) would make an object array of Python ints
    half = (np.asarray(node.count, dtype=np.float64) - 1.0) * 0.5 * np.asarray(node.spacing)
    return child[0] - half, child[1] + half
