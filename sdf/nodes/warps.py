"""Space warps: the child is evaluated at a mapped point.

Warps that are not isometries divide the child's field by ``lipschitz``, the largest stretch of
their map over the region that matters (the warp's own bounds with a margin), so the slope bound
of the child carries over unchanged there.
"""

from dataclasses import dataclass

from sdf.nodes.base import Node, Vec3


@dataclass(frozen=True, eq=False)
class Transform(Node):
    """p_child = S⁻¹ Rᵀ (p − translate); field = min(scale) · f_child(p_child)."""

    child: Node
    translate: Vec3 = (0.0, 0.0, 0.0)
    rotation: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    scale: Vec3 = (1.0, 1.0, 1.0)


@dataclass(frozen=True, eq=False)
class Twist(Node):
    """Rotates the child about z by rate·z: p_child = Rz(−rate·z) p."""

    child: Node
    rate: float  # degrees per unit length along z
    lipschitz: float = 1.0  # stretch of the map over the child's region (computed at load)


@dataclass(frozen=True, eq=False)
class Bend(Node):
    """Bends the child's x axis in the xz-plane: p_child = Ry(rate·x) p (rotation in xz)."""

    child: Node
    rate: float  # degrees per unit length along x
    lipschitz: float = 1.0


@dataclass(frozen=True, eq=False)
class Taper(Node):
    """Scales the child's cross-section by s(z) = 1 + rate·z: p_child = (x/s, y/s, z)."""

    child: Node
    rate: float  # scale change per unit length along z
    lipschitz: float = 1.0


@dataclass(frozen=True, eq=False)
class Mirror(Node):
    child: Node
    axes: tuple[str, ...]  # subset of "x", "y", "z": f(x, …) = f_child(|x|, …)


@dataclass(frozen=True, eq=False)
class Repeat(Node):
    """Copies of the child spaced by ``spacing``: the union of the copies (min of their fields)."""

    child: Node
    spacing: Vec3
    count: tuple[int, int, int] | None = None  # copies per axis, centred; None: infinite
    # copies on each side of a point's own cell that may reach into that cell (0 when the child
    # fits in its cell; computed at load from the child's bounds)
    neighbours: tuple[int, int, int] = (0, 0, 0)
