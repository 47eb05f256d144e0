"""Offscreen pictures of a mesh: ``render(mesh, ...) -> PNG bytes``, drawn by VTK through pyvista.

Works with no display: unless the caller chose a window class, VTK is pointed at its OSMesa
window (``VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow``; Debian's ``libosmesa6``) before
pyvista is first imported. The camera orbits the centre of the mesh's bounding box, Z-up as
scene coordinates are: azimuth 0 looks from −y (the front), 90 from +x; elevation raises it
towards +z; zoom 1 fits the bounding sphere in the view.

>>> import sdf
>>> png = render(sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), resolution=16), width=64, height=48)
>>> png[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
True
"""

from __future__ import annotations

import math
import os

import numpy as np

from sdf.mesh.indexed import Mesh

VIEW_ANGLE = 30.0  # vertical field of view, degrees
DEFAULT_COLOR = "#d9a441"
DEFAULT_BACKGROUND = "#ffffff"


def _pyvista():
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")
    import pyvista

    pyvista.OFF_SCREEN = True
    return pyvista


def _direction(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector from the focal point to the camera."""
    az, el = math.radians(azimuth), math.radians(elevation)
    return np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])


def _up(direction: np.ndarray) -> tuple[float, float, float]:
    """+z, unless the camera looks straight down or up (then +y keeps the view defined)."""
    return (0.0, 1.0, 0.0) if abs(direction[2]) > 0.999 else (0.0, 0.0, 1.0)


def _png(image: np.ndarray) -> bytes:
    """An (H, W, 3|4) uint8 image, top row first, as PNG bytes (VTK's writer, in memory)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkIOImage import vtkPNGWriter

    height, width, channels = image.shape
    data = vtkImageData()
    data.SetDimensions(width, height, 1)
    flipped = np.ascontiguousarray(image[::-1]).reshape(-1, channels)  # VTK's rows start at the bottom
    data.GetPointData().SetScalars(numpy_to_vtk(flipped, deep=True))
    writer = vtkPNGWriter()
    writer.SetInputData(data)
    writer.WriteToMemoryOn()
    writer.Write()
    return bytes(memoryview(writer.GetResult()))


def render(mesh: Mesh, *, width: int = 640, height: int = 480, azimuth: float = 30.0,
           elevation: float = 20.0, zoom: float = 1.0, color=None,
           background=DEFAULT_BACKGROUND, edges: bool = False) -> bytes:
    """A PNG picture of ``mesh``, shaded with its own (field-gradient) normals.

    Parameters
    ----------
    width, height : int
        Picture size in pixels.
    azimuth, elevation : float
        Camera direction in degrees (see the module docstring).
    zoom : float
        > 1 moves the camera closer.
    color, background : str or sequence
        Surface and background colours (``"#rrggbb"`` or ``[r, g, b]`` in 0..1). The surface is
        by default the mesh's own vertex colours (``mesh.colors``), else ``DEFAULT_COLOR``.
    edges : bool
        Draw the triangle edges too.
    """
    if width < 1 or height < 1:
        raise ValueError(f"width and height must be at least 1 pixel, got {width}×{height}")
    if not zoom > 0:
        raise ValueError(f"zoom must be positive, got {zoom}")
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=(int(width), int(height)))
    try:
        plotter.set_background(background)
        if len(mesh.faces):
            cells = np.hstack([np.full((len(mesh.faces), 1), 3, dtype=np.int64), mesh.faces]).ravel()
            poly = pv.PolyData(mesh.vertices, cells)
            poly.point_data["Normals"] = mesh.normals
            poly.point_data.active_normals_name = "Normals"
            if color is None and mesh.colors is not None:  # vertex colours, interpolated
                poly.point_data["RGB"] = np.rint(np.clip(mesh.colors, 0, 1) * 255).astype(np.uint8)
                paint = {"scalars": "RGB", "rgb": True}
            else:
                paint = {"color": DEFAULT_COLOR if color is None else color}
            plotter.add_mesh(poly, **paint, smooth_shading=True, show_edges=edges,
                             edge_color="#303030", specular=0.3, specular_power=20)
            lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        else:
            lo, hi = np.full(3, -1.0), np.full(3, 1.0)
        centre = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
        direction = _direction(azimuth, elevation)
        fit = math.sin(math.radians(VIEW_ANGLE) / 2) * min(1.0, width / height)
        camera = plotter.camera
        camera.view_angle = VIEW_ANGLE
        camera.focal_point = tuple(centre)
        camera.position = tuple(centre + direction * radius / fit / zoom)
        camera.up = _up(direction)
        plotter.renderer.ResetCameraClippingRange()
        image = plotter.screenshot(return_img=True)
    finally:
        plotter.close()
    return _png(image)
