"""Skeletal primitives and the BlobTree blend."""

from dataclasses import dataclass

import numpy as np

from sdf.nodes.base import Node, Vec3


@dataclass(frozen=True, eq=False)
class Skeleton(Node):
    """A thick skeleton: alone, its surface lies at ``radius`` from the skeleton curve.

    Curves (bezier, catmull_rom) are sampled once at load time into ``polyline`` — the dense
    polyline that is actually evaluated — with one radius per polyline point in ``radii``.
    """

    shape: str  # point | segment | polyline | bezier | catmull_rom
    points: tuple[Vec3, ...]  # control points as given
    radius: float | tuple[float, ...]  # as given: one value or one per control point
    kernel: str = "wyvill"  # wyvill | blinn | metaball | soft_object (used inside a blend)
    falloff: float = 2.0  # kernel support as a multiple of the radius (> 1)
    weight: float = 1.0  # potential weight in a blend; negative carves
    polyline: np.ndarray = None  # (P, 3) evaluated skeleton (P = 1 for a point)
    radii: np.ndarray = None  # (P,) radius at each polyline point
    radius_slope: float = 0.0  # largest |dr/ds| along the polyline (enters the slope bound)


@dataclass(frozen=True, eq=False)
class Blend(Node):
    """BlobTree sum: F = Σ wᵢ Kᵢ, surface F = iso; the field is (iso − F)·scale (negative inside).

    Children that are not skeletons enter through ``kernel`` applied to their own signed distance,
    with a potential reaching ``reach`` outside their surface.
    """

    children: tuple[Node, ...]
    iso: float = 0.5  # level of the summed potential that is the surface, in (0, 1)
    kernel: str = "wyvill"  # kernel for children that are not skeletons
    reach: float = 0.25  # how far outside its surface a non-skeleton child's potential reaches
    scale: float = 1.0  # makes the field's slope about 1 at a lone child's surface (set at load)
