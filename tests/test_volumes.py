"""Analytic volumes and Euler characteristics of dense meshes, from tests/data/volumes.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import sdf

DATA = json.loads((Path(__file__).parent / "data" / "volumes.json").read_text())


@pytest.mark.parametrize("case", DATA["cases"], ids=[c["name"] for c in DATA["cases"]])
def test_volume_and_euler_characteristic(case, volume_report):
    mesh = sdf.mesh(sdf.load(case["scene"]), resolution=DATA["resolution"], method="dense")
    error = mesh.volume / case["volume"] - 1
    volume_report.append((case["name"], case["volume"], mesh.volume, error, mesh.euler_characteristic,
                          case["euler"]))
    summary = (f"{case['name']}: volume {mesh.volume:.6f} against {case['volume']:.6f} "
               f"({case['formula']}): error {error:+.3%}; Euler {mesh.euler_characteristic}")
    assert abs(error) < DATA["tolerance"], summary
    assert mesh.euler_characteristic == case["euler"], summary
    assert mesh.is_closed(), summary
