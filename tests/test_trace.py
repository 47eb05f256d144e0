"""Sphere tracing (sdf.io.trace): silhouettes against the mesh renderer (VTK) and analytic rays."""

import io
import json

import numpy as np
import pytest

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.io.trace import _camera, surface_box, trace, trace_image

Image = pytest.importorskip("PIL.Image")
pytest.importorskip("pyvista")
W, H = 200, 150


def _bench(name: str):
    case = json.loads((DEFAULT_SCENES / f"{name}.json").read_text())
    b = case.get("bounds")
    return sdf.load(case["scene"]), None if b is None else (b["min"], b["max"])


def _silhouette(image: np.ndarray) -> np.ndarray:
    return (image != 255).any(axis=2)  # white background


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return (a & b).sum() / (a | b).sum()


SCENES = {
    "csg": lambda: _bench("S2_csg"),
    "blobs": lambda: _bench("S3_blobs"),
    "gyroid": lambda: _bench("S4_gyroid"),
    "torus": lambda: (sdf.load({"type": "torus", "major_radius": 1, "minor_radius": 0.25}), None),
}


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("azimuth, elevation", [(30, 20), (-70, 55)])
def test_trace_silhouette_equals_the_mesh_render(name, azimuth, elevation):
    from sdf.io.render import render

    node, bounds = SCENES[name]()
    mesh = sdf.mesh(node, resolution=128, bounds=bounds)
    view = {"width": W, "height": H, "azimuth": azimuth, "elevation": elevation}
    drawn = np.asarray(Image.open(io.BytesIO(render(mesh, **view))).convert("RGB"))
    if bounds is None:
        from sdf.mesh.grid import mesh_bounds

        bounds = mesh_bounds(node, 128)
    traced = trace_image(node, bounds, **view)  # framed by its own surface box, not the mesh's
    assert iou(_silhouette(traced), _silhouette(drawn)) >= 0.97


def test_surface_box_matches_the_mesh_box():
    node, bounds = _bench("S3_blobs")
    from sdf.mesh.grid import mesh_bounds

    mesh = sdf.mesh(node, resolution=128)
    lo, hi = surface_box(node, *mesh_bounds(node, 128))
    size = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    assert np.abs(lo - mesh.vertices.min(axis=0)).max() < 0.01 * size
    assert np.abs(hi - mesh.vertices.max(axis=0)).max() < 0.01 * size


def test_a_thin_disc_is_never_stepped_over():
    """A disc 0.004 thick seen at a slant: every ray that crosses it analytically must hit it."""
    node = sdf.load({"type": "cylinder", "radius": 1, "height": 0.004})
    lo, hi = np.array([-1.2, -1.2, -0.3]), np.array([1.2, 1.2, 0.3])
    view = {"width": W, "height": H, "azimuth": 20, "elevation": 35}
    traced = _silhouette(trace_image(node, (lo, hi), frame=(lo, hi), **view))
    eye, rays, pixel = _camera(lo, hi, W, H, 20, 35, 1.0)
    t = -eye[2] / rays[:, 2]  # where each ray meets the disc's plane z = 0
    radial = np.linalg.norm((eye + rays * t[:, None])[:, :2], axis=1)
    footprint = pixel * t  # a pixel's width where its ray meets the plane: the tracer's tolerance
    inside, outside = (radial < 1 - footprint) & (t > 0), (radial > 1 + footprint) | (t <= 0)
    inside, outside = inside.reshape(H, W), outside.reshape(H, W)
    assert inside.sum() > 3000
    assert traced[inside].all() and not traced[outside].any()


def test_pruned_tiles_draw_the_same_picture():
    node, bounds = _bench("S3_blobs")
    from sdf.mesh.grid import mesh_bounds

    box = mesh_bounds(node, 128)
    pruned = trace_image(node, box, width=120, height=90, frame=box)
    whole = trace_image(node, box, width=120, height=90, frame=box, tile=10_000, depth=1)
    assert iou(_silhouette(pruned), _silhouette(whole)) > 0.999
    diff = np.abs(pruned.astype(int) - whole).max(axis=2)  # hits stop at slightly other depths
    assert np.percentile(diff, 99) <= 2 and diff.max() <= 32


def test_scene_colours_and_a_given_colour():
    red = sdf.load({"type": "sphere", "radius": 1, "color": "#ff0000"})
    image = trace_image(red, width=64, height=48)
    centre = image[24, 32].astype(int)
    assert centre[0] > 150 and centre[0] > centre[1] + 120 and abs(centre[1] - centre[2]) <= 1  # + specular
    green = trace_image(red, width=64, height=48, color=[0, 1, 0])[24, 32].astype(int)
    assert green[1] > 150 and green[1] > green[0] + 120


def test_bad_input_is_a_value_error():
    with pytest.raises(ValueError, match="unbounded: give bounds"):
        trace(sdf.load({"type": "plane", "normal": [0, 0, 1]}), width=32, height=32)
    with pytest.raises(ValueError, match="no slope bound"):
        trace(sdf.load({"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [3, 3]}), width=32, height=32)
    with pytest.raises(ValueError, match="width and height"):
        trace(sdf.load({"type": "sphere", "radius": 1}), width=0, height=32)
