"""The mesher's memory estimate (sdf.mesh.budget): the quick bound that lets the service skip the
closer estimate must never be below it, whatever the bounds, and the estimate never below the
peak measured in a fresh process, for marching cubes and for dual."""

import json
import subprocess
import sys

import numpy as np
import pytest

import sdf
from sdf import nodes as n
from sdf.bench import DEFAULT_SCENES
from sdf.mesh.budget import (
    BASE_BYTES,
    blocks_peak_bound,
    blocks_peak_bytes,
    sparse_peak_bound,
    sparse_peak_bytes,
    surface_cells,
)

SPHERE = n.Sphere(center=(0.0, 0.0, 0.0), radius=1.0)
MANY = n.Union(children=tuple(n.Sphere(center=(i / 50, 0.0, 0.0), radius=0.05) for i in range(50)))
EXTRACTORS = ("marching_cubes", "dual")


def _random_cases(count: int):
    rng = np.random.default_rng(7)
    for _ in range(count):
        resolution = int(rng.integers(4, 1100))
        lo = rng.uniform(-3, 0, 3)
        hi = lo + rng.uniform(1e-3, 6, 3) * rng.uniform(0, 1, 3) ** 3 + 1e-3  # thin boxes too
        yield resolution, (tuple(lo), tuple(hi))


@pytest.mark.parametrize("node", [SPHERE, MANY], ids=["sphere", "union of 50"])
def test_the_quick_bound_is_never_below_the_estimate(node):
    for resolution, bounds in _random_cases(200):
        for threads in (1, 2):
            assert blocks_peak_bound(node, resolution, threads) >= blocks_peak_bytes(node, resolution, bounds,
                                                                                     threads), (resolution, bounds)
    for resolution, bounds in _random_cases(40):  # the surface term samples the field: fewer cases
        for extractor in EXTRACTORS:
            assert sparse_peak_bound(node, resolution, 2, extractor) >= sparse_peak_bytes(
                node, resolution, bounds, 2, extractor), (resolution, bounds, extractor)


def test_the_quick_bound_is_close_enough_to_be_useful():
    """At most one power of two of block size above the estimate: 8× the arrays, never more."""
    for resolution in (32, 64, 128, 256, 512):
        exact = blocks_peak_bytes(MANY, resolution, threads=2)
        assert blocks_peak_bound(MANY, resolution, threads=2) - BASE_BYTES <= 8 * (exact - BASE_BYTES)


def test_the_surface_count_follows_the_true_one():
    """Within 0.7–1.2 of the crossing cells where the coarse grid resolves the surface (the sphere at
    256³ has 294,296), above it where it does not (a gyroid of period 0.2: 5.8 M cells at 256³)."""
    assert 0.9 < surface_cells(SPHERE, 256) / 294_296 < 1.2
    fine = sdf.load({"type": "gyroid", "period": 0.2, "thickness": 0.03})
    assert surface_cells(fine, 256, {"min": [-1] * 3, "max": [1] * 3}) > 5.8e6


# The script's own peak is its VmHWM (see tests/test_sparse.py's MEMORY_SCRIPT); a thread started
# first makes the mesher run its blocks on threads, as it does in the service's (daemon) workers.
PEAK_SCRIPT = """
import json, re, sys, threading, time
threading.Thread(target=time.sleep, args=(1e6,), daemon=True).start()
import sdf
from sdf.mesh.budget import sparse_peak_bytes
request, resolution, extractor = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
node = sdf.load(request["scene"])
mesh = sdf.mesh(node, resolution, request.get("bounds"), extractor=extractor)
peak = int(re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024
print(len(mesh.faces), peak, sparse_peak_bytes(node, resolution, request.get("bounds"), extractor=extractor))
"""


def _bench(name: str) -> dict:
    return json.loads((DEFAULT_SCENES / f"{name}.json").read_text())


@pytest.mark.parametrize("name, resolution, extractor", [
    ("sphere", 128, "marching_cubes"), ("sphere", 128, "dual"), ("S2_csg", 128, "marching_cubes"),
    ("S2_csg", 128, "dual"), ("S4_gyroid", 256, "marching_cubes"), ("S4_gyroid", 48, "dual")])
def test_the_estimate_is_never_below_the_measured_peak(name, resolution, extractor):
    request = {"scene": {"type": "sphere", "radius": 1}} if name == "sphere" else _bench(name)
    out = subprocess.run([sys.executable, "-c", PEAK_SCRIPT, json.dumps(request), str(resolution), extractor],
                         check=True, capture_output=True, text=True, timeout=600).stdout.split()
    triangles, peak, estimate = (int(x) for x in out)
    assert triangles > 10_000
    print(f"\n{name} at {resolution}³, {extractor}: peak {peak / 2**20:.0f} MiB, estimate {estimate / 2**20:.0f} MiB")
    assert estimate >= peak, f"estimate {estimate / 2**20:.0f} MiB below the peak {peak / 2**20:.0f} MiB"
