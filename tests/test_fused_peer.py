"""The hand-fused peer functions (tests/peers/fused_scenes.py) give our field on each benchmark
scene, so the fogleman/sdf hand-fused column times the same shapes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import sdf
from sdf.bench import DEFAULT_SCENES

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from fused_scenes import fused  # noqa: E402

SCENES = sorted(DEFAULT_SCENES.glob("*.json"))


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_the_fused_function_gives_our_field(path):
    request = json.loads(path.read_text())
    node = sdf.load(request["scene"])
    points = np.random.default_rng(1).uniform(request["bounds"]["min"], request["bounds"]["max"], (20000, 3))
    np.testing.assert_allclose(fused(path.stem, request["scene"])(points), node(points), atol=1e-7)


def test_a_scene_without_a_fused_function_is_refused():
    with pytest.raises(ValueError, match="no hand-fused function"):
        fused("bezier_horn", {"type": "sphere", "radius": 1})
