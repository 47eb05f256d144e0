"""Triply periodic minimal-surface lattices (unbounded)."""

from dataclasses import dataclass

from sdf.nodes.base import Node
from sdf.nodes.graded import Graded


@dataclass(frozen=True, eq=False)
class Lattice(Node):
    """Common keys. The field is (g − offset)/gradient_scale, so it is close to a distance near
    the surface; with thickness > 0 it becomes the sheet |·| − thickness/2. Each key may be
    graded (a ``Graded`` map): the value at p is then the uniform lattice's with the keys at p."""

    period: float | Graded  # length of one cell
    thickness: float | Graded = 0.0  # 0: the network g < offset; > 0: a wall of about this thickness
    offset: float | Graded = 0.0  # level of g that is the surface

    @property
    def graded(self) -> bool:
        """Whether any key is a map (else the uniform lattice's own, faster path)."""
        return type(self.period) is Graded or type(self.thickness) is Graded or type(self.offset) is Graded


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
