"""Booleans and other operators that combine or modify whole fields."""

from dataclasses import dataclass

from sdf.nodes.base import Node
from sdf.nodes.graded import Graded


@dataclass(frozen=True, eq=False)
class Union(Node):
    children: tuple[Node, ...]
    smooth: float = 0.0  # polynomial smooth-min radius k; 0 is the sharp min


@dataclass(frozen=True, eq=False)
class Intersection(Node):
    children: tuple[Node, ...]
    smooth: float = 0.0


@dataclass(frozen=True, eq=False)
class Difference(Node):
    children: tuple[Node, ...]  # the first minus all the rest
    smooth: float = 0.0


@dataclass(frozen=True, eq=False)
class Complement(Node):
    child: Node


@dataclass(frozen=True, eq=False)
class Morph(Node):
    children: tuple[Node, Node]
    t: float = 0.5  # 0 is the first child, 1 the second


@dataclass(frozen=True, eq=False)
class Shell(Node):
    child: Node
    thickness: float | Graded  # wall width, centred on the child's surface


@dataclass(frozen=True, eq=False)
class Offset(Node):
    child: Node
    distance: float | Graded  # positive grows, negative shrinks


@dataclass(frozen=True, eq=False)
class Redistance(Node):
    """The Euclidean distance to the child's surface: the signed distance to the child's own mesh
    at ``resolution`` over the child's bounds (``sdf.mesh.redistance`` builds and caches it).

    It turns a field that is not a distance (a blend, a warp, a non-uniform scale) into one, so
    "distance to the boundary" means what it says. Its inside is the mesh's, which is the child's
    except within the mesh's error of the surface (under a cell of that resolution).
    """

    child: Node
    resolution: int = 128  # cells along the longest side of the child's bounds
    key: str = ""  # content key of the child and resolution (the per-process cache of its mesh)
