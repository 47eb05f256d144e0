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
