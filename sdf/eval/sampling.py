"""What the meshers tell the evaluator about the points they sample: the grid's axes.

A mesher samples points whose coordinates are values of its grid's axes. Inside
``sampling(axes)`` (per thread), an evaluator may look a coordinate up on the axes instead of
computing something of it per point — a lattice takes each axis value's sine and cosine once
(``sdf.eval.lattice_kernels``). Every lookup checks that the point's coordinate is the axis value
bit for bit, so any other point (a normal's probe, a transformed child's points) is simply
computed as usual: the hint can only make evaluation faster, never change a value.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager

import numpy as np

_STATE = threading.local()


@contextmanager
def sampling(axes: list[np.ndarray]):
    """Evaluations on this thread inside the block sample the grid of these axes (float64)."""
    previous = getattr(_STATE, "axes", None)
    _STATE.axes = [np.ascontiguousarray(a, dtype=np.float64) for a in axes]
    try:
        yield
    finally:
        _STATE.axes = previous


def grid_axes() -> list[np.ndarray] | None:
    """The axes of the grid this thread is sampling, if a mesher said so."""
    return getattr(_STATE, "axes", None)
