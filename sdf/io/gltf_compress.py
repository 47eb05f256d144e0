"""Light glTF: quantized, meshopt- and Draco-compressed geometry (SPEC §6.5).

``compress(doc, binary, mode)`` rewrites the plain glTF that ``sdf.io.export`` builds (float32
attributes, one index accessor, tightly packed views) into one of:

- ``quantize`` (KHR_mesh_quantization): positions as 14-bit integers in uint16 (stride 8) under a
  node transform (translation = box minimum, uniform scale = one step), normals as normalized
  int8 (stride 4), float colours as normalized uint8. One step is the longest side / 16,383, so
  a coordinate moves at most half a step: under 1/32,766 of the box size, inside the 1/16,384
  the contract allows.
- ``meshopt`` (EXT_meshopt_compression over the quantized streams): triangles reordered for the
  vertex cache and vertices for fetch (meshoptimizer's own optimizers), then each attribute and
  the index buffer encoded by meshoptimizer's codecs, format version 0 (the one the extension
  defines), in a buffer beside a data-less fallback buffer as gltfpack lays them out.
- ``draco`` (KHR_draco_mesh_compression): one Draco mesh by Google's encoder (DracoPy), 14-bit
  positions and 8-bit normals; the accessors keep their float types and carry no buffer view.

Encoders are the libraries' own (meshoptimizer's Python bindings, DracoPy), not ports: both
formats are defined by those encoders' bitstreams and decoded by their own decoders in viewers.
Every extension used is also listed in ``extensionsRequired``: there is no uncompressed fallback.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COMPRESSIONS", "POSITION_BITS", "compress"]

COMPRESSIONS = ("none", "quantize", "meshopt", "draco")
POSITION_BITS = 14  # gltfpack's default: a step of size / 16,383, within the contract's 1/16,384
DRACO_LEVEL = 7  # Draco's own default speed/size trade (draco_encoder -cl 7)
NORMAL_BITS = 8

_BYTE, _UNSIGNED_BYTE, _UNSIGNED_SHORT, _UNSIGNED_INT, _FLOAT = 5120, 5121, 5123, 5125, 5126
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
QUANTIZATION, MESHOPT, DRACO = "KHR_mesh_quantization", "EXT_meshopt_compression", "KHR_draco_mesh_compression"


def _read(doc: dict, binary: bytes, index: int) -> np.ndarray:
    """Accessor ``index`` of the plain document as an (count, width) array (views tightly packed)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    width = _WIDTH[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    data = np.frombuffer(binary, _DTYPES[acc["componentType"]], acc["count"] * width, start)
    return data.reshape(acc["count"], width)


def _geometry(doc: dict, binary: bytes) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, dict]]:
    """The one primitive's attributes, its indices (uint32) and each attribute's accessor."""
    (primitive,) = doc["meshes"][0]["primitives"]
    attributes = {name: _read(doc, binary, i) for name, i in primitive["attributes"].items()}
    accessors = {name: doc["accessors"][i] for name, i in primitive["attributes"].items()}
    indices = _read(doc, binary, primitive["indices"]).ravel().astype(np.uint32, copy=False)
    return attributes, indices, accessors


def _reorder(attributes: dict[str, np.ndarray], indices: np.ndarray) -> tuple[dict, np.ndarray]:
    """Triangles in vertex-cache order, vertices in first-use order (meshoptimizer's optimizers)."""
    import meshoptimizer

    count = len(next(iter(attributes.values())))
    cached = np.empty_like(indices)
    meshoptimizer.optimize_vertex_cache_strip(cached, indices, len(indices), count)
    remap = np.empty(count, np.uint32)
    used = meshoptimizer.optimize_vertex_fetch_remap(remap, cached, len(cached), count)
    keep = remap != np.uint32(0xFFFFFFFF)  # vertices no triangle uses are dropped
    reordered = {}
    every = bool(keep.all())  # a welded mesh uses every vertex: no mask to apply
    for name, values in attributes.items():
        out = np.empty((used,) + values.shape[1:], values.dtype)
        if every:
            out[remap] = values
        else:
            out[remap[keep]] = values[keep]
        reordered[name] = out
    return reordered, remap[cached]


def _snorm(v: np.ndarray, bits: int) -> np.ndarray:
    """meshopt_quantizeSnorm: round half away from zero onto ``bits``-bit signed integers."""
    scale = (1 << (bits - 1)) - 1
    v = np.clip(v, -1, 1) * scale
    return np.trunc(v + np.where(v >= 0, 0.5, -0.5)).astype(np.int32)


def octahedral(normals: np.ndarray, bits: int = NORMAL_BITS) -> np.ndarray:
    """Unit vectors as meshopt's OCTAHEDRAL filter stores them: (u, v, 1, 0) in int8 (stride 4).

    The filter of EXT_meshopt_compression: two octahedral coordinates and the quantized 1 that
    the decoder divides by, a numpy port of ``meshopt_encodeFilterOct`` (the Python bindings
    only have its decoder). Two varying bytes instead of three compress about 1.6x better.
    """
    n = normals.astype(np.float64)
    length = np.abs(n).sum(axis=1)
    scale = np.divide(1.0, length, out=np.zeros_like(length), where=length > 0)
    x, y, z = n[:, 0] * scale, n[:, 1] * scale, n[:, 2]
    u = np.where(z >= 0, x, (1 - np.abs(y)) * np.where(x >= 0, 1.0, -1.0))
    v = np.where(z >= 0, y, (1 - np.abs(x)) * np.where(y >= 0, 1.0, -1.0))
    out = np.zeros((len(n), 4), np.int8)
    out[:, 0], out[:, 1] = _snorm(u, bits), _snorm(v, bits)
    out[:, 2] = _snorm(np.ones(1), bits)[0]
    return out


def _padded(values: np.ndarray) -> np.ndarray:
    """Rows padded with zeros to a multiple of 4 bytes (glTF vertex strides, meshopt's codec)."""
    row = values.shape[1] * values.itemsize
    extra = -row % 4 // values.itemsize
    if not extra:
        return np.ascontiguousarray(values)
    return np.ascontiguousarray(np.pad(values, ((0, 0), (0, extra))))


def _quantized(attributes: dict[str, np.ndarray], accessors: dict[str, dict], filtered: bool = False):
    """Quantized streams (rows padded to 4 bytes), their accessors, and the position transform;
    ``filtered``: float normals in meshopt's octahedral filter (their streams' filter names)."""
    streams, out_accessors, filters = {}, {}, {}
    node: dict = {}
    for name, values in attributes.items():
        acc = {"componentType": accessors[name]["componentType"], "count": len(values),
               "type": accessors[name]["type"]}
        if accessors[name].get("normalized"):
            acc["normalized"] = True
        if name == "POSITION":  # the plain accessor's min and max are the values': no pass over them
            lo = np.array(accessors[name]["min"], np.float64)
            hi = np.array(accessors[name]["max"], np.float64)
            extent = float((hi - lo).max())
            step = extent / (2 ** POSITION_BITS - 1) if extent > 0 else 1.0
            q = np.rint((values - lo.astype(np.float32)) * np.float32(1 / step)).astype(np.uint16)
            node = {"translation": lo.tolist(), "scale": [step] * 3}
            acc.update(componentType=_UNSIGNED_SHORT,  # per column: a strided axis-0 reduction is ~20x slower
                       min=[int(q[:, k].min()) for k in range(3)], max=[int(q[:, k].max()) for k in range(3)])
        elif name == "NORMAL" and acc["componentType"] == _FLOAT and filtered:
            q = octahedral(values)
            acc.update(componentType=_BYTE, normalized=True)
            filters[name] = "OCTAHEDRAL"
        elif name == "NORMAL" and acc["componentType"] == _FLOAT:
            q = np.clip(np.rint(values * 127), -127, 127).astype(np.int8)
            acc.update(componentType=_BYTE, normalized=True)
        elif name.startswith("COLOR_") and acc["componentType"] == _FLOAT:
            q = np.clip(np.rint(values * 255), 0, 255).astype(np.uint8)
            acc.update(componentType=_UNSIGNED_BYTE, normalized=True)
        else:
            q = values
        streams[name] = _padded(q)
        out_accessors[name] = acc
    return streams, out_accessors, node, filters


def _index_type(vertex_count: int) -> tuple[int, type]:
    return (_UNSIGNED_SHORT, np.uint16) if vertex_count <= 65535 else (_UNSIGNED_INT, np.uint32)


def _require(doc: dict, *names: str) -> None:
    for key in ("extensionsUsed", "extensionsRequired"):
        doc[key] = sorted(set(doc.get(key, [])) | set(names))


def _streams_doc(doc: dict, attributes, indices, accessors, meshopt: bool) -> tuple[dict, bytes]:
    """quantize / meshopt: one buffer view per stream, raw or meshopt-encoded."""
    streams, accs, transform, filters = _quantized(attributes, accessors, filtered=meshopt)
    count = len(streams["POSITION"])
    index_type, index_dtype = _index_type(count)
    raw, views, out_accessors = [], [], []
    plain_offset = 0
    names = list(streams)
    for i, name in enumerate(names + ["indices"]):
        if name == "indices":
            data = indices.astype(index_dtype)
            stride, target, n = data.itemsize, _ELEMENT_ARRAY_BUFFER, len(data)
            out_accessors.append({"bufferView": i, "componentType": index_type, "count": n, "type": "SCALAR"})
        else:
            data = streams[name]
            stride, target, n = data.shape[1] * data.itemsize, _ARRAY_BUFFER, len(data)
            out_accessors.append({"bufferView": i, **accs[name]})
        view = {"buffer": 0, "byteLength": n * stride, "target": target}
        if target == _ARRAY_BUFFER:
            view["byteStride"] = stride
        if meshopt:
            import meshoptimizer

            if name == "indices":
                blob = meshoptimizer.encode_index_buffer(indices, len(indices), count)
                ext = {"mode": "TRIANGLES"}
            else:
                blob = meshoptimizer.encode_vertex_buffer(data, n, stride)
                ext = {"mode": "ATTRIBUTES", **({"filter": filters[name]} if name in filters else {})}
            ext.update(buffer=0, byteOffset=sum(len(b) + (-len(b) % 4) for b in raw), byteLength=len(blob),
                       byteStride=stride, count=n)
            view.update(buffer=1, byteOffset=plain_offset, extensions={MESHOPT: ext})
            plain_offset += n * stride + (-(n * stride) % 4)
        else:
            blob = data.tobytes()
            view["byteOffset"] = sum(len(b) + (-len(b) % 4) for b in raw)
        raw.append(blob)
        views.append(view)
    binary = b"".join(b + b"\0" * (-len(b) % 4) for b in raw)
    doc["bufferViews"] = views
    doc["accessors"] = out_accessors
    doc["meshes"][0]["primitives"][0]["attributes"] = {name: i for i, name in enumerate(names)}
    doc["meshes"][0]["primitives"][0]["indices"] = len(names)
    doc["nodes"][0].update(transform)
    doc["buffers"] = [{"byteLength": len(binary)}]
    _require(doc, QUANTIZATION)
    if meshopt:
        doc["buffers"].append({"byteLength": plain_offset, "extensions": {MESHOPT: {"fallback": True}}})
        _require(doc, MESHOPT)
    return doc, binary


def _draco_doc(doc: dict, attributes, indices, accessors) -> tuple[dict, bytes]:
    """draco: one compressed buffer view, accessors without views (their counts from the decoder)."""
    import DracoPy

    extra = set(attributes) - {"POSITION", "NORMAL", "COLOR_0"}
    if extra:
        raise ValueError(f"draco compression does not carry the attributes {sorted(extra)}")
    positions = attributes["POSITION"]
    colors = attributes.get("COLOR_0")
    if colors is not None and accessors["COLOR_0"]["componentType"] == _FLOAT:
        colors = np.clip(np.rint(colors * 255), 0, 255).astype(np.uint8)
    blob = DracoPy.encode(positions, indices.reshape(-1, 3), quantization_bits=POSITION_BITS,
                          compression_level=DRACO_LEVEL, normals=attributes["NORMAL"].astype(np.float64),
                          normal_quantization_bits=NORMAL_BITS, colors=colors)
    # the attributes' unique ids, and the point count, are the encoder's: read them back from its
    # own decoder (Draco may merge duplicate points)
    decoded = DracoPy.decode(blob)
    ids = {0: "POSITION", 1: "NORMAL", 2: "COLOR_0"}  # Draco's GeometryAttribute types
    unique = {ids[a["attribute_type"]]: a["unique_id"] for a in decoded.attributes if a["attribute_type"] in ids}
    count = len(decoded.points)
    index_type, _ = _index_type(count)
    out_accessors, names = [], ["POSITION", "NORMAL"] + (["COLOR_0"] if colors is not None else [])
    for name in names:
        acc = {"componentType": _FLOAT, "count": count, "type": accessors[name]["type"]}
        if name == "POSITION":
            acc.update(min=accessors[name]["min"], max=accessors[name]["max"])
        if name == "COLOR_0":
            width = colors.shape[1]
            acc.update(componentType=_UNSIGNED_BYTE, normalized=True, type=f"VEC{width}")
        out_accessors.append(acc)
    out_accessors.append({"componentType": index_type, "count": len(indices), "type": "SCALAR"})
    binary = blob + b"\0" * (-len(blob) % 4)
    doc["bufferViews"] = [{"buffer": 0, "byteOffset": 0, "byteLength": len(blob)}]
    doc["accessors"] = out_accessors
    primitive = doc["meshes"][0]["primitives"][0]
    primitive["attributes"] = {name: i for i, name in enumerate(names)}
    primitive["indices"] = len(names)
    primitive["extensions"] = {DRACO: {"bufferView": 0, "attributes": {n: unique[n] for n in names}}}
    doc["buffers"] = [{"byteLength": len(binary)}]
    _require(doc, DRACO)
    return doc, binary


def compress(doc: dict, binary: bytes, mode: str) -> tuple[dict, bytes]:
    """The plain glTF ``(doc, binary)`` with its one primitive's geometry compressed by ``mode``.

    ``mode`` is one of :data:`COMPRESSIONS`; ``"none"``, and a document with no mesh (an empty
    scene), come back unchanged. The document is modified in place and returned.

    >>> from sdf.io.export import _gltf_parts
    >>> from sdf.mesh.indexed import Mesh
    >>> verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> tetra = Mesh(verts, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]), verts - 0.25)
    >>> doc, data = compress(*_gltf_parts(tetra), "meshopt")
    >>> doc["extensionsRequired"], doc["accessors"][0]["max"], len(doc["buffers"])
    (['EXT_meshopt_compression', 'KHR_mesh_quantization'], [16383, 16383, 16383], 2)
    >>> compress(*_gltf_parts(tetra), "zip")
    Traceback (most recent call last):
      ...
    ValueError: unknown compression 'zip': choose one of none, quantize, meshopt, draco
    """
    if mode not in COMPRESSIONS:
        raise ValueError(f"unknown compression {mode!r}: choose one of {', '.join(COMPRESSIONS)}")
    if mode == "none" or not doc.get("meshes"):
        return doc, binary
    attributes, indices, accessors = _geometry(doc, binary)
    if mode == "draco":
        return _draco_doc(doc, attributes, indices, accessors)
    if mode == "meshopt":
        attributes, indices = _reorder(attributes, indices)
    return _streams_doc(doc, attributes, indices, accessors, meshopt=mode == "meshopt")
