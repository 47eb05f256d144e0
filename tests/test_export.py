"""Exporters: read back by trimesh, structure of glTF/GLB, and the Khronos validator."""

import io
import json
import os
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import meshkit
import numpy as np
import pytest
import trimesh

from sdf.io.export import EXPORTERS, MEDIA_TYPES, export
from sdf.mesh.indexed import Mesh

FORMATS = ["glb", "gltf", "obj", "stl", "ply", "off", "3mf"]
JS = Path(__file__).parent / "js"


@pytest.fixture(scope="module")
def sphere():
    return meshkit.sphere(radius=1.0, n=32)


@pytest.fixture(scope="module")
def big():
    return meshkit.big_sphere()


def _y_up(a: np.ndarray) -> np.ndarray:
    return np.stack([a[:, 0], a[:, 2], -a[:, 1]], axis=1)


def _read(data: bytes, fmt: str) -> trimesh.Trimesh:
    """Read back with trimesh; for glTF take the single geometry of the Scene.

    (``force="mesh"`` concatenates the scene and drops the vertex normals read from the file.)
    """
    loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False)
    if isinstance(loaded, trimesh.Scene):
        assert len(loaded.geometry) == 1
        (name,) = loaded.geometry
        for node in loaded.graph.nodes_geometry:
            transform, _ = loaded.graph[node]
            np.testing.assert_array_equal(transform, np.eye(4))
        loaded = loaded.geometry[name]
    return loaded


def _glb_chunks(data: bytes):
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    chunks, offset = [], 12
    while offset < len(data):
        size, kind = struct.unpack_from("<II", data, offset)
        assert size % 4 == 0
        chunks.append((kind, data[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    assert offset == len(data)
    return chunks


def test_formats_and_media_types():
    assert sorted(EXPORTERS) == sorted(FORMATS) == sorted(MEDIA_TYPES)
    assert MEDIA_TYPES == {
        "glb": "model/gltf-binary",
        "gltf": "model/gltf+json",
        "obj": "model/obj",
        "stl": "model/stl",
        "ply": "application/ply",
        "off": "model/x-off",
        "3mf": "model/3mf",
    }


def test_unknown_format_is_named(sphere):
    with pytest.raises(ValueError, match="'fbx'") as info:
        export(sphere, "fbx")
    for fmt in FORMATS:
        assert fmt in str(info.value)


def test_mesh_export_delegates(sphere):
    assert sphere.export("ply") == export(sphere, "ply")


@pytest.mark.parametrize("fmt", FORMATS)
def test_read_back_by_trimesh(sphere, fmt):
    read = _read(export(sphere, fmt), fmt)
    assert len(read.faces) == len(sphere.faces)
    if fmt == "stl":  # a triangle soup: weld it to compare
        assert len(read.vertices) == 3 * len(sphere.faces)
        read.merge_vertices()
    assert len(read.vertices) == len(sphere.vertices)
    assert read.is_watertight
    assert read.volume == pytest.approx(sphere.volume, rel=1e-4)


@pytest.mark.parametrize("fmt", ["obj", "ply", "off"])
def test_scene_axes_kept(sphere, fmt):
    read = _read(export(sphere, fmt), fmt)
    np.testing.assert_allclose(read.vertices, sphere.vertices, atol=1e-6)
    np.testing.assert_array_equal(read.faces, sphere.faces)
    if fmt != "off":
        np.testing.assert_allclose(read.vertex_normals, sphere.normals, atol=1e-5)


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
def test_gltf_is_y_up(sphere, fmt):
    read = _read(export(sphere, fmt), fmt)
    np.testing.assert_allclose(read.vertices, _y_up(sphere.vertices), atol=1e-6)
    np.testing.assert_allclose(read.vertex_normals, _y_up(sphere.normals), atol=1e-6)
    np.testing.assert_array_equal(read.faces, sphere.faces)
    assert read.volume > 0  # a rotation: the winding stays counter-clockwise


def test_glb_layout(sphere):
    (kind_json, text), (kind_bin, binary) = _glb_chunks(export(sphere, "glb"))
    assert (kind_json, kind_bin) == (0x4E4F534A, 0x004E4942)
    assert text[text.rindex(b"}") + 1 :].strip(b" ") == b""  # padded with spaces
    doc = json.loads(text)
    assert doc["asset"]["version"] == "2.0" and doc["asset"]["generator"]
    assert doc["buffers"][0]["byteLength"] == len(binary)
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and "target" in view
    position, normal, index = doc["accessors"]
    assert index["componentType"] == 5123  # uint16 for V <= 65535
    assert position["count"] == normal["count"] == len(sphere.vertices)
    view = doc["bufferViews"][position["bufferView"]]
    pos = np.frombuffer(binary, "<f4", 3 * position["count"], view["byteOffset"]).reshape(-1, 3)
    assert position["min"] == pos.min(axis=0).tolist()
    assert position["max"] == pos.max(axis=0).tolist()
    view = doc["bufferViews"][normal["bufferView"]]
    nrm = np.frombuffer(binary, "<f4", 3 * normal["count"], view["byteOffset"]).reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)


def test_gltf_normals_are_renormalised(sphere):
    normals = 3.0 * sphere.normals
    normals[0] = 0.0
    read = _read(export(Mesh(sphere.vertices, sphere.faces, normals), "glb"), "glb")
    np.testing.assert_allclose(np.linalg.norm(read.vertex_normals, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(read.vertex_normals[1:], _y_up(sphere.normals)[1:], atol=1e-6)


def test_gltf_embeds_buffer(sphere):
    doc = json.loads(export(sphere, "gltf"))
    assert doc["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")


def test_big_mesh_uses_32_bit_indices(big):
    data = export(big, "glb")
    doc = json.loads(_glb_chunks(data)[0][1])
    assert doc["accessors"][2]["componentType"] == 5125
    read = _read(data, "glb")
    assert len(read.vertices) == len(big.vertices) > 65535
    np.testing.assert_array_equal(read.faces, big.faces)


def test_stl_layout_and_facet_normals(sphere):
    data = export(sphere, "stl")
    (count,) = struct.unpack_from("<I", data, 80)
    assert count == len(sphere.faces) and len(data) == 84 + 50 * count
    record = np.dtype([("normal", "<f4", 3), ("tri", "<f4", (3, 3)), ("attr", "<u2")])
    facets = np.frombuffer(data, record, offset=84)
    np.testing.assert_allclose(np.linalg.norm(facets["normal"], axis=1), 1.0, atol=1e-6)
    outward = np.einsum("ij,ij->i", facets["normal"], sphere.normals[sphere.faces[:, 0]])
    assert (outward > 0).all()


def test_obj_and_off_text(sphere):
    obj = export(sphere, "obj").decode()
    assert obj.count("\nvn ") == len(sphere.vertices)
    a, b, c = sphere.faces[0] + 1
    assert f"\nf {a}//{a} {b}//{b} {c}//{c}\n" in obj
    off = export(sphere, "off").decode().splitlines()
    assert off[0] == "OFF" and off[1] == f"{len(sphere.vertices)} {len(sphere.faces)} 0"


def test_ply_header(sphere):
    data = export(sphere, "ply")
    header = data[: data.index(b"end_header\n")].decode()
    assert "format binary_little_endian 1.0" in header
    assert all(f"property float {a}" in header for a in ("nx", "ny", "nz"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_empty_mesh_exports(fmt):
    data = export(Mesh.empty(), fmt)
    assert isinstance(data, bytes) and data
    if fmt == "glb":
        (kind, text), = _glb_chunks(data)
        assert kind == 0x4E4F534A and "meshes" not in json.loads(text)  # a JSON chunk, no BIN
    elif fmt == "gltf":
        assert "meshes" not in json.loads(data)
    elif fmt == "stl":
        assert len(data) == 84 and struct.unpack_from("<I", data, 80) == (0,)
    elif fmt == "ply":
        header, body = data.split(b"end_header\n")
        assert b"element vertex 0\n" in header and b"element face 0\n" in header and body == b""
    elif fmt == "off":
        assert data.split() == [b"OFF", b"0", b"0", b"0"]
    elif fmt == "3mf":  # a package whose build has no items
        model = zipfile.ZipFile(io.BytesIO(data)).read("3D/3dmodel.model")
        assert b"<build/>" in model and b"<object" not in model
    else:  # obj: comments only
        assert fmt == "obj" and all(line.startswith(b"#") for line in data.splitlines())


# -- the Khronos glTF validator ------------------------------------------------


def _validator_or_skip() -> list[str]:
    node = shutil.which("node")
    installed = (JS / "node_modules" / "gltf-validator").is_dir()
    if node and installed:
        return [node, str(JS / "validate_gltf.mjs")]
    missing = "node" if not node else "tests/js/node_modules"
    msg = f"glTF validator unavailable ({missing} missing): run `npm ci --prefix tests/js`"
    if os.environ.get("CI"):
        pytest.fail(msg)
    pytest.skip(msg)


def test_khronos_validator(tmp_path, sphere, big):
    command = _validator_or_skip()
    cases = {"sphere": sphere, "big": big, "empty": Mesh.empty()}
    paths = []
    for name, mesh in cases.items():
        for fmt in ("glb", "gltf"):
            path = tmp_path / f"{name}.{fmt}"
            path.write_bytes(export(mesh, fmt))
            paths.append(str(path))
    done = subprocess.run(command + paths, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    for report in json.loads(done.stdout):
        name = Path(report["path"]).name
        assert report["numErrors"] == 0, (
            f"{name}: {report['numErrors']} errors, {report['numWarnings']} warnings: "
            f"{report['messages']}"
        )
        assert report["numWarnings"] == 0, f"{name}: {report['messages']}"


def test_missing_validator_fails_on_ci(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="npm ci --prefix tests/js"):
        _validator_or_skip()
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="npm ci --prefix tests/js"):
        _validator_or_skip()
