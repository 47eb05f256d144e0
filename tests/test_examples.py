"""Every example scene of openapi/examples is a valid /v1/mesh request whose mesh is closed,
manifold, outward and free of degenerate triangles, has the genus, components and volume that
tests/data/examples.json expects, and exports to every format (read back by trimesh); together the
examples cover every node type of SPEC §2."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

import sdf
from sdf.eval.bounds import bounds

EXAMPLES = sorted((Path(__file__).parent.parent / "openapi" / "examples").glob("*.json"))
REQUEST_KEYS = {"summary", "description", "scene", "resolution", "bounds", "format"}
MEASURES = json.loads((Path(__file__).parent / "data" / "examples.json").read_text())
CASES = {case["name"]: case for case in MEASURES["cases"]}


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def _nodes(scene: dict):
    """Every node of a scene (depth first)."""
    stack = [scene]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(node.get("children", []))
        if "child" in node:
            stack.append(node["child"])


@pytest.fixture(scope="module", params=EXAMPLES, ids=[p.stem for p in EXAMPLES])
def example(request):
    body = _load(request.param)
    node = sdf.load(body["scene"])
    mesh = sdf.mesh(node, resolution=body["resolution"], bounds=body.get("bounds"), method="dense")
    return request.param.stem, body, node, mesh


def test_example_is_a_mesh_request(example):
    _, body, node, _ = example
    assert set(body) <= REQUEST_KEYS and {"summary", "description", "scene"} <= set(body)
    assert body["format"] in sdf.EXPORTERS and body["resolution"] == 64
    # explicit bounds only where the scene needs them
    assert ("bounds" in body) == (bounds(node) is None)


def test_example_mesh_is_closed_manifold_and_outward(example):
    *_, mesh = example
    assert len(mesh.faces) > 0
    assert mesh.is_closed(), "each directed edge must be used once, and its reverse once"
    mesh.check_manifold3d()
    assert mesh.volume > 0, "faces must wind outward"
    assert mesh.degenerate_faces() == 0


def test_every_example_has_expected_measures():
    missing = sorted({path.stem for path in EXAMPLES} - set(CASES))
    assert not missing, f"add a case to tests/data/examples.json for each of {missing}"
    assert sorted(CASES) == [path.stem for path in EXAMPLES], "a case without its example"
    assert len(CASES) == len(MEASURES["cases"]), "one case per example"
    assert all(_load(path)["resolution"] == MEASURES["resolution"] for path in EXAMPLES)


def test_example_has_its_expected_genus_components_and_volume(example):
    name, body, node, mesh = example
    assert name in CASES, f"add a case for {name} to tests/data/examples.json"
    case = CASES[name]
    resolution = case.get("resolution", MEASURES["resolution"])
    if resolution != body["resolution"]:  # thin parts: the case states a finer one
        mesh = sdf.mesh(node, resolution=resolution, bounds=body.get("bounds"), method="dense")
    expected = case["volume"]
    if case.get("capped"):  # closed on the bounds' planes (sdf.mesh.caps): nothing past them
        lo, hi = np.array(body["bounds"]["min"], float), np.array(body["bounds"]["max"], float)
        assert np.all(mesh.vertices >= lo) and np.all(mesh.vertices <= hi)
    error = mesh.volume / expected - 1
    summary = (f"{case['name']} at {resolution}: genus {mesh.genus}, {mesh.components} components, "
               f"volume {mesh.volume:.6f} against {expected:.6f} (error {error:+.3%})")
    assert (mesh.genus, mesh.components) == (case["genus"], case["components"]), summary
    assert abs(error) < case.get("tolerance", MEASURES["tolerance"]), summary


def _read_back(data: bytes, fmt: str) -> trimesh.Trimesh:
    loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False)
    if fmt in ("glb", "gltf", "3mf"):  # a Scene holding our one mesh, untransformed
        assert isinstance(loaded, trimesh.Scene) and len(loaded.geometry) == 1
        (node,) = loaded.graph.nodes_geometry
        np.testing.assert_array_equal(loaded.graph[node][0], np.eye(4))
        (loaded,) = loaded.geometry.values()
    assert isinstance(loaded, trimesh.Trimesh)
    return loaded


@pytest.mark.parametrize("fmt", sorted(sdf.EXPORTERS))
def test_example_exports(example, fmt):
    *_, mesh = example
    read = _read_back(mesh.export(fmt), fmt)
    assert len(read.faces) == len(mesh.faces)
    if fmt == "stl":  # a triangle soup: weld it to compare
        assert len(read.vertices) == 3 * len(mesh.faces)
        read.merge_vertices()
    assert len(read.vertices) == len(mesh.vertices)
    assert read.is_watertight
    assert read.volume == pytest.approx(mesh.volume, rel=1e-5)  # glTF's axis swap is a rotation


def test_examples_cover_every_node_type_and_variant():
    nodes = [node for path in EXAMPLES for node in _nodes(_load(path)["scene"])]
    assert {node["type"] for node in nodes} == set(sdf.NODE_TYPES)
    skeletons = [node for node in nodes if node["type"] == "skeleton"]
    assert {s["shape"] for s in skeletons} == {"point", "segment", "polyline", "bezier", "catmull_rom"}
    assert {s.get("kernel", "wyvill") for s in skeletons} == {"wyvill", "blinn", "metaball", "soft_object"}
    assert any(isinstance(s["radius"], list) for s in skeletons)
    assert any(s.get("weight", 1) < 0 for s in skeletons)
    for kind in ("union", "intersection", "difference"):
        smooth = {node.get("smooth", 0) > 0 for node in nodes if node["type"] == kind}
        assert smooth == {True, False}, f"{kind}: want a smooth and a sharp example"
    transforms = [node for node in nodes if node["type"] == "transform"]
    assert any("axis" in t.get("rotate", {}) for t in transforms)
    assert any("euler" in t.get("rotate", {}) for t in transforms)
    assert any(isinstance(t.get("scale"), list) and len(set(t["scale"])) > 1 for t in transforms)
    assert any(isinstance(t.get("scale"), (int, float)) for t in transforms)
    repeats = [node for node in nodes if node["type"] == "repeat"]
    assert {"count" in r for r in repeats} == {True, False}
    assert any(node["type"] == "blend" and any(c["type"] != "skeleton" for c in node["children"])
               for node in nodes)


def test_examples_have_distinct_summaries():
    summaries = [_load(path)["summary"] for path in EXAMPLES]
    assert len(set(summaries)) == len(summaries) >= 15


LINK = {"type": "torus", "major_radius": 0.38, "minor_radius": 0.09}
THIN_CHAIN = {"type": "repeat", "spacing": [1.6, 1, 1], "count": [4, 1, 1], "child": {"type": "union", "children": [
    {"type": "transform", "translate": [-0.4, 0, 0], "scale": [1.45, 1, 1], "child": LINK},
    {"type": "transform", "translate": [0.4, 0, 0], "rotate": {"axis": [1, 0, 0], "angle": 90},
     "scale": [1.45, 1, 1], "child": LINK}]}}
FINE_GYROID = {"type": "intersection", "children": [
    {"type": "sphere", "radius": 1.0, "center": [1.0, 0.25, 1.0]}, {"type": "gyroid", "period": 0.3}]}


@pytest.mark.parametrize("scene, resolution", [(THIN_CHAIN, 64), (FINE_GYROID, 24)],
                         ids=["thin chain", "fine gyroid"])
@pytest.mark.parametrize("method", ["dense", "sparse"])
def test_mesh_with_cell_interior_vertices_is_closed(scene, resolution, method):
    """Lewiner's marching cubes adds vertices inside ambiguous cells (MC33 tunnels)."""
    mesh = sdf.mesh(sdf.load(scene), resolution=resolution, method=method)
    assert mesh.is_closed() and mesh.degenerate_faces() == 0
    mesh.check_manifold3d()
