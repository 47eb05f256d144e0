"""The mesh node (SPEC 6.1): exact distances, winding-number signs, sound intervals for closed and
open meshes, analytic gradients, sparse = dense, volume and genus kept by a re-mesh, and every
bad source reported at its pointer with its kind."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sparse import assert_same_mesh
from trees import property_settings

import sdf
from sdf.eval.bounds import bounds
from sdf.eval.gradient import value_gradient
from sdf.eval.interval import interval
from sdf.eval.slope import lipschitz
from sdf.eval.triangles import accel
from sdf.io.export import export
from sdf.nodes import TriangleMesh
from sdf.scene import Sources, asset_ids

# --- brute-force references ---------------------------------------------------------------------


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 3) to each triangle (T, 3, 3) → (N, T), by Ericson's regions."""
    a, b, c = (tri[None, :, i] for i in range(3))
    p = p[:, None, :]
    ab, ac, ap = b - a, c - a, p - a

    def dot(u, v):
        return (u * v).sum(-1)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = p - b, p - c
    d3, d4, d5, d6 = dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        closest = a + ab * v[..., None] + ac * w[..., None]  # inside the face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    regions = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[..., None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[..., None]),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[..., None]),
    ]
    result = np.broadcast_to(closest, np.broadcast_shapes(closest.shape, p.shape)).copy()
    for mask, point in reversed(regions):
        result = np.where(mask[..., None], np.broadcast_to(point, result.shape), result)
    return np.sqrt(((p - result) ** 2).sum(-1))


def brute_distance(points, vertices, faces) -> np.ndarray:
    tri = vertices[faces]
    return np.concatenate([point_triangle_distance(points[i : i + 200], tri).min(axis=1)
                           for i in range(0, len(points), 200)])


def brute_winding(points, vertices, faces) -> np.ndarray:
    """Generalized winding number by van Oosterom and Strackee's solid angle of each triangle."""
    out = np.empty(len(points))
    for i in range(0, len(points), 200):
        q = points[i : i + 200, None, None, :]
        r = vertices[faces][None] - q  # (N, T, 3, 3)
        lengths = np.linalg.norm(r, axis=-1)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = lengths[..., 0], lengths[..., 1], lengths[..., 2]
        numerator = (a * np.cross(b, c)).sum(-1)
        denominator = (la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb)
        out[i : i + 200] = (2 * np.arctan2(numerator, denominator)).sum(-1) / (4 * math.pi)
    return out


# --- meshes ---------------------------------------------------------------------------------------


def icosphere(level=2, center=(0.0, 0.0, 0.0), radius=1.0):
    m = trimesh.creation.icosphere(subdivisions=level, radius=radius)
    return np.asarray(m.vertices) + center, np.asarray(m.faces, dtype=np.int64)


def with_hole(vertices, faces, z=0.7):
    """The sphere without the faces above z: an open bowl."""
    keep = vertices[faces].mean(axis=1)[:, 2] < z
    return vertices, faces[keep]


def overlapping():
    """Two closed spheres that overlap (self-intersecting as one mesh: w = 2 in the lens)."""
    (v1, f1), (v2, f2) = icosphere(2, (-0.4, 0, 0)), icosphere(2, (0.4, 0.1, 0.05))
    return np.concatenate([v1, v2]), np.concatenate([f1, f2 + len(v1)])


MESHES = {
    "closed": icosphere(2, (0.1, -0.2, 0.3)),
    "open": with_hole(*icosphere(2)),
    "overlapping": overlapping(),
    "nested": (lambda a, b: (np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1] + len(a[0])])))(
        icosphere(2), icosphere(1, radius=0.5)),
}


@pytest.fixture(scope="module", params=sorted(MESHES))
def mesh(request):
    vertices, faces = MESHES[request.param]
    return request.param, TriangleMesh.of(vertices, faces)


def samples(node: TriangleMesh, count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(node.lo) - 0.3, np.asarray(node.hi) + 0.3
    bulk = rng.uniform(lo, hi, (count, 3))
    v = node.vertices[node.faces]  # and points near the triangles
    weights = rng.dirichlet([1, 1, 1], count // 2)
    near = np.einsum("nk,nkj->nj", weights, v[rng.integers(0, len(v), count // 2)])
    near += rng.normal(scale=0.02, size=near.shape)
    return np.concatenate([bulk, near])


# --- the field ------------------------------------------------------------------------------------


def test_the_derived_facts(mesh):
    name, node = mesh
    assert node.closed == (name != "open")
    assert node.vertices.flags.writeable is False and node.faces.flags.writeable is False
    assert node.key == TriangleMesh.of(node.vertices, node.faces).key  # the triangles' own key
    assert lipschitz(node) == (1.0 if node.closed else math.inf)


def test_the_same_input_gives_the_cached_node_and_a_soup_welds_to_it():
    source = trimesh.creation.icosphere(subdivisions=2)
    first = TriangleMesh.of(source.vertices, source.faces)
    assert TriangleMesh.of(source.vertices.copy(), source.faces.tolist()) is first  # by content
    moved = TriangleMesh.of(source.vertices + 1e-9, source.faces)
    assert moved is not first and moved.key != first.key
    soup = source.vertices[source.faces].reshape(-1, 3)
    welded = TriangleMesh.of(soup, np.arange(len(soup)).reshape(-1, 3))
    assert welded is not first and welded.closed and welded.key == first.key
    assert np.array_equal(welded.vertices[welded.faces], first.vertices[first.faces])
    signed_zero = TriangleMesh.of([[0.0, 0, 0], [-0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 2, 3], [1, 3, 2]])
    assert len(signed_zero.vertices) == 3 and signed_zero.closed  # −0.0 is 0.0: one vertex, a flat pillow


def test_distances_are_exact(mesh):
    _, node = mesh
    p = samples(node, 1000)
    reference = brute_distance(p, node.vertices, node.faces)
    diagonal = np.linalg.norm(np.subtract(node.hi, node.lo))
    assert np.abs(np.abs(node(p)) - reference).max() <= 1e-9 * diagonal


def test_signs_follow_the_winding_number(mesh):
    _, node = mesh
    p = samples(node, 1000, seed=1)
    w = brute_winding(p, node.vertices, node.faces)
    clear = np.abs(w - 0.5) >= 0.05
    assert clear.sum() > 800
    assert np.array_equal(node(p)[clear] < 0, w[clear] > 0.5)


def test_the_overlap_and_the_nested_sphere_are_inside():
    for name, point in (("overlapping", [0.0, 0.05, 0.02]), ("nested", [0.0, 0.0, 0.2])):
        node = TriangleMesh.of(*MESHES[name])
        assert node(np.array([point]))[0] < 0, name


def test_the_crossing_faces_of_an_overlap_are_found():
    node = TriangleMesh.of(*MESHES["overlapping"])
    acc = accel(node)
    assert acc.sides and 0 < (~acc.face_ok).sum() < len(node.faces) / 4
    assert accel(TriangleMesh.of(*MESHES["closed"])).face_ok.all()


@pytest.mark.parametrize("seed", range(4))
def test_each_trusted_face_has_its_own_front_winding_number(seed):
    """The fronts are measured per piece of uncrossed faces: each trusted face's front must be
    the brute-force w just in front of its own centroid (and w + 1 just behind)."""
    rng = np.random.default_rng(seed)
    parts = [icosphere(int(rng.integers(1, 3)), rng.uniform(-0.4, 0.4, 3), rng.uniform(0.25, 0.6))
             for _ in range(int(rng.integers(2, 5)))]
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    node = TriangleMesh.of(np.concatenate([v for v, _ in parts]),
                           np.concatenate([f + o for (_, f), o in zip(parts, offsets)]))
    acc = accel(node)
    corners = node.vertices[node.faces]
    step = 1e-4 * acc.normals
    front = brute_winding(corners.mean(axis=1) + step, node.vertices, node.faces)
    back = brute_winding(corners.mean(axis=1) - step, node.vertices, node.faces)
    trusted = acc.face_ok
    assert trusted.sum() > len(node.faces) / 2
    assert np.array_equal(acc.front[trusted], np.rint(front[trusted]))
    assert np.allclose(back[trusted] - front[trusted], 1.0, atol=1e-6)


def test_the_same_point_gets_the_same_bits_in_any_batch(mesh):
    _, node = mesh
    p = samples(node, 3000, seed=2)
    whole = node(p)
    order = np.random.default_rng(3).permutation(len(p))
    assert np.array_equal(node(p[order]), whole[order])
    assert np.array_equal(np.concatenate([node(p[i : i + 7]) for i in range(0, 210, 7)]), whole[:210])


def test_one_scan_named_three_times_is_queried_once_per_points_array(monkeypatch):
    node = TriangleMesh.of(*MESHES["closed"])
    scene = sdf.nodes.Union(children=(sdf.nodes.Shell(child=node, thickness=0.05),
                                      sdf.nodes.Intersection(children=(node, sdf.nodes.Sphere(radius=0.5)))))
    p = samples(node, 4000, seed=5)
    queried = []
    original = type(accel(node)).query
    monkeypatch.setattr(type(accel(node)), "query", lambda self, q: queried.append(len(q)) or original(self, q))
    values = sdf.evaluate(scene, p)
    assert queried == [len(p)]
    moved = p + 0.01  # other points: asked again, and answered for their own points
    np.testing.assert_array_equal(sdf.evaluate(scene, moved), sdf.evaluate(scene, moved.copy()))
    assert len(queried) == 2  # the copy holds equal points: answered from memory
    moved[::2] += 0.02  # changed in place: asked again, and answered for the points it holds now
    changed = sdf.evaluate(scene, moved)
    assert len(queried) == 3
    np.testing.assert_array_equal(changed[:7], sdf.evaluate(scene, moved[:7]))  # a batch of its own
    assert len(queried) == 4
    center, half = p[:50], np.full((50, 3), 0.05)
    lo, hi = interval(scene, center, half)
    assert len(queried) == 5  # both nodes' bounds from one query at the centres
    lo[:] = np.nan  # the bounds handed out are copies: the memory stays good
    again = interval(scene, center.copy(), half.copy())
    assert len(queried) == 5 and not np.isnan(again[0]).any()
    reference = np.abs(node(p)) - 0.025  # the shell
    np.testing.assert_array_equal(values, np.minimum(reference, np.maximum(node(p), sdf.evaluate(
        sdf.nodes.Sphere(radius=0.5), p))))


def test_gradients_are_unit_and_match_differences(mesh):
    _, node = mesh
    p = samples(node, 400, seed=4)
    d = np.abs(node(p))
    p = p[d > 0.05]
    _, g = value_gradient(node, p)
    assert np.allclose(np.linalg.norm(g, axis=1), 1.0)
    h = 1e-6
    numeric = np.stack([(node(p + h * e) - node(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    smooth = np.linalg.norm(numeric, axis=1) > 0.99  # off the medial axis and the w = 1/2 sheet
    assert smooth.mean() > 0.9
    assert np.abs(g[smooth] - numeric[smooth]).max() < 1e-4


def test_bounds_hold_the_inside(mesh):
    _, node = mesh
    lo, hi = bounds(node)
    p = samples(node, 2000, seed=5)
    far = np.random.default_rng(6).uniform(lo - 2, hi + 2, (2000, 3))
    p = np.concatenate([p, far])
    inside = node(p) <= 0
    assert np.all((p[inside] >= lo) & (p[inside] <= hi))


# --- intervals ------------------------------------------------------------------------------------


@settings(property_settings(40), derandomize=True)
@given(name=st.sampled_from(sorted(MESHES)), center=st.tuples(*[st.floats(-1.6, 1.6)] * 3),
       half=st.tuples(*[st.floats(0.001, 0.8)] * 3), seed=st.integers(0, 2**16))
def test_intervals_hold_every_sampled_value(name, center, half, seed):
    node = _node(name)
    c, h = np.array([center]), np.array([half])
    lo, hi = interval(node, c, h)
    rng = np.random.default_rng(seed)
    p = c + h * rng.uniform(-1, 1, (300, 3))
    p = np.concatenate([p, c + h * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                                for sz in (-1, 1)])])
    values = node(p)
    assert lo[0] <= values.min() and values.max() <= hi[0], (lo, hi, values.min(), values.max())


_NODES: dict = {}


def _node(name: str) -> TriangleMesh:
    if name not in _NODES:
        _NODES[name] = TriangleMesh.of(*MESHES[name])
    return _NODES[name]


def test_an_open_mesh_proves_signs_away_from_its_hole():
    node = _node("open")
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0], [0.0, 0.0, 0.9]])  # inside, far, in the hole
    lo, hi = interval(node, centers, np.full((3, 3), 0.05))
    assert hi[0] < 0 and lo[1] > 0 and lo[2] < 0 < hi[2]


# --- meshing --------------------------------------------------------------------------------------


def test_sparse_equals_dense_on_a_mesh_with_holes():
    node = _node("open")
    for resolution in (24, 33):
        dense = sdf.mesh(node, resolution, method="dense")
        sparse = sdf.mesh(node, resolution, method="sparse")
        assert_same_mesh(dense, sparse)


def test_sparse_equals_dense_on_a_closed_mesh_in_a_scene():
    scene = {"type": "difference", "children": [{"type": "mesh", "vertices": MESHES["closed"][0].tolist(),
                                                 "faces": MESHES["closed"][1].tolist()},
                                                {"type": "sphere", "radius": 0.5, "center": [0.6, 0, 0.3]}]}
    node = sdf.load(scene)
    assert_same_mesh(sdf.mesh(node, 30, method="dense"), sdf.mesh(node, 30, method="sparse"))


def test_a_re_meshed_torus_keeps_its_volume_and_genus():
    source = sdf.mesh(sdf.load({"type": "torus", "major_radius": 1, "minor_radius": 0.35}), 96)
    node = TriangleMesh.of(source.vertices, source.faces)
    assert node.closed
    again = sdf.mesh(node, 128)
    assert again.genus == source.genus == 1 and again.is_closed()
    assert abs(again.volume - source.volume) <= 0.01 * source.volume


# --- the scene node ----------------------------------------------------------------------------

TET = {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
       "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]}
ASSET = "sha256:" + "ab" * 32


def problem(scene, **kw) -> dict:
    with pytest.raises(sdf.SceneError) as info:
        sdf.load(scene, **kw)
    assert len(info.value.errors) == 1, info.value.errors
    return info.value.errors[0]


def in_union(node: dict) -> dict:
    return {"type": "union", "children": [{"type": "sphere", "radius": 1}, node]}


def test_every_source_builds_the_same_triangles(tmp_path):
    reference = sdf.load(TET)
    v, f = np.array(TET["vertices"], float), np.array(TET["faces"])
    stl = export(sdf.Mesh(v, f, v), "stl")
    path = tmp_path / "tet.stl"
    path.write_bytes(stl)
    for scene, sources in (
            ({"type": "mesh", "asset": ASSET}, Sources(assets={ASSET: (v, f)})),
            ({"type": "mesh", "data": base64.b64encode(stl).decode(), "format": "stl"}, None),
            ({"type": "mesh", "path": str(path)}, None)):
        node = sdf.load(scene, sources=sources)
        assert node.key == reference.key and node.closed


@pytest.mark.parametrize("node, sources, pointer, kind", [
    ({"type": "mesh", "asset": ASSET}, None, "/children/1/asset", "unknown_asset"),
    ({"type": "mesh", "path": "/nonexistent/file.stl"}, Sources(allow_paths=False), "/children/1/path",
     "path_not_allowed"),
    ({"type": "mesh", "path": "/nonexistent/file.stl"}, None, "/children/1/path", "mesh_invalid"),
    ({"type": "mesh", "path": "/nonexistent/file.xyz"}, None, "/children/1/path", "mesh_invalid"),
    (TET, Sources(max_triangles=3), "/children/1/faces", "too_many_triangles"),
    ({**TET, "faces": [[0, 1, 2], [0, 1, 4]]}, None, "/children/1/faces", "mesh_invalid"),
    ({"type": "mesh", "data": "bm90IGEgbWVzaA==", "format": "ply"}, None, "/children/1/data", "mesh_invalid"),
    ({"type": "mesh", "data": "***", "format": "obj"}, None, "/children/1/data", "mesh_invalid"),
    ({"type": "mesh", "data": "", "format": "glb"}, None, "/children/1/data", "mesh_invalid"),
    ({"type": "mesh", "data": "AAAA", "format": "dxf"}, None, "/children/1/format", "literal_error"),
    ({"type": "mesh", "asset": "sha1:abc"}, None, "/children/1/asset", "string_pattern_mismatch"),
    ({"type": "mesh"}, None, "/children/1", "value_error"),
    ({**TET, "asset": ASSET}, Sources(assets={ASSET: (np.eye(3), np.array([[0, 1, 2]]))}), "/children/1",
     "value_error"),
    ({"type": "mesh", "vertices": TET["vertices"]}, None, "/children/1", "value_error"),
    ({"type": "mesh", "format": "stl"}, None, "/children/1", "value_error"),
    ({**TET, "vertices": [[0, 0, 0]] * 3 + [[0, 0, float("nan")]]}, None, "/children/1/vertices/3/2",
     "finite_number"),
])
def test_each_bad_source_is_reported_at_its_pointer(node, sources, pointer, kind):
    error = problem(in_union(node), sources=sources)
    assert (error["pointer"], error["kind"]) == (pointer, kind), error


def test_an_unknown_asset_says_to_upload_it_first():
    assert "POST /v1/assets" in problem({"type": "mesh", "asset": ASSET})["message"]


def test_a_mesh_under_a_field_map_is_reported_and_found():
    scene = {"type": "offset", "child": {"type": "sphere", "radius": 1},
             "distance": {"field": {"type": "mesh", "asset": ASSET}, "from": [0, 1], "to": [0, 0.1]}}
    assert asset_ids(scene) == {ASSET}
    assert problem(scene)["pointer"] == "/distance/field/asset"
    assert asset_ids([{"children": [{"type": "mesh", "asset": "a"}, {"type": "mesh"}]}, 3]) == {"a"}


def test_threads_asking_at_once_build_the_accelerations_once(monkeypatch):
    import threading

    import sdf.eval.triangles as triangles

    builds = []

    class Counted(triangles._Accel):
        def __init__(self, node):
            builds.append(node.key)
            super().__init__(node)

    monkeypatch.setattr(triangles, "_Accel", Counted)
    vertices, faces = icosphere(3)
    node = TriangleMesh.of(vertices * 1.5, faces)
    start = threading.Barrier(4)
    got = []

    def ask():
        start.wait()
        got.append(accel(node))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(builds) == 1 and all(a is got[0] for a in got)
