"""``MeshSettings``: every knob of one polygonization, frozen, checked once, cheap to ship.

The library's ``sdf.mesh(node, resolution, bounds, ...)`` builds one from its keywords; the
service builds one from a request and sends it to the worker as it is. What a setting trades off
is written beside it (as libfive's ``BRepSettings`` does). Run-time helpers that are not part of
what the mesh *is* (a progress callback, the executor of the blocks, a stats collector) are not
settings: they are arguments of ``sdf.mesh.mesh_with``.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

from sdf.mesh.grid import parse_bounds

METHODS = ("auto", "dense", "sparse")
BOOLEANS = ("field", "exact")
EXTRACTORS = ("marching_cubes", "dual")
Box = tuple[tuple[float, float, float], tuple[float, float, float]]


def check_decimate(decimate: float | None) -> None:
    """``ValueError`` naming the value unless it is None or a fraction in (0, 1]."""
    if decimate is not None and not (isinstance(decimate, Real) and 0 < decimate <= 1):
        raise ValueError(f"decimate must be a fraction of triangles in (0, 1], got {decimate!r}")


def check_smooth(smooth: int | None) -> None:
    """``ValueError`` naming the value unless it is None or a whole number ≥ 0."""
    if smooth is not None and (isinstance(smooth, bool) or not isinstance(smooth, Integral)
                               or smooth < 0):
        raise ValueError(f"smooth must be a whole number of iterations ≥ 0, got {smooth!r}")


def _box(bounds) -> Box | None:
    """None, {"min": [..], "max": [..]} or a pair of vectors → a pair of float triples."""
    try:
        given = parse_bounds(bounds)
    except TypeError:
        raise ValueError("bounds must be {'min': [x, y, z], 'max': [x, y, z]} with finite numbers") from None
    return None if given is None else (tuple(map(float, given[0])), tuple(map(float, given[1])))


@dataclass(frozen=True)
class MeshSettings:
    """What to polygonize and how; checked on construction (``ValueError`` names the bad value).

    >>> MeshSettings(resolution=64, bounds={"min": [-1, -1, -1], "max": [1, 1, 1]}).bounds
    ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    >>> MeshSettings(method="marching")
    Traceback (most recent call last):
    ...
    ValueError: method must be one of auto, dense, sparse, got 'marching'
    """

    # Cells along the longest side of the bounds. Detail against time and memory: the surface,
    # and so the work and the triangle count, grow with its square.
    resolution: int = 128
    # The box to mesh, ((x, y, z), (x, y, z)); the surface is capped where it leaves the box.
    # None: the scene's own conservative bounds plus 3.5 cells a side (an unbounded scene needs one).
    bounds: Box | None = None
    # "sparse" prunes by interval bounds and is O(surface); "dense" samples every grid point and
    # is O(volume); both give the same mesh bit for bit. "auto" is "sparse".
    method: str = "auto"
    # "field" meshes the field's zero set (booleans are rounded by the grid like everything else);
    # "exact" builds sharp booleans from their children's meshes with manifold3d, so intersection
    # curves stay crisp, at the cost of meshing every child of every boolean separately.
    booleans: str = "field"
    # Precision of the samples: float32 halves the memory of big grids but rounds the field.
    dtype: type = np.float64
    # Fraction of the triangles to keep, in (0, 1] (None: all): a lighter file for a surface
    # that deviates by about a cell more; the result stays closed, manifold and of the same volume.
    decimate: float | None = None
    # Taubin smoothing iterations (None or 0: none): softer facets, sharp edges rounded further;
    # the volume is restored afterwards.
    smooth: int | None = None
    # "marching_cubes" (Lewiner's): fast, rounds every sharp edge and corner by up to half a cell.
    # "dual" (sdf.mesh.dual): vertices from the crossings and the field's gradients, so edges and
    # corners stay sharp and the volume is within a few hundredths of a percent, with the same
    # guarantees and no self-intersection, at ~20-30x marching cubes' time (S2 at 128-256³: one
    # thread of numpy for the vertices, fans, flips and exact crossing checks) and twice its triangles.
    extractor: str = "marching_cubes"
    # With "dual" only: a tolerance in cells (0: none). Where the surface moves by less than this,
    # edges are collapsed (manifold3d's simplify), so flat faces take few triangles; sharp edges'
    # and corners' vertices stay. 0.1 keeps about 8 % of marching cubes' triangles on the S2 part.
    simplify: float = 0.0

    def __post_init__(self):
        if (isinstance(self.resolution, bool) or not isinstance(self.resolution, (int, np.integer))
                or self.resolution < 2):
            raise ValueError(f"resolution must be an integer ≥ 2, got {self.resolution!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.booleans not in BOOLEANS:
            raise ValueError(f"booleans must be one of {', '.join(BOOLEANS)}, got {self.booleans!r}")
        if self.extractor not in EXTRACTORS:
            raise ValueError(f"extractor must be one of {', '.join(EXTRACTORS)}, got {self.extractor!r}")
        if (isinstance(self.simplify, bool) or not isinstance(self.simplify, Real) or not self.simplify >= 0
                or not np.isfinite(self.simplify)):
            raise ValueError(f"simplify must be a tolerance in cells ≥ 0, got {self.simplify!r}")
        if self.simplify and self.extractor != "dual":
            raise ValueError(f"simplify {self.simplify!r} needs extractor 'dual'")
        object.__setattr__(self, "simplify", float(self.simplify))
        check_decimate(self.decimate)
        check_smooth(self.smooth)
        object.__setattr__(self, "resolution", int(self.resolution))
        object.__setattr__(self, "bounds", _box(self.bounds))

    @property
    def post_processed(self) -> bool:
        """Whether decimation or smoothing follows the extraction."""
        return bool(self.decimate and self.decimate < 1) or bool(self.smooth)
