"""sdf.io.readers: every format our writers produce reads back to the triangles they wrote, and
every bad file is a ValueError that says what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

import sdf
from sdf.io.export import MEDIA_TYPES, export
from sdf.io.readers import FORMATS, MEDIA_FORMATS, check_triangles, read_mesh

BINARY = ("stl", "ply", "glb")  # float32 coordinates: exact after the cast
TEXT = ("obj", "off")  # decimal text: exact to the digits the writer prints


@pytest.fixture(scope="module")
def written():
    """A small closed mesh away from the origin and off-axis (so an axis mix-up shows)."""
    node = sdf.load({"type": "box", "size": [1.0, 0.6, 0.3], "center": [0.4, -0.7, 1.3], "rounding": 0.1})
    return sdf.mesh(node, 20)


@pytest.mark.parametrize("fmt", FORMATS)
def test_our_writers_output_reads_back_to_the_same_triangles(written, fmt):
    vertices, faces = read_mesh(export(written, fmt), fmt)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    got, want = vertices[faces], written.vertices[written.faces]
    assert got.shape == want.shape
    if fmt in BINARY:
        assert np.array_equal(got, want.astype(np.float32).astype(np.float64))
    else:
        assert np.abs(got - want).max() <= 1e-8 * np.abs(want).max()


def test_a_glb_lands_where_it_was(written):
    vertices, _ = read_mesh(export(written, "glb"), "glb")
    assert np.allclose(vertices.min(axis=0), written.vertices.min(axis=0), atol=1e-6)
    assert np.allclose(vertices.max(axis=0), written.vertices.max(axis=0), atol=1e-6)


def test_ascii_stl_is_read():
    text = b"""solid t
facet normal 0 0 1
 outer loop
  vertex 0 0 0
  vertex 1 0 0
  vertex 0 1 0
 endloop
endfacet
endsolid t
"""
    vertices, faces = read_mesh(text, "stl")
    assert np.array_equal(vertices[faces], [[[0, 0, 0], [1, 0, 0], [0, 1, 0]]])


def test_media_formats_invert_the_writers_media_types():
    assert MEDIA_FORMATS == {MEDIA_TYPES[f]: f for f in FORMATS}
    assert MEDIA_FORMATS["model/gltf-binary"] == "glb" and "model/gltf+json" not in MEDIA_FORMATS


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("data", [b"", b"this is not a mesh", bytes(range(256))])
def test_bytes_that_are_not_a_mesh_are_refused(fmt, data):
    with pytest.raises(ValueError, match="not an? " + fmt + " mesh"):
        read_mesh(data, fmt)


def test_an_empty_mesh_is_refused(written):
    with pytest.raises(ValueError, match="no triangles"):
        read_mesh(export(sdf.Mesh.empty(), "off"), "off")


def test_an_unknown_format_is_refused():
    with pytest.raises(ValueError, match="unknown mesh format 'gltf'"):
        read_mesh(b"{}", "gltf")


def test_indices_out_of_range_are_refused():
    off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"
    with pytest.raises(ValueError, match="index"):  # trimesh's words or check_triangles'
        read_mesh(off, "off")


def test_nan_coordinates_are_refused():
    off = b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n"
    with pytest.raises(ValueError, match="vertex 1 has a NaN or infinite coordinate"):
        read_mesh(off, "off")


@pytest.mark.parametrize("vertices, faces, message", [
    ([[0, 0, 0]], [], "no triangles"),
    ([[0, 0]], [[0, 0, 0]], "vertices must be a list of"),
    ([[0, 0, 0]] * 3, [[0, 1]], "faces must be triangles"),
    ([[0, 0, 0]] * 3, [[0, 1, -1]], "vertex index -1"),
    ([[0, 0, 0]] * 3, [[0, 1, 1.5]], "must be integers"),
    ([[0, 0, np.inf]] * 3, [[0, 1, 2]], "NaN or infinite"),
])
def test_check_triangles_says_what_is_wrong(vertices, faces, message):
    with pytest.raises(ValueError, match=message):
        check_triangles(vertices, faces)
