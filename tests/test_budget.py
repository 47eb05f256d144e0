"""The mesher's memory estimate (sdf.mesh.budget): the quick bound that lets the service skip the
closer estimate must never be below it, whatever the bounds."""

import numpy as np
import pytest

from sdf import nodes as n
from sdf.mesh.budget import BASE_BYTES, sparse_peak_bound, sparse_peak_bytes

SPHERE = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
MANY = n.Union(children=tuple(n.Sphere(center=(i / 50, 0.0, 0.0), radius=0.05) for i in range(50)))


@pytest.mark.parametrize("node", [SPHERE, MANY], ids=["sphere", "union of 50"])
def test_the_quick_bound_is_never_below_the_estimate(node):
    rng = np.random.default_rng(7)
    for _ in range(200):
        resolution = int(rng.integers(4, 1100))
        lo = rng.uniform(-3, 0, 3)
        hi = lo + rng.uniform(1e-3, 6, 3) * rng.uniform(0, 1, 3) ** 3 + 1e-3  # thin boxes too
        bounds = (tuple(lo), tuple(hi))
        for threads in (1, 2):
            assert sparse_peak_bound(node, resolution, threads) >= sparse_peak_bytes(node, resolution, bounds,
                                                                                     threads), (resolution, bounds)


def test_the_quick_bound_is_close_enough_to_be_useful():
    """At most one power of two of block size above the estimate: 8× the arrays, never more."""
    for resolution in (32, 64, 128, 256, 512):
        exact = sparse_peak_bytes(MANY, resolution, threads=2)
        assert sparse_peak_bound(MANY, resolution, threads=2) - BASE_BYTES <= 8 * (exact - BASE_BYTES)
