"""Triply periodic minimal-surface lattices (unbounded)."""

from dataclasses import dataclass

from sdf.nodes.base import Node


@dataclass(frozen=True, eq=False)
class Lattice(Node):
    """Common keys. The field is (g − offset)/gradient_scale, so it is close to a distance near
    the surface; with thickness > 0 it becomes the sheet |·| − thickness/2."""

    period: float  # length of one cell
    thickness: float = 0.0  # 0: the network g < offset; > 0: a wall of about this thickness
    offset: float = 0.0  # level of g that is the surface


@dataclass(frozen=True, eq=False)
class Gyroid(Lattice):
    pass


@dataclass(frozen=True, eq=False)
class SchwarzP(Lattice):
    pass


@dataclass(frozen=True, eq=False)
class Diamond(Lattice):
    pass


# Mean |∇g| over the level set g = 0 (unit period 2π); max |∇g| is √3 for all three. The field
# divides g by it so it is close to a distance near the surface.
LATTICE_GRADIENT = {Gyroid: 1.529, SchwarzP: 1.312, Diamond: 1.493}
