"""sdf.render: offscreen PNGs whose size, silhouette and camera directions match geometry."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

import sdf
from sdf.io.render import VIEW_ANGLE, render

Image = pytest.importorskip("PIL.Image")


def pixels(png: bytes) -> np.ndarray:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def foreground(image: np.ndarray, background=(255, 255, 255)) -> np.ndarray:
    return np.abs(image - np.array(background)).sum(axis=2) > 30


@pytest.fixture(scope="module")
def sphere():
    return sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), resolution=48)


def test_size_and_silhouette_of_a_sphere_match_the_camera_geometry(sphere):
    image = pixels(render(sphere, width=240, height=200))
    assert image.shape == (200, 240, 3)
    # zoom 1 puts the bounding sphere of the mesh's box (radius √3) in the vertical field of view
    distance = math.sqrt(3) / math.sin(math.radians(VIEW_ANGLE / 2))
    disk = math.tan(math.asin(1 / distance)) / math.tan(math.radians(VIEW_ANGLE / 2)) * 100  # pixels
    expected = math.pi * disk**2 / (240 * 200)
    assert foreground(image).mean() == pytest.approx(expected, rel=0.06)
    rows, cols = np.nonzero(foreground(image))
    assert abs(rows.mean() - 99.5) < 2 and abs(cols.mean() - 119.5) < 2  # centred


def test_zoom_scales_the_silhouette(sphere):
    one = foreground(pixels(render(sphere, width=160, height=160))).mean()
    two = foreground(pixels(render(sphere, width=160, height=160, zoom=1.5))).mean()
    assert two / one == pytest.approx(1.5**2, rel=0.1)


def test_azimuth_0_looks_from_minus_y_and_90_from_plus_x():
    # a big sphere with a small one on +x; the view centres on the bounding box, so the big sphere's
    # mass sits at -x of the centre: left of it seen from the front (-y, +x to the right), right of
    # it from the back, and in the middle seen from +x
    node = sdf.load({"type": "union", "children": [
        {"type": "sphere", "radius": 0.6},
        {"type": "sphere", "radius": 0.35, "center": [1.2, 0, 0]}]})
    mesh = sdf.mesh(node, resolution=40)
    columns = {}
    for azimuth in (0, 180, 90):
        mask = foreground(pixels(render(mesh, width=200, height=120, azimuth=azimuth, elevation=0)))
        columns[azimuth] = np.nonzero(mask)[1].mean() - 99.5
    assert columns[0] < -4 and columns[180] > 4 and abs(columns[90]) < 2


def test_colours_background_and_an_empty_mesh():
    empty = sdf.mesh(sdf.load({"type": "sphere", "radius": 0.01}), resolution=4,
                     bounds={"min": [1, 1, 1], "max": [2, 2, 2]})
    image = pixels(render(empty, width=32, height=32, background="#102030"))
    assert (image == [0x10, 0x20, 0x30]).all()
    with pytest.raises(ValueError, match="zoom"):
        render(empty, zoom=0)
