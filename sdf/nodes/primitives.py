"""Primitive solids. All are exact signed distances except where a field comment says otherwise."""

from dataclasses import dataclass

from sdf.nodes.base import Node, Vec3

ORIGIN: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class Sphere(Node):
    radius: float  # > 0
    center: Vec3 = ORIGIN


@dataclass(frozen=True, eq=False)
class Ellipsoid(Node):
    """Field min(radii)·(|p/radii| − 1): exact surface, 1-Lipschitz, not a true distance."""

    radii: Vec3  # semi-axes a, b, c > 0
    center: Vec3 = ORIGIN


@dataclass(frozen=True, eq=False)
class Box(Node):
    size: Vec3  # full edge lengths
    center: Vec3 = ORIGIN
    rounding: float = 0.0  # edge radius, at most half the smallest edge


@dataclass(frozen=True, eq=False)
class Cylinder(Node):
    radius: float
    height: float  # along z, capped, centred on center
    center: Vec3 = ORIGIN


@dataclass(frozen=True, eq=False)
class Cone(Node):
    radius: float  # base radius; base at z = center − height/2, apex at center + height/2
    height: float
    center: Vec3 = ORIGIN


@dataclass(frozen=True, eq=False)
class Capsule(Node):
    a: Vec3
    b: Vec3
    radius: float


@dataclass(frozen=True, eq=False)
class Torus(Node):
    major_radius: float  # circle of centres, in the xy-plane
    minor_radius: float  # tube radius
    center: Vec3 = ORIGIN


@dataclass(frozen=True, eq=False)
class Plane(Node):
    normal: Vec3  # unit normal (normalised when loaded)
    offset: float = 0.0  # inside is dot(normal, p) < offset


@dataclass(frozen=True, eq=False)
class Superellipsoid(Node):
    """Barr superellipsoid; field scale·(F^(e1/2) − 1), a gauge function of the scaled point.

    ``scale`` makes the field 1-Lipschitz when both exponents are ≤ 2 (convex shapes); above 2 the
    shape has cusps and the slope is unbounded there, so pruning must rely on interval bounds.
    """

    radii: Vec3
    exponents: tuple[float, float]  # (e1 north-south, e2 east-west), each in [0.05, 4]
    center: Vec3 = ORIGIN
    scale: float = 1.0  # min(radii) × in-radius of the unit shape (computed at load)
