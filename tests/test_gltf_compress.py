"""Compressed glTF (SPEC §6.5): every mode decoded by a decoder we did not write, and validated.

quantize is read back by trimesh (KHR_mesh_quantization, node transform included); meshopt is
first decoded by meshoptimizer's own npm decoder (tests/js/decode_meshopt.mjs) and then read by
trimesh; draco by Google's decoder (DracoPy). Each must give the same triangles, same winding,
with every position within 1/16,384 of the bounding box's size; the Khronos validator must
report no errors and no warnings.
"""

import base64
import json
import struct
import subprocess
from pathlib import Path

import DracoPy
import meshkit
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from test_export import _validator_or_skip

import sdf
from sdf.io.export import export
from sdf.io.gltf_compress import COMPRESSIONS, octahedral
from sdf.mesh.indexed import Mesh

JS = Path(__file__).parent / "js"
MODES = [m for m in COMPRESSIONS if m != "none"]
REQUIRED = {"quantize": ["KHR_mesh_quantization"],
            "meshopt": ["EXT_meshopt_compression", "KHR_mesh_quantization"],
            "draco": ["KHR_draco_mesh_compression"]}


@pytest.fixture(scope="module")
def meshes():
    two = sdf.load({"type": "union", "children": [{"type": "torus", "major_radius": 1, "minor_radius": 0.3},
                                                  {"type": "sphere", "radius": 0.5, "center": [3, 0, 0]}]})
    return {"sphere": meshkit.sphere(n=32), "two": sdf.mesh(two, resolution=64), "big": meshkit.big_sphere()}


def _y_up(a: np.ndarray) -> np.ndarray:
    return np.stack([a[:, 0], a[:, 2], -a[:, 1]], axis=1)


def _parse(data: bytes) -> tuple[dict, bytes]:
    """A glb's or gltf's JSON and its one binary buffer."""
    if data[:4] == b"glTF":
        n = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20:20 + n])
        return doc, data[28 + n:]
    doc = json.loads(data)
    return doc, base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])


def assert_same_surface(mesh: Mesh, vertices: np.ndarray, faces: np.ndarray, normals=None) -> None:
    """Decoded glTF-axis ``vertices``/``faces`` are ``mesh``'s triangles within the bound.

    Each decoded triangle is paired with the original whose three corners, in one of its three
    cyclic orders (so winding is kept), are nearest; every original must be paired exactly once
    and every corner lie within the bound. (Vertices alone cannot be paired: marching cubes
    leaves some closer together than one quantization step.)
    """
    original = _y_up(mesh.vertices)
    size = float((original.max(axis=0) - original.min(axis=0)).max())
    bound = size / 16384
    assert len(faces) == len(mesh.faces)
    ours, theirs = vertices[faces], original[mesh.faces]
    rotations = np.concatenate([np.roll(theirs, r, axis=1) for r in range(3)])
    _, nearest = cKDTree(rotations.reshape(-1, 9)).query(ours.reshape(-1, 9))
    assert len(np.unique(nearest % len(theirs))) == len(faces)
    gap = np.linalg.norm(ours - rotations[nearest], axis=2).max()
    assert gap <= bound, (gap, bound)
    if normals is not None:  # 8-bit normals: within a couple of degrees of the originals
        _, match = cKDTree(original).query(vertices)
        unit = normals / np.linalg.norm(normals, axis=1)[:, None]
        cos = np.einsum("ij,ij->i", unit, _y_up(mesh.normals)[match])
        assert np.percentile(cos, 1) > np.cos(np.radians(2.5)), np.degrees(np.arccos(cos.min()))


def _trimesh_read(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scene = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", process=False)
    (geometry,) = scene.geometry.values()
    placed = scene.to_geometry()  # node transforms applied: the dequantized positions
    return placed.vertices, geometry.faces, np.asarray(geometry.vertex_normals, float)


def _meshopt_decoded(tmp_path, data: bytes, suffix: str) -> bytes:
    node = _validator_or_skip()[0]
    source, target = tmp_path / f"in.{suffix}", tmp_path / "out.glb"
    source.write_bytes(data)
    done = subprocess.run([node, str(JS / "decode_meshopt.mjs"), str(source), str(target)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return target.read_bytes()


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
@pytest.mark.parametrize("name", ["sphere", "two", "big"])
def test_quantize_read_by_trimesh(meshes, name, fmt):
    data = export(meshes[name], fmt, "quantize")
    doc, _ = _parse(data)
    assert doc["extensionsRequired"] == REQUIRED["quantize"]
    if fmt == "gltf":
        data = export(meshes[name], "glb", "quantize")
    vertices, faces, normals = _trimesh_read(data)
    assert_same_surface(meshes[name], vertices, faces, normals)


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
@pytest.mark.parametrize("name", ["sphere", "two", "big"])
def test_meshopt_decoded_by_meshoptimizer(tmp_path, meshes, name, fmt):
    data = export(meshes[name], fmt, "meshopt")
    doc, binary = _parse(data)
    assert doc["extensionsRequired"] == REQUIRED["meshopt"]
    views = [v["extensions"]["EXT_meshopt_compression"] for v in doc["bufferViews"]]
    assert [v["mode"] for v in views] == ["ATTRIBUTES", "ATTRIBUTES", "TRIANGLES"]
    assert views[1]["filter"] == "OCTAHEDRAL"
    # format version 0, the only one EXT_meshopt_compression defines (0xa0), index codec 0xe1
    assert [binary[v["byteOffset"]] for v in views] == [0xA0, 0xA0, 0xE1]
    assert len(binary) < 0.3 * len(export(meshes[name], fmt))
    vertices, faces, normals = _trimesh_read(_meshopt_decoded(tmp_path, data, fmt))
    assert_same_surface(meshes[name], vertices, faces, normals)


def test_meshopt_orders_vertices_by_first_use(tmp_path, meshes):
    """meshoptimizer's fetch order: each triangle's new vertices are the next ones in the buffer."""
    data = _meshopt_decoded(tmp_path, export(meshes["two"], "glb", "meshopt"), "glb")
    _, faces, _ = _trimesh_read(data)
    flat = faces.ravel()
    first = np.unique(flat, return_index=True)[1]
    assert (np.diff(flat[np.sort(first)]) == 1).all()


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
@pytest.mark.parametrize("name", ["sphere", "two", "big"])
def test_draco_decoded_by_dracopy(meshes, name, fmt):
    doc, binary = _parse(export(meshes[name], fmt, "draco"))
    assert doc["extensionsRequired"] == REQUIRED["draco"]
    primitive = doc["meshes"][0]["primitives"][0]
    ext = primitive["extensions"]["KHR_draco_mesh_compression"]
    view = doc["bufferViews"][ext["bufferView"]]
    decoded = DracoPy.decode(binary[view.get("byteOffset", 0):][:view["byteLength"]])
    by_id = {a["unique_id"]: a["data"] for a in decoded.attributes}
    positions = by_id[ext["attributes"]["POSITION"]]
    assert doc["accessors"][primitive["attributes"]["POSITION"]]["count"] == len(positions)
    assert doc["accessors"][primitive["indices"]]["count"] == decoded.faces.size
    assert_same_surface(meshes[name], positions, decoded.faces.astype(np.int64),
                        by_id[ext["attributes"]["NORMAL"]])


def test_khronos_validator_on_every_mode(tmp_path, meshes):
    command = _validator_or_skip()
    paths = []
    painted = sdf.mesh(sdf.load({"type": "sphere", "radius": 1, "color": "#ff8000"}), resolution=24)
    cases = {"sphere": meshes["sphere"], "big": meshes["big"], "painted": painted}  # painted: COLOR_0
    for name, mesh in cases.items():
        for mode in MODES:
            for fmt in ("glb", "gltf"):
                path = tmp_path / f"{name}-{mode}.{fmt}"
                path.write_bytes(export(mesh, fmt, mode))
                paths.append(str(path))
    for mode in MODES:  # an empty scene: nothing to compress, still a valid file
        (tmp_path / f"empty-{mode}.glb").write_bytes(export(Mesh.empty(), "glb", mode))
        paths.append(str(tmp_path / f"empty-{mode}.glb"))
    done = subprocess.run(command + paths, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    for report in json.loads(done.stdout):
        assert report["numErrors"] == 0 and report["numWarnings"] == 0, (report["path"], report["messages"])


def test_octahedral_filter_matches_meshoptimizers_decoder():
    """The numpy port of meshopt_encodeFilterOct, decoded by the C library's own filter."""
    import meshoptimizer

    rng = np.random.default_rng(3)
    n = rng.normal(size=(5000, 3))
    n[:6] = np.vstack([np.eye(3), -np.eye(3)])  # the octahedron's corners
    n /= np.linalg.norm(n, axis=1)[:, None]
    decoded = meshoptimizer.decode_filter_oct(octahedral(n), len(n), 4)[:, :3].astype(float)
    decoded /= np.linalg.norm(decoded, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", decoded, n), -1, 1))).max() < 1.5


def test_bad_compression_is_a_value_error(meshes):
    with pytest.raises(ValueError, match="unknown compression 'zip': choose one of none, quantize"):
        export(meshes["sphere"], "glb", "zip")
    with pytest.raises(ValueError, match="compression 'meshopt' is for glb and gltf, not stl"):
        export(meshes["sphere"], "stl", "meshopt")
    assert export(meshes["sphere"], "stl", "none") == export(meshes["sphere"], "stl")


@pytest.mark.parametrize("mode", MODES)
def test_vertex_colours_survive_every_mode(tmp_path, mode):
    """COLOR_0 (linear floats in the plain file) comes back as normalized bytes within one step."""
    from sdf.eval.color import srgb_to_linear

    scene = sdf.load({"type": "union", "children": [
        {"type": "sphere", "radius": 1, "color": "#ff8000"},
        {"type": "sphere", "radius": 0.8, "center": [1.2, 0, 0], "color": "#2060c0"}]})
    mesh = sdf.mesh(scene, resolution=32)
    data = export(mesh, "glb", mode)
    if mode == "draco":
        doc, binary = _parse(data)
        ext = doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
        decoded = DracoPy.decode(binary[:doc["bufferViews"][ext["bufferView"]]["byteLength"]])
        by_id = {a["unique_id"]: a["data"] for a in decoded.attributes}
        positions, colours = by_id[ext["attributes"]["POSITION"]], by_id[ext["attributes"]["COLOR_0"]]
    else:
        if mode == "meshopt":
            data = _meshopt_decoded(tmp_path, data, "glb")
        scene_read = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", process=False)
        placed = scene_read.to_geometry()
        positions, colours = placed.vertices, placed.visual.vertex_colors[:, :3]
    _, match = cKDTree(_y_up(mesh.vertices)).query(positions)
    expected = np.rint(srgb_to_linear(mesh.colors[match]) * 255)
    assert np.abs(colours.astype(float) - expected).max() <= 1
    assert len(np.unique(colours, axis=0)) >= 2  # both spheres keep their own colour


def test_command_line_compresses(tmp_path, capsys):
    from sdf.__main__ import main

    request = tmp_path / "ring.json"
    request.write_text(json.dumps({"scene": {"type": "torus", "major_radius": 1, "minor_radius": 0.3},
                                   "resolution": 32, "compression": "draco"}))
    assert main(["mesh", str(request), "-o", str(tmp_path / "a.glb"), "-q"]) == 0
    assert _parse((tmp_path / "a.glb").read_bytes())[0]["extensionsRequired"] == REQUIRED["draco"]
    assert main(["mesh", str(request), "-c", "meshopt", "-o", str(tmp_path / "b.gltf"), "-q"]) == 0
    assert _parse((tmp_path / "b.gltf").read_bytes())[0]["extensionsRequired"] == REQUIRED["meshopt"]
    assert main(["mesh", str(request), "-o", str(tmp_path / "c.obj"), "-q"]) == 2
    assert "compression 'draco' is for glb and gltf, not obj" in capsys.readouterr().err


def test_meshopt_drops_vertices_no_triangle_uses(tmp_path, meshes):
    """The fetch order leaves out unused vertices: the file has exactly the used ones."""
    sphere = meshes["sphere"]
    extra = np.vstack([sphere.vertices, [[5.0, 5.0, 5.0]]])  # one stray vertex far away
    mesh = Mesh(extra, sphere.faces, np.vstack([sphere.normals, [[0.0, 0.0, 1.0]]]))
    doc, _ = _parse(export(mesh, "glb", "meshopt"))
    assert doc["accessors"][0]["count"] == len(sphere.vertices)
    vertices, faces, _ = _trimesh_read(_meshopt_decoded(tmp_path, export(mesh, "glb", "meshopt"), "glb"))
    assert len(vertices) == len(sphere.vertices) and len(faces) == len(sphere.faces)
