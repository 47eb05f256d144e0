"""Mesh exporters: pure ``(mesh) -> bytes`` functions keyed by format name.

glTF and GLB are Y-up by their specification, so they map scene (x, y, z) to
glTF (x, z, -y), a proper rotation that keeps the winding counter-clockwise.
The other formats keep scene axes.

Examples
--------
>>> from sdf.mesh.indexed import Mesh
>>> sorted(EXPORTERS) == sorted(MEDIA_TYPES)
True
>>> export(Mesh.empty(), "off")
b'OFF\\n0 0 0\\n'
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Callable

import numpy as np

from sdf.io.gltf_compress import COMPRESSIONS, compress
from sdf.io.threemf import MEDIA_TYPE as THREEMF_MEDIA_TYPE
from sdf.io.threemf import export_3mf
from sdf.mesh.indexed import Mesh

__all__ = ["EXPORTERS", "MEDIA_TYPES", "export"]

GENERATOR = "sdf-service"

# glTF constants
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UNSIGNED_SHORT, _UNSIGNED_INT = 5126, 5123, 5125
_TRIANGLES = 4


def _to_gltf_axes(a: np.ndarray) -> np.ndarray:
    """Scene (x, y, z) -> glTF (x, z, -y), as float32."""
    out = np.empty(a.shape, np.float32)
    out[:, 0] = a[:, 0]
    out[:, 1] = a[:, 2]
    out[:, 2] = -a[:, 1]
    return out


def _unit_float32(n: np.ndarray) -> np.ndarray:
    """Renormalise float32 normals so they are unit length in float32."""
    length = np.sqrt(np.einsum("ij,ij->i", n, n, dtype=np.float32))
    bad = ~(length > 0)
    length[bad] = 1.0
    n = n / length[:, None]
    n[bad] = (0.0, 1.0, 0.0)
    return n.astype(np.float32, copy=False)


def _column_extreme(a: np.ndarray, reduce) -> list[float]:
    # per column: a strided reduction along axis 0 is ~20x slower on (V, 3)
    return [float(reduce(a[:, k])) for k in range(a.shape[1])]


def _pad4(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def _gltf_parts(mesh: Mesh) -> tuple[dict, bytes]:
    """The glTF JSON document and its binary buffer."""
    doc: dict = {
        "asset": {"version": "2.0", "generator": GENERATOR},
        "scene": 0,
        "scenes": [{}],
    }
    if len(mesh.faces) == 0:
        return doc, b""  # zero-count accessors are invalid: a scene with no meshes
    positions = _to_gltf_axes(mesh.vertices)
    normals = _unit_float32(_to_gltf_axes(mesh.normals))
    wide = len(mesh.vertices) > 65535
    indices = mesh.faces.astype(np.uint32 if wide else np.uint16).ravel()
    blobs = [positions.tobytes(), normals.tobytes(), indices.tobytes()]
    targets = [_ARRAY_BUFFER, _ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER]
    if mesh.colors is not None:  # COLOR_0 in linear light, as glTF requires: view and accessor 3
        blobs.append(mesh.linear_colors.tobytes())
        targets.append(_ARRAY_BUFFER)
    views, offset = [], 0
    for blob, target in zip(blobs, targets):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob), "target": target})
        offset += len(blob) + (-len(blob) % 4)
    binary = b"".join(_pad4(b, b"\0") for b in blobs)
    nv = len(positions)
    doc["scenes"] = [{"nodes": [0]}]
    doc["nodes"] = [{"mesh": 0}]
    doc["meshes"] = [{"primitives": [{
        "attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "mode": _TRIANGLES}]}]
    doc["accessors"] = [
        {"bufferView": 0, "componentType": _FLOAT, "count": nv, "type": "VEC3",
         "min": _column_extreme(positions, np.min),
         "max": _column_extreme(positions, np.max)},
        {"bufferView": 1, "componentType": _FLOAT, "count": nv, "type": "VEC3"},
        {"bufferView": 2, "componentType": _UNSIGNED_INT if wide else _UNSIGNED_SHORT,
         "count": len(indices), "type": "SCALAR"},
    ]
    if mesh.colors is not None:
        doc["accessors"].append({"bufferView": 3, "componentType": _FLOAT, "count": nv, "type": "VEC3"})
        doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = 3
    doc["bufferViews"] = views
    doc["buffers"] = [{"byteLength": len(binary)}]
    return doc, binary


def export_glb(mesh: Mesh, compression: str = "none") -> bytes:
    """Binary glTF 2.0 (one JSON chunk, one BIN chunk); ``compression`` as in sdf.io.gltf_compress."""
    doc, binary = compress(*_gltf_parts(mesh), compression)
    chunk_json = _pad4(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    chunks = [struct.pack("<II", len(chunk_json), 0x4E4F534A), chunk_json]
    if binary:
        chunks += [struct.pack("<II", len(binary), 0x004E4942), binary]
    body = b"".join(chunks)
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def export_gltf(mesh: Mesh, compression: str = "none") -> bytes:
    """glTF 2.0 JSON with the buffer embedded as a base64 data URI; ``compression`` as for glb."""
    doc, binary = compress(*_gltf_parts(mesh), compression)
    if not binary:
        return json.dumps(doc, separators=(",", ":")).encode()
    prefix = "data:application/octet-stream;base64,"
    doc["buffers"][0]["uri"] = prefix
    text = json.dumps(doc, separators=(",", ":")).encode()
    # splice the base64 text in after serialising: json.dumps would scan it for escapes
    head, tail = text.split(f'"{prefix}"'.encode())
    return b"".join([head, f'"{prefix}'.encode(), base64.b64encode(binary), b'"', tail])


def _index_lines(prefix: str, faces: np.ndarray, tokens: list[str]) -> str:
    """One line per face, ``prefix`` then the three tokens of its vertices.

    Formatting each vertex's token once and gathering the strings is twice as fast
    as formatting every face corner with ``%d``.
    """
    gathered = np.array(tokens, dtype=object)[faces].ravel() if len(faces) else ()
    return f"{prefix} %s %s %s\n" * len(faces) % tuple(gathered)


def _float_lines(prefix: str, values: np.ndarray, spec: str) -> str:
    return f"{prefix}{spec} {spec} {spec}\n" * len(values) % tuple(values.ravel().tolist())


def export_obj(mesh: Mesh) -> bytes:
    """Wavefront OBJ with ``vn`` normals; faces ``f a//a b//b c//c`` (1-based); vertex colours
    as ``v x y z r g b`` (sRGB 0..1) when the mesh has them."""
    nv, nf = len(mesh.vertices), len(mesh.faces)
    header = f"# {GENERATOR}\n# vertices {nv} faces {nf}\n"
    if mesh.colors is None:
        v = _float_lines("v ", mesh.vertices, "%.9g")
    else:
        xyzrgb = np.hstack([mesh.vertices, mesh.colors])
        v = "v %.9g %.9g %.9g %.6g %.6g %.6g\n" * nv % tuple(xyzrgb.ravel().tolist())
    vn = _float_lines("vn ", mesh.normals, "%.6g")
    f = _index_lines("f", mesh.faces, [f"{i}//{i}" for i in range(1, nv + 1)])
    return (header + v + vn + f).encode()


def export_stl(mesh: Mesh) -> bytes:
    """Binary STL with unit facet normals from the (float64) triangle geometry."""
    tri = mesh.vertices[mesh.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.sqrt(np.einsum("ij,ij->i", n, n))
    length[length == 0] = np.inf  # degenerate facets get a zero normal
    n /= length[:, None]
    record = np.dtype([("normal", "<f4", 3), ("tri", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.empty(len(tri), record)
    data["normal"] = n
    data["tri"] = tri
    data["attr"] = 0
    header = f"binary STL from {GENERATOR}".encode().ljust(80, b" ")
    return header + struct.pack("<I", len(tri)) + data.tobytes()


def export_ply(mesh: Mesh) -> bytes:
    """Binary little-endian PLY with vertex normals, and ``red green blue`` (uchar, sRGB) when
    the mesh has colours."""
    nv, nf = len(mesh.vertices), len(mesh.faces)
    rgb = "" if mesh.colors is None else "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment generated by {GENERATOR}\n"
        f"element vertex {nv}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"{rgb}element face {nf}\n"
        "property list uchar int vertex_indices\nend_header\n"
    ).encode()
    verts = np.empty(nv, [("xyz", "<f4", 3), ("normal", "<f4", 3)] + ([] if not rgb else [("rgb", "u1", 3)]))
    verts["xyz"] = mesh.vertices
    verts["normal"] = mesh.normals
    if rgb:
        verts["rgb"] = color_bytes(mesh.colors)
    face = np.zeros(nf, np.dtype([("n", "u1"), ("idx", "<i4", 3)]))
    face["n"] = 3
    face["idx"] = mesh.faces
    return header + verts.tobytes() + face.tobytes()


def export_off(mesh: Mesh) -> bytes:
    """Object File Format, text; ``COFF`` with ``x y z r g b a`` (0..255) when the mesh has colours."""
    nv, nf = len(mesh.vertices), len(mesh.faces)
    f = _index_lines("3", mesh.faces, list(map(str, range(nv))))
    if mesh.colors is None:
        return f"OFF\n{nv} {nf} 0\n{_float_lines('', mesh.vertices, '%.9g')}{f}".encode()
    rgba = np.hstack([color_bytes(mesh.colors), np.full((nv, 1), 255, np.uint8)])
    rows = np.empty((nv, 7), dtype=object)
    rows[:, :3], rows[:, 3:] = mesh.vertices.tolist(), rgba.tolist()
    v = "%.9g %.9g %.9g %d %d %d %d\n" * nv % tuple(rows.ravel().tolist())
    return f"COFF\n{nv} {nf} 0\n{v}{f}".encode()


def color_bytes(colors: np.ndarray) -> np.ndarray:
    """sRGB colours in 0..1 → (V, 3) uint8, rounded."""
    return np.rint(np.clip(colors, 0.0, 1.0) * 255.0).astype(np.uint8)


EXPORTERS: dict[str, Callable[[Mesh], bytes]] = {
    "glb": export_glb,
    "gltf": export_gltf,
    "obj": export_obj,
    "stl": export_stl,
    "ply": export_ply,
    "off": export_off,
    "3mf": export_3mf,
}

MEDIA_TYPES: dict[str, str] = {
    "glb": "model/gltf-binary",
    "gltf": "model/gltf+json",
    "obj": "model/obj",
    "stl": "model/stl",
    "ply": "application/ply",
    "off": "model/x-off",
    "3mf": THREEMF_MEDIA_TYPE,
}


def export(mesh: Mesh, fmt: str, compression: str = "none") -> bytes:
    """Serialise ``mesh`` in format ``fmt``.

    Parameters
    ----------
    mesh : Mesh
        The mesh to write.
    fmt : str
        One of ``glb``, ``gltf``, ``obj``, ``stl``, ``ply``, ``off``, ``3mf`` (case-insensitive).
    compression : str
        For ``glb`` and ``gltf`` only: ``none`` (default), ``quantize``, ``meshopt`` or ``draco``
        (SPEC §6.5; sdf.io.gltf_compress).

    Returns
    -------
    bytes
        The file's contents; its media type is ``MEDIA_TYPES[fmt.lower()]``. glTF and GLB map
        scene (x, y, z) to their Y-up axes (x, z, -y); the other formats keep scene axes.

    Raises
    ------
    ValueError
        If ``fmt`` is not a known format, or ``compression`` not one for it.

    Examples
    --------
    >>> import sdf
    >>> m = sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), resolution=16)
    >>> data = export(m, "STL")
    >>> data[:6], len(data) == 84 + 50 * len(m.faces)
    (b'binary', True)
    >>> export(m, "obj").splitlines()[0], export(m, "glb")[:4], MEDIA_TYPES["glb"]
    (b'# sdf-service', b'glTF', 'model/gltf-binary')
    >>> export(m, "dxf")
    Traceback (most recent call last):
      ...
    ValueError: unknown mesh format 'dxf': choose one of glb, gltf, obj, stl, ply, off, 3mf
    """
    try:
        exporter = EXPORTERS[fmt.lower()]
    except (KeyError, AttributeError):
        valid = ", ".join(EXPORTERS)
        raise ValueError(f"unknown mesh format {fmt!r}: choose one of {valid}") from None
    if compression != "none":
        if compression not in COMPRESSIONS:
            raise ValueError(f"unknown compression {compression!r}: choose one of {', '.join(COMPRESSIONS)}")
        if fmt.lower() not in ("glb", "gltf"):
            raise ValueError(f"compression {compression!r} is for glb and gltf, not {fmt.lower()}")
        return exporter(mesh, compression)
    return exporter(mesh)
