"""The common base of every node and the operator sugar (``a | b``, ``a & b``, ``a - b``, ``~a``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sdf.nodes.graded import Graded

if TYPE_CHECKING:
    from sdf.mesh.indexed import Mesh

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Node:
    """Base of all nodes: a scalar field over R^3, negative inside.

    Nodes are frozen dataclasses; ``a | b``, ``a & b``, ``a - b`` and ``~a`` build a union, an
    intersection, a difference and a complement. Calling a node evaluates it at points (N, 3).

    >>> from sdf.nodes import Box, Sphere
    >>> shape = Sphere(radius=1.0) | Box(size=(1.0, 1.0, 3.0))
    >>> type(shape).__name__, len(shape.children_nodes())
    ('Union', 2)
    >>> shape([[0.0, 0.0, 1.25], [0.0, 0.0, 2.0]])
    array([-0.25,  0.5 ])
    >>> (~shape)([[0.0, 0.0, 2.0]])
    array([-0.5])
    """

    # The node's own surface colour, sRGB in 0..1 (SPEC §6.3: it overrides its subtree's), or
    # None. Keyword-only, so every subclass keeps its positional fields; only sdf.eval.color reads it.
    color: tuple[float, float, float] | None = field(default=None, kw_only=True, repr=False)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Field values at ``points`` (N, 3): f < 0 inside, f > 0 outside."""
        from sdf.eval.point import evaluate

        return evaluate(self, points)

    def children_nodes(self) -> tuple[Node, ...]:
        """The direct child nodes, in order (empty for primitives), then the nodes of graded
        parameters (``map_nodes``): tree walks (sizes, costs) see every node evaluated."""
        maps = self.map_nodes()
        if hasattr(self, "children"):
            return (*self.children, *maps)
        if hasattr(self, "child"):
            return (self.child, *maps)
        return maps

    def map_nodes(self) -> tuple[Node, ...]:
        """The nodes whose fields drive this node's graded parameters (SPEC §6.2), in key order:
        evaluated for their values only, never part of the shape."""
        return tuple(v.field for v in self.__dict__.values() if type(v) is Graded)

    def mesh(self, resolution: int = 128, bounds=None, method: str = "auto", **options) -> Mesh:
        """Polygonize this node; see :func:`sdf.mesh`."""
        from sdf.mesh import mesh

        return mesh(self, resolution=resolution, bounds=bounds, method=method, **options)

    def __or__(self, other: Node) -> Node:
        from sdf.nodes.operators import Union

        return Union(children=(self, other))

    def __and__(self, other: Node) -> Node:
        from sdf.nodes.operators import Intersection

        return Intersection(children=(self, other))

    def __sub__(self, other: Node) -> Node:
        from sdf.nodes.operators import Difference

        return Difference(children=(self, other))

    def __invert__(self) -> Node:
        from sdf.nodes.operators import Complement

        return Complement(child=self)
