"""The sampling grid: bounds and resolution → axis coordinates, with one pad layer per side.

Index space is the padded grid: samples 0 and n + 1 on each axis are the pad, held at an outside
value so every surface closes at the bounds. All coordinates come from the shared axis arrays, so
a sample has the same position whichever block reads it (no cracks at seams).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdf import nodes as n
from sdf.errors import SceneError
from sdf.eval.bounds import bounds as node_bounds

# default bounds: the scene's own bounds plus this many cells on each side; the half cell keeps a
# box's faces on its own bounds between grid planes (on one, every sample there is exactly 0)
MARGIN_CELLS = 3.5
UNBOUNDED = ("the scene is unbounded (a plane, lattice, complement or infinite repeat that no bounded "
             'intersection limits): give explicit bounds {"min": [x, y, z], "max": [x, y, z]}')
NORMAL_STEP_CELLS = 0.5  # central-difference step of vertex normals, in cells
# (sdf/bench/MEASUREMENTS.md: Normals)


@dataclass(frozen=True)
class Grid:
    origin: tuple[float, float, float]  # position of the first real (unpadded) sample
    step: float  # distance between samples, the same on every axis
    samples: tuple[int, int, int]  # real samples per axis (the pad adds two more)

    @property
    def padded_shape(self) -> tuple[int, int, int]:
        return tuple(s + 2 for s in self.samples)

    def axes(self) -> list[np.ndarray]:
        """Coordinates of every padded sample along x, y and z."""
        return [self.origin[i] + self.step * np.arange(-1, self.samples[i] + 1) for i in range(3)]

    @property
    def normal_eps(self) -> float:
        return NORMAL_STEP_CELLS * self.step

    @property
    def pad_value(self) -> float:
        return self.step  # an outside value one cell away, as a distance would be


def parse_bounds(value) -> tuple[np.ndarray, np.ndarray] | None:
    """None, {"min": [..], "max": [..]} or a pair of vectors → (lo, hi) arrays.

    >>> parse_bounds({"min": [-1, -1, 0], "max": [1, 1, 2]})
    (array([-1., -1.,  0.]), array([1., 1., 2.]))
    >>> parse_bounds(None) is None
    True
    >>> parse_bounds(([0, 0, 0], [1, 0, 1]))
    Traceback (most recent call last):
      ...
    ValueError: bounds max [1.0, 0.0, 1.0] must exceed min [0.0, 0.0, 0.0] on every axis
    """
    if value is None:
        return None
    if isinstance(value, dict):
        value = (value.get("min"), value.get("max"))
    lo, hi = (np.asarray(v, dtype=np.float64) for v in value)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("bounds must be {'min': [x, y, z], 'max': [x, y, z]} with finite numbers")
    if np.any(hi <= lo):
        raise ValueError(f"bounds max {hi.tolist()} must exceed min {lo.tolist()} on every axis")
    if not np.isfinite(hi - lo).all():  # [-1e308, 1e308]: the extent overflows, and the grid step with it
        raise ValueError("bounds are too large: max - min must be a finite number on every axis")
    return lo, hi


def mesh_bounds(node: n.Node, resolution: int, bounds=None) -> tuple[np.ndarray, np.ndarray]:
    """The box to mesh: the given bounds, or the node's own plus a margin of a few cells."""
    given = parse_bounds(bounds)
    if given is not None:
        return given
    own = node_bounds(node)
    if own is None:
        raise SceneError.single([], UNBOUNDED, "unbounded")
    lo, hi = own
    size = max(float(np.max(hi - lo)), 1e-6)
    margin = size * MARGIN_CELLS / max(resolution - 2 * MARGIN_CELLS, 1)
    return lo - margin, hi + margin


def make_grid(lo: np.ndarray, hi: np.ndarray, resolution: int) -> Grid:
    """``resolution`` cells along the longest side; other sides get as many cells as cover them.

    >>> grid = make_grid(np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 0.0]), 16)
    >>> grid
    Grid(origin=(-1.0, -1.0, -1.0), step=0.125, samples=(17, 17, 9))
    >>> grid.padded_shape, grid.normal_eps
    ((19, 19, 11), 0.0625)
    >>> grid.axes()[2][[0, 1, -1]]  # the pad sample, the first real one, the pad at the far end
    array([-1.125, -1.   ,  0.125])
    """
    size = hi - lo
    step = float(size.max()) / resolution
    cells = [max(1, math.ceil(s / step - 1e-9)) for s in size]
    center = (lo + hi) / 2
    origin = tuple(float(center[i] - cells[i] * step / 2) for i in range(3))
    return Grid(origin=origin, step=step, samples=tuple(c + 1 for c in cells))
