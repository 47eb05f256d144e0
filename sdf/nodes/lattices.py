"""Triply periodic minimal-surface lattices (unbounded)."""

from dataclasses import dataclass, replace
from functools import cached_property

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

    @property
    def thickness_graded(self) -> bool:
        """Whether the thickness alone is a map: the sheet of a uniform network (see ``network``)."""
        return type(self.thickness) is Graded and type(self.period) is not Graded and type(self.offset) is not Graded

    @cached_property
    def network(self) -> "Lattice":
        """The same lattice with thickness 0: f before a sheet's |·| (a thickness-graded
        lattice's value is |f| − thickness/2 of it where the thickness is above 0, else f)."""
        return replace(self, thickness=0.0)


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
