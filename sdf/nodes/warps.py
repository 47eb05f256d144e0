"""Space warps: the child is evaluated at a mapped point.

Warps that are not isometries divide the child's field by ``lipschitz``, the largest stretch of
their map over the region that matters (the warp's own bounds with a margin), so the slope bound
of the child carries over unchanged there.
"""

from dataclasses import dataclass

import numpy as np

from sdf.nodes.base import Node, Vec3

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}  # Mirror's axis names
TAPER_MIN_SCALE = 0.05  # Taper's cross-section scale is clamped here so the map stays invertible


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


def taper_scale(node: Taper, z):
    """Taper's cross-section scale s(z) = 1 + rate·z, clamped at TAPER_MIN_SCALE."""
    return np.maximum(1.0 + node.rate * z, TAPER_MIN_SCALE)


def repeat_cell(node: Repeat, p: np.ndarray) -> np.ndarray:
    """Index of the copy that owns each point (N, 3), as offsets from the centre copy."""
    spacing = np.asarray(node.spacing, dtype=p.dtype)
    if node.count is None:
        return np.round(p / spacing)
    half = (np.asarray(node.count, dtype=p.dtype) - 1.0) * 0.5
    return np.clip(np.round(p / spacing + half), 0.0, 2.0 * half) - half


def repeat_range(node: Repeat, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first and last copy index per axis (as offsets from the centre copy)."""
    half = (np.asarray(node.count, dtype=p.dtype) - 1.0) * 0.5
    return -half, half
