"""Colour (SPEC §6.3): each rule on a small scene, colours kept through meshing and its options,
pruning and sparse meshing change no colour, and every format carries them to an independent reader
(trimesh, pymeshlab, lib3mf) and past the Khronos glTF validator."""

from __future__ import annotations

import importlib
import io
import json
import struct
import subprocess
import zipfile

import numpy as np
import pytest
import trimesh

import sdf
from sdf.eval import color
from sdf.eval.color import colors
from sdf.eval.prune import assess, prune

RED, BLUE, GREEN = "#ff0000", "#0000ff", "#00ff00"
DEFAULT = (0xD9 / 255, 0xA4 / 255, 0x41 / 255)


def to_linear(c):
    """IEC 61966-2-1, written out here as the reference the library is checked against."""
    c = np.asarray(c, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def to_srgb(c):
    c = np.asarray(c, float)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[i : i + 2], 16) / 255 for i in (1, 3, 5)])


def sphere(radius=1.0, center=(0, 0, 0), color=None) -> dict:
    node = {"type": "sphere", "radius": radius, "center": list(center)}
    return {**node, "color": color} if color else node


def at(scene: dict, points) -> np.ndarray:
    return colors(sdf.load(scene), np.asarray(points, float))


# -- the rules, one small scene each -----------------------------------------------------------


def test_srgb_of_repeated_rows_is_converted_once_per_run_with_the_same_result():
    """Runs of equal rows (converted once each) give the rows' own conversion, as do rows
    that all differ, values past 0..1 (clipped), a NaN, and a flat array."""
    rng = np.random.default_rng(2)
    palette = np.r_[rng.uniform(0, 1, (6, 3)), [[-0.5, 0.002, 1.5], [np.nan, 0.5, 0.5]]]
    runs = np.repeat(palette[rng.integers(0, len(palette), 300)], rng.integers(1, 9, 300), axis=0)
    mixed = rng.uniform(-0.1, 1.1, (500, 3))
    for linear in (runs, mixed, runs[:1], runs.ravel()):
        clipped = np.clip(linear, 0.0, 1.0)
        expected = np.where(clipped <= 0.0031308, clipped * 12.92, 1.055 * clipped ** (1 / 2.4) - 0.055)
        assert np.array_equal(color.linear_to_srgb(linear), expected, equal_nan=True)


def test_sharp_union_takes_the_winner():
    scene = {"type": "union", "children": [sphere(1, (-0.8, 0, 0), RED), sphere(1, (0.8, 0, 0), BLUE)]}
    np.testing.assert_allclose(at(scene, [[-1.8, 0, 0], [1.8, 0, 0], [-0.8, 1, 0]]),
                               [rgb(RED), rgb(BLUE), rgb(RED)], atol=1e-12)


def test_difference_wall_has_the_cutters_colour():
    scene = {"type": "difference", "children": [sphere(1, color=RED),
                                                {"type": "box", "size": [1, 1, 3], "color": BLUE}]}
    # on the sphere outside the box, and on the box's wall inside the sphere
    np.testing.assert_allclose(at(scene, [[1, 0, 0], [0.5, 0.1, 0.2]]), [rgb(RED), rgb(BLUE)], atol=1e-12)
    mesh = sdf.mesh(sdf.load(scene), 48)
    wall = np.abs(np.abs(mesh.vertices[:, :2]).max(axis=1) - 0.5) < 1e-3  # on the box's sides
    on_wall = wall & (np.linalg.norm(mesh.vertices, axis=1) < 0.97)  # and inside the sphere
    assert on_wall.sum() > 50
    np.testing.assert_allclose(mesh.colors[on_wall], np.broadcast_to(rgb(BLUE), (on_wall.sum(), 3)),
                               atol=1e-12)
    outer = np.linalg.norm(mesh.vertices, axis=1) > 0.99
    assert outer.sum() > 100
    red = outer & ~wall
    np.testing.assert_allclose(mesh.colors[red], np.broadcast_to(rgb(RED), (red.sum(), 3)), atol=1e-12)


def test_smooth_union_mixes_the_neck_with_the_smooth_minimums_weight():
    k = 0.5
    scene = {"type": "union", "smooth": k,
             "children": [sphere(1, (-1, 0, 0), RED), sphere(1, (1, 0, 0), BLUE)]}
    x = np.linspace(-0.4, 0.4, 9)
    points = np.stack([x, np.full_like(x, 0.3), np.zeros_like(x)], axis=1)
    a = np.linalg.norm(points - [-1, 0, 0], axis=1) - 1
    b = np.linalg.norm(points - [1, 0, 0], axis=1) - 1
    # Quilez's polynomial smooth minimum in its mix form: mix(b, a, h) - k h (1 - h), h = the weight of a
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0, 1)
    expected = to_srgb(h[:, None] * to_linear(rgb(RED)) + (1 - h[:, None]) * to_linear(rgb(BLUE)))
    np.testing.assert_allclose(at(scene, points), expected, atol=1e-12)
    # the same weight gives the field's value there
    np.testing.assert_allclose(sdf.load(scene)(points), h * a + (1 - h) * b - k * h * (1 - h), atol=1e-12)
    far = at(scene, [[-2, 0, 0], [2, 0, 0]])  # more than k apart: the winner alone
    np.testing.assert_allclose(far, [rgb(RED), rgb(BLUE)], atol=1e-12)


def test_blend_mixes_by_potential():
    scene = {"type": "blend", "children": [
        {"type": "skeleton", "shape": "point", "points": [[-0.6, 0, 0]], "radius": 0.6, "color": RED},
        {"type": "skeleton", "shape": "point", "points": [[0.6, 0, 0]], "radius": 0.6, "color": BLUE}]}
    node = sdf.load(scene)
    middle = at(scene, [[0, 0.4, 0]])[0]
    np.testing.assert_allclose(middle, to_srgb((to_linear(rgb(RED)) + to_linear(rgb(BLUE))) / 2), atol=1e-12)
    from sdf.eval.point import potential

    p = np.array([[-0.3, 0.5, 0.1], [0.2, -0.4, 0.3]])
    w = np.array([potential(c, p, node) for c in node.children])
    w = w / w.sum(axis=0)
    expected = to_srgb(w[0][:, None] * to_linear(rgb(RED)) + w[1][:, None] * to_linear(rgb(BLUE)))
    np.testing.assert_allclose(colors(node, p), expected, atol=1e-12)
    assert at(scene, [[-1.2, 0, 0]])[0][0] > 0.99  # out of the other's reach: its own colour


def test_morph_mixes_by_t():
    scene = {"type": "morph", "t": 0.25, "children": [sphere(1, color=RED), {"type": "box", "size": [1, 1, 1],
                                                                              "color": BLUE}]}
    expected = to_srgb(0.75 * to_linear(rgb(RED)) + 0.25 * to_linear(rgb(BLUE)))
    np.testing.assert_allclose(at(scene, [[0.7, 0, 0], [0, 0, -0.6]]), [expected, expected], atol=1e-12)


def test_a_nodes_colour_overrides_its_subtree():
    inner = {"type": "union", "color": GREEN,
             "children": [sphere(1, (-0.8, 0, 0), RED), sphere(1, (0.8, 0, 0))]}
    scene = {"type": "union", "children": [inner, sphere(0.5, (0, 0, 2), BLUE)]}
    np.testing.assert_allclose(at(scene, [[-1.8, 0, 0], [1.8, 0, 0], [0, 0, 2.5]]),
                               [rgb(GREEN), rgb(GREEN), rgb(BLUE)], atol=1e-12)


def test_default_colour_and_none():
    scene = {"type": "union", "children": [sphere(1, (-2, 0, 0), RED), sphere(1, (2, 0, 0))]}
    np.testing.assert_allclose(at(scene, [[3, 0, 0]])[0], DEFAULT, atol=1e-12)
    assert at({"type": "union", "children": [sphere(1), sphere(1, (1, 0, 0))]}, [[0, 0, 0]]) is None
    plain = sdf.mesh(sdf.load(sphere(1)), 16)
    assert plain.colors is None
    assert b"COLOR_0" not in plain.export("glb") and b"red" not in plain.export("ply")
    assert plain.export("off").startswith(b"OFF\n")


def test_operators_pass_the_colour_of_the_child_where_they_sample_it():
    pair = {"type": "union", "children": [sphere(0.5, (-0.6, 0, 0), RED), sphere(0.5, (0.6, 0, 0), BLUE)]}
    moved = {"type": "transform", "translate": [0, 0, 3], "rotate": {"axis": [0, 0, 1], "angle": 180},
             "child": pair}
    # rotated half a turn: the red sphere is now on +x
    np.testing.assert_allclose(at(moved, [[1.1, 0, 3], [-1.1, 0, 3]]), [rgb(RED), rgb(BLUE)], atol=1e-12)
    mirrored = {"type": "mirror", "axes": ["x"], "child": pair}
    np.testing.assert_allclose(at(mirrored, [[-1.1, 0, 0]]), [rgb(BLUE)], atol=1e-12)
    shelled = {"type": "shell", "thickness": 0.1, "child": pair}
    np.testing.assert_allclose(at(shelled, [[-1.15, 0, 0]]), [rgb(RED)], atol=1e-12)
    repeated = {"type": "repeat", "spacing": [4, 4, 4], "count": [3, 1, 1], "child": pair}
    np.testing.assert_allclose(at(repeated, [[4 - 1.1, 0, 0], [4 + 1.1, 0, 0]]), [rgb(RED), rgb(BLUE)],
                               atol=1e-12)


# -- pruning, sparse meshing, the mesh's options ---------------------------------------------


def coloured_blobs(count=40, seed=3) -> dict:
    rng = np.random.default_rng(seed)
    children = [sphere(float(r), c.tolist(), "#%02x%02x%02x" % tuple(rng.integers(0, 256, 3)))
                for r, c in zip(rng.uniform(0.15, 0.35, count), rng.uniform(-1, 1, (count, 3)))]
    return {"type": "union", "smooth": 0.1, "children": children}


def test_pruned_tiles_give_the_whole_trees_colours(monkeypatch):
    node = sdf.load(coloured_blobs())
    mesh = sdf.mesh(node, 48)
    assert len(mesh.vertices) > color.TILE_MIN_POINTS  # tiles were pruned
    groups = color._pruned(node, mesh.vertices)
    widths = [len(getattr(tree, "children", (tree,))) for tree, _ in groups]
    assert len(groups) > 4 and max(widths) < len(node.children)
    monkeypatch.setattr(color, "TILE_MIN_POINTS", 10**12)  # the whole tree at every vertex
    np.testing.assert_array_equal(mesh.colors, colors(node, mesh.vertices))


def test_colours_on_threads_are_those_of_one_thread():
    """Pieces of every pruned tree's points coloured side by side (small pieces, three threads)
    give each vertex the colour the one-thread pass gives it, bit for bit."""
    node = sdf.load(coloured_blobs())
    vertices = sdf.mesh(node, 48).vertices
    np.testing.assert_array_equal(colors(node, vertices, chunk=997, threads=3), colors(node, vertices))


def test_a_pruned_node_keeps_its_colour():
    node = sdf.load({"type": "union", "color": GREEN, "children": [sphere(1, (-3, 0, 0), RED),
                                                                   sphere(1, (3, 0, 0), BLUE)]})
    (tree, _), = prune(node, assess(node, np.array([[-3.0, 0, 0]]), np.full((1, 3), 0.5))[2])
    assert tree.color == tuple(rgb(GREEN)) and tree.center == (-3.0, 0.0, 0.0)
    nested = sdf.load({"type": "union", "children": [
        {"type": "union", "color": GREEN, "children": [sphere(1, (-3, 0, 0), RED), sphere(1, (0, 0, 0))]},
        sphere(1, (3, 0, 0), BLUE)]})
    points = np.array([[-4, 0, 0], [-1, 0, 0], [4, 0, 0]], float)
    from sdf.eval.prune import flatten

    np.testing.assert_array_equal(colors(flatten(nested), points), colors(nested, points))
    np.testing.assert_allclose(colors(nested, points), [rgb(GREEN), rgb(GREEN), rgb(BLUE)], atol=1e-12)


def canonical_colors(mesh: sdf.Mesh) -> np.ndarray:
    return mesh.colors[np.lexsort(mesh.vertices.T[::-1])]


@pytest.mark.parametrize("scene", [coloured_blobs(24), {"type": "difference", "children": [
    sphere(1, color=RED), {"type": "cylinder", "radius": 0.4, "height": 3, "color": BLUE}]}],
    ids=["smooth-blobs", "cut"])
def test_sparse_and_dense_give_the_same_colours(scene):
    node = sdf.load(scene)
    dense, sparse = sdf.mesh(node, 40, method="dense"), sdf.mesh(node, 40, method="sparse")
    np.testing.assert_array_equal(canonical_colors(dense), canonical_colors(sparse))


@pytest.mark.parametrize("options", [{"booleans": "exact"}, {"decimate": 0.3}, {"smooth": 5}],
                         ids=["exact", "decimate", "smooth"])
def test_colours_are_those_of_the_final_vertices(options):
    node = sdf.load({"type": "difference", "children": [
        sphere(1, color=RED), {"type": "box", "size": [1, 1, 3], "color": BLUE}]})
    mesh = sdf.mesh(node, 40, **options)
    assert mesh.colors.shape == mesh.vertices.shape
    np.testing.assert_array_equal(mesh.colors, colors(node, mesh.vertices))
    # both colours are there: the box's blue on the cut (7 % of the vertices where manifold3d 4.0
    # keeps fewer vertices on flat faces than 3.5's 11 %) and the sphere's red
    assert (mesh.colors[:, 2] > 0.99).mean() > 0.05 and (mesh.colors[:, 0] > 0.99).mean() > 0.3


# -- every format, read back by a reader nobody here wrote -----------------------------------------


@pytest.fixture(scope="module")
def painted() -> sdf.Mesh:
    scene = {"type": "union", "smooth": 0.3, "children": [
        sphere(0.8, (-0.6, 0, 0), RED), sphere(0.8, (0.6, 0, 0), "#3366cc"),
        {"type": "box", "size": [0.4, 0.4, 2.2], "color": GREEN}]}
    return sdf.mesh(sdf.load(scene), 32)


def bytes_of(mesh) -> np.ndarray:
    return np.rint(mesh.colors * 255).astype(np.uint8)


def test_gltf_colour_is_linear_floats(painted):
    data = painted.export("glb")
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + length])
    primitive = doc["meshes"][0]["primitives"][0]
    accessor = doc["accessors"][primitive["attributes"]["COLOR_0"]]
    assert (accessor["type"], accessor["componentType"]) == ("VEC3", 5126)  # floats
    assert accessor["count"] == len(painted.vertices)
    view = doc["bufferViews"][accessor["bufferView"]]
    binary = data[20 + length + 8 :]
    stored = np.frombuffer(binary, "<f4", 3 * accessor["count"], view["byteOffset"]).reshape(-1, 3)
    np.testing.assert_allclose(stored, to_linear(painted.colors), atol=1e-6)


@pytest.mark.parametrize("fmt", ["glb", "gltf"])
def test_trimesh_reads_gltf_colours(painted, fmt):
    loaded = trimesh.load(io.BytesIO(painted.export(fmt)), file_type=fmt, process=False)
    (geometry,) = loaded.geometry.values()
    read = geometry.visual.vertex_colors[:, :3].astype(int)
    expected = to_linear(painted.colors) * 255  # COLOR_0 is linear; trimesh scales it to bytes
    assert np.abs(read - expected).max() <= 1


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_trimesh_reads_ply_and_obj_colours(painted, fmt):
    loaded = trimesh.load(io.BytesIO(painted.export(fmt)), file_type=fmt, process=False)
    np.testing.assert_allclose(loaded.vertices, painted.vertices, atol=1e-6)
    read = loaded.visual.vertex_colors[:, :3].astype(int)
    assert np.abs(read - bytes_of(painted)).max() <= (0 if fmt == "ply" else 1)


def test_pymeshlab_reads_coff_colours(painted, tmp_path):
    pymeshlab = pytest.importorskip("pymeshlab")
    path = tmp_path / "painted.off"
    path.write_bytes(painted.export("off"))
    assert path.read_bytes().startswith(b"COFF\n")
    meshes = pymeshlab.MeshSet()
    meshes.load_new_mesh(str(path))
    read = meshes.current_mesh()
    assert read.has_vertex_color() and read.vertex_number() == len(painted.vertices)
    np.testing.assert_allclose(read.vertex_matrix(), painted.vertices, atol=1e-6)
    assert np.abs(np.rint(read.vertex_color_matrix()[:, :3] * 255) - bytes_of(painted)).max() <= 0


def test_stl_stays_geometry_only(painted):
    plain = sdf.Mesh(painted.vertices, painted.faces, painted.normals)
    assert painted.export("stl") == plain.export("stl")


def test_3mf_package_read_by_trimesh(painted):
    package = zipfile.ZipFile(io.BytesIO(painted.export("3mf")))
    assert {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"} <= set(package.namelist())
    pytest.importorskip("lxml")  # trimesh's 3MF reader parses with lxml
    loaded = trimesh.load(io.BytesIO(painted.export("3mf")), file_type="3mf", process=False)
    (geometry,) = loaded.geometry.values() if isinstance(loaded, trimesh.Scene) else (loaded,)
    assert loaded.units == "millimeter"
    assert len(geometry.faces) == len(painted.faces) and geometry.is_watertight
    assert geometry.volume == pytest.approx(painted.volume, rel=1e-6)


def test_3mf_colours_read_by_lib3mf(painted):
    lib3mf = pytest.importorskip("lib3mf")
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    reader = model.QueryReader("3mf")
    reader.ReadFromBuffer(bytearray(painted.export("3mf")))
    assert reader.GetWarningCount() == 0
    assert model.GetUnit() == lib3mf.ModelUnit.MilliMeter
    objects = model.GetMeshObjects()
    assert objects.MoveNext()
    obj = objects.GetCurrentMeshObject()
    assert (obj.GetVertexCount(), obj.GetTriangleCount()) == (len(painted.vertices), len(painted.faces))
    vertices = np.array([v.Coordinates[0:3] for v in obj.GetVertices()])
    np.testing.assert_allclose(vertices, painted.vertices, atol=1e-6)
    faces = np.array([t.Indices[0:3] for t in obj.GetTriangleIndices()])
    np.testing.assert_array_equal(faces, painted.faces)
    corner = np.zeros((len(painted.vertices), 3), int)
    for face, props in zip(faces, obj.GetAllTriangleProperties()):
        group = model.GetColorGroupByID(props.ResourceID)
        for vertex, pid in zip(face, props.PropertyIDs[0:3]):
            c = group.GetColor(pid)
            corner[vertex] = (c.Red, c.Green, c.Blue)
    np.testing.assert_array_equal(corner, bytes_of(painted))


def test_khronos_validator_accepts_coloured_gltf(painted, tmp_path):
    from test_export import _validator_or_skip

    command = _validator_or_skip()
    paths = []
    for fmt in ("glb", "gltf"):
        path = tmp_path / f"painted.{fmt}"
        path.write_bytes(painted.export(fmt))
        paths.append(str(path))
    done = subprocess.run(command + paths, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    reports = json.loads(done.stdout)
    assert len(reports) == 2
    for report in reports:
        assert report["numErrors"] == 0 and report["numWarnings"] == 0, report["messages"]


def test_mesh_rejects_colours_of_the_wrong_shape(painted):
    with pytest.raises(ValueError, match="colors must match vertices"):
        sdf.Mesh(painted.vertices, painted.faces, painted.normals, colors=np.zeros((3, 3)))


def test_the_command_line_writes_3mf_from_the_output_name(tmp_path):
    from sdf.__main__ import main

    scene = tmp_path / "pair.json"
    pair = {"type": "union", "children": [sphere(1, (-1, 0, 0), RED), sphere(1, (1, 0, 0))]}
    scene.write_text(json.dumps(pair))
    out = tmp_path / "pair.3mf"
    assert main(["mesh", str(scene), "-o", str(out), "--resolution", "16"]) == 0
    model = zipfile.ZipFile(out).read("3D/3dmodel.model").decode()
    assert '<m:color color="#FF0000"/>' in model and '<m:color color="#D9A441"/>' in model  # and the default


def test_redistance_meshes_its_child_without_colours(monkeypatch):
    meshing = importlib.import_module("sdf.mesh")  # the package (sdf.mesh is also the function)
    seen = []
    record = lambda node, points, **keys: seen.append(node) or colors(node, points, **keys)  # noqa: E731
    monkeypatch.setattr(meshing, "field_colors", record)
    node = sdf.load({"type": "redistance", "resolution": 26, "child": sphere(1.1, color=RED)})
    mesh = sdf.mesh(node, 16)
    assert seen == [node]  # the outer mesh only, not the child's mesh inside redistance
    np.testing.assert_allclose(mesh.colors, np.broadcast_to(rgb(RED), mesh.colors.shape))
