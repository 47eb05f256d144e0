"""Immutable node dataclasses: the evaluated form of a scene.

Nodes are plain frozen data. Evaluators (point, interval, gradient, bounds) live in their own
modules and dispatch on the node's class, so a node type is added by adding one dataclass here and
one small function per evaluator.
"""

from sdf.nodes.base import Node, Vec3
from sdf.nodes.graded import Graded
from sdf.nodes.lattices import Diamond, Gyroid, Lattice, SchwarzP
from sdf.nodes.operators import (
    Complement,
    Difference,
    Intersection,
    Morph,
    Offset,
    Redistance,
    Shell,
    Union,
)
from sdf.nodes.primitives import (
    Box,
    Capsule,
    Cone,
    Cylinder,
    Ellipsoid,
    Plane,
    Sphere,
    Superellipsoid,
    Torus,
)
from sdf.nodes.skeletal import Blend, Skeleton
from sdf.nodes.triangles import TriangleMesh
from sdf.nodes.warps import Bend, Mirror, Repeat, Taper, Transform, Twist

__all__ = [
    "Bend", "Blend", "Box", "Capsule", "Complement", "Cone", "Cylinder", "Diamond", "Difference",
    "Ellipsoid", "Graded", "Gyroid", "Intersection", "Lattice", "Mirror", "Morph", "Node", "Offset", "Plane",
    "Redistance", "Repeat", "SchwarzP", "Shell", "Skeleton", "Sphere", "Superellipsoid", "Taper", "Torus",
    "Transform", "TriangleMesh", "Twist", "Union", "Vec3",
]
