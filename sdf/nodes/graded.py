"""Field-driven parameters (SPEC §6.2): a lattice's period, thickness or offset, a shell's
thickness or an offset's distance that follows another node's field.

A graded parameter is u + (v − u)·clamp((f(p) − a)/(b − a), 0, 1), with f the field of its map
node at p. The map node is part of the tree (``Node.children_nodes`` lists it after the shape's
own children) but not part of the shape: its surface is never meshed, only its values are read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sdf.nodes.base import Node

OVER_SLACK = 4.0 * float(np.finfo(np.float64).eps)  # relative slack of ``over`` (see there)


@dataclass(frozen=True, eq=False)
class Graded:
    """A parameter that follows ``field``: u where f ≤ a (f ≥ a if b < a), v past b, linear
    between. Values are computed in float64 whatever the points' dtype.

    >>> from sdf.nodes import Sphere
    >>> g = Graded(Sphere(radius=1.0), a=0.0, b=-1.0, u=0.02, v=0.2)
    >>> g.at(np.array([0.5, 0.0, -0.5, -2.0])).round(6).tolist()
    [0.02, 0.02, 0.11, 0.2]
    >>> [round(float(x), 6) for x in g.over(-0.5, 0.25)]  # f in [−0.5, 0.25]
    [0.02, 0.11]
    """

    field: Node  # the map's node; its field value f(p) drives the parameter
    a: float  # "from": [a, b], with a ≠ b
    b: float
    u: float  # "to": [u, v], the parameter's values at f = a and f = b
    v: float

    @property
    def low(self) -> float:
        """The smallest value the parameter takes."""
        return min(self.u, self.v)

    @property
    def high(self) -> float:
        """The largest value the parameter takes."""
        return max(self.u, self.v)

    @property
    def gain(self) -> float:
        """|d parameter / d f| where the map is not clamped: |v − u| / |b − a|."""
        return abs(self.v - self.u) / abs(self.b - self.a)

    def at(self, f) -> np.ndarray:
        """The parameter where the map's field is ``f`` (float64; exactly v past b)."""
        t = np.clip((np.asarray(f, dtype=np.float64) - self.a) / (self.b - self.a), 0.0, 1.0)
        return np.where(t >= 1.0, self.v, self.u + (self.v - self.u) * t)

    def over(self, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """Range (low, high) of ``at(f)`` for f in [lo, hi] elementwise. ``at`` is monotone in f
        up to the last rounding step (u + (v − u)·t against v), which the slack covers."""
        x, y = self.at(lo), self.at(hi)
        slack = OVER_SLACK * max(abs(self.u), abs(self.v))
        return np.minimum(x, y) - slack, np.maximum(x, y) + slack

    def derivative(self, f) -> np.ndarray:
        """d(parameter)/df at ``f``: (v − u)/(b − a) where the clamp is not active, else 0."""
        r = (np.asarray(f, dtype=np.float64) - self.a) / (self.b - self.a)
        return np.where((r > 0.0) & (r < 1.0), (self.v - self.u) / (self.b - self.a), 0.0)


def is_graded(value) -> bool:
    """Whether a node's parameter is a map (else it is a plain number)."""
    return type(value) is Graded
