"""Builds the immutable node tree from validated scene models.

Derived values that every evaluation would otherwise recompute are fixed here once: rotation
matrices, unit plane normals, sampled skeleton curves, the superellipsoid's and the blend's field
scales, and the stretch that warps divide by.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from sdf import nodes as n
from sdf.errors import SceneError
from sdf.eval.bounds import bounds
from sdf.eval.curves import radius_slope, sample_skeleton
from sdf.eval.point import superellipsoid_gauge
from sdf.eval.slope import blend_scale, stretch
from sdf.scene.models import MODELS, FieldMap

if TYPE_CHECKING:
    from sdf.scene.models import Rotation

# Each model names the dataclass it builds (``node``). Most take the model's keys as they are
# (some then get a derived field by ``dataclasses.replace``); these are built by their own
# rule in ``build_node`` because their keys are converted first (a mesh: its resolved source).
_OWN_RULE = ("plane", "superellipsoid", "skeleton", "transform", "mesh")
_SIMPLE = {kind: model.node for kind, model in MODELS.items() if kind not in _OWN_RULE}
_UNIT_DIRECTIONS = 20_000


def _keys(model) -> dict:
    """The model's own keys, minus labels, with children already built."""
    out = {}
    for key in type(model).model_fields:
        if key in ("type", "name", "color"):
            continue
        value = getattr(model, key)
        if key == "children":
            value = tuple(build_node(c) for c in value)
        elif key == "child":
            value = build_node(value)
        elif isinstance(value, FieldMap):  # a graded parameter (SPEC §6.2)
            value = n.Graded(build_node(value.field), *value.from_, *value.to)
        elif isinstance(value, list):
            value = tuple(value)
        out[key] = value
    return out


def _fibonacci_directions(count: int) -> np.ndarray:
    i = np.arange(count) + 0.5
    z = 1 - 2 * i / count
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def superellipsoid_scale(radii, exponents) -> float:
    """min(radii) × the unit shape's in-radius (1 / max G over unit directions), with a margin."""
    gauge = superellipsoid_gauge(_fibonacci_directions(_UNIT_DIRECTIONS), *exponents)
    return 0.99 * min(radii) / float(gauge.max())


@dataclass(frozen=True)
class Sources:
    """Where ``mesh`` nodes may take their triangles from, and how many they may have.

    ``assets`` maps an asset id ("sha256:<hex>") to its (vertices, faces); ``allow_paths`` lets a
    mesh name a file (the library's default; the service sets False); ``max_triangles`` caps
    every mesh node. ``sdf.load`` and ``sdf.scene.validate`` resolve each mesh's source with it
    during validation, so a problem is reported at the pointer of the key at fault.
    """

    assets: Mapping[str, tuple] = field(default_factory=lambda: MappingProxyType({}))
    allow_paths: bool = True
    max_triangles: int = 2_000_000


def _mesh(model, sources: Sources | None) -> n.TriangleMesh:
    triangles = model._triangles
    if triangles is None:  # a model made without validation (model_construct): resolve it now
        resolved = type(model).model_validate(model.model_dump(exclude_none=True),
                                              context={"sources": sources or Sources()})
        triangles = resolved._triangles
    return n.TriangleMesh.of(*triangles)


def build_node(model, sources: Sources | None = None) -> n.Node:
    """The node for one validated model (recursively for its children). ``sources`` resolve a
    mesh model that was not validated (validation resolves every mesh's source). The model's
    ``color`` is kept on the node (SPEC §6.3)."""
    node = _build_node(model, sources)
    color = getattr(model, "color", None)
    return node if color is None else dataclasses.replace(node, color=tuple(map(float, color)))


def _build_node(model, sources: Sources | None) -> n.Node:
    """The node for one model, without its colour."""
    kind = model.type
    if kind == "mesh":
        return _mesh(model, sources)
    keys = _keys(model)
    node_class = type(model).node
    if kind == "plane":
        normal = np.asarray(keys["normal"], dtype=np.float64)
        return node_class(normal=tuple(unit(normal)), offset=keys["offset"])
    if kind == "superellipsoid":
        return node_class(**keys, scale=superellipsoid_scale(keys["radii"], keys["exponents"]))
    if kind == "skeleton":
        line, radii = sample_skeleton(keys["shape"], keys["points"], keys["radius"])
        return node_class(**keys, polyline=line, radii=radii, radius_slope=radius_slope(line, radii))
    if kind == "transform":
        rotation = rotation_matrix(keys.pop("rotate"))
        return node_class(**keys, rotation=tuple(map(tuple, rotation.tolist())))
    node = _SIMPLE[kind](**keys)
    if kind == "blend":
        return dataclasses.replace(node, scale=blend_scale(node))
    if kind in ("twist", "bend", "taper"):
        return dataclasses.replace(node, lipschitz=stretch(node))
    if kind == "repeat":
        return dataclasses.replace(node, neighbours=repeat_neighbours(node))
    if kind == "redistance":
        if bounds(node.child) is None:
            raise SceneError.single([], "redistance needs a bounded child: its distance comes from "
                                    "the child's mesh over the child's own bounds", "unbounded")
        content = f"{model.child.model_dump_json()}|{node.resolution}".encode()
        return dataclasses.replace(node, key="sha256:" + hashlib.sha256(content).hexdigest())
    return node


def repeat_neighbours(node: n.Repeat) -> tuple[int, int, int]:
    """Copies on each side that may reach into a point's cell: the child's half-extent in cells.

    A point of cell i lies within half a spacing of copy i, so copy i + k can contain it only if
    the child reaches (|k| − 1/2) spacings from its own origin.
    """
    box = bounds(node.child)
    if box is None:
        return (0, 0, 0)  # an unbounded child: no finite neighbourhood covers it
    extent = np.maximum(np.abs(box[0]), np.abs(box[1]))
    reach = np.ceil(extent / np.asarray(node.spacing) - 0.5 - 1e-9).astype(int)
    if node.count is not None:
        reach = np.minimum(reach, np.asarray(node.count) - 1)
    return tuple(int(k) for k in np.maximum(reach, 0))


def unit(vector) -> np.ndarray:
    """The vector scaled to length 1, also when its squared length underflows (1e-200)."""
    v = np.asarray(vector, dtype=np.float64)
    v = v / np.abs(v).max()
    return v / np.linalg.norm(v)


def rotation_matrix(rotation: Rotation | None) -> np.ndarray:
    """3×3 matrix mapping child axes to world axes (Rodrigues for axis-angle; Rz·Ry·Rx for euler)."""
    if rotation is None:
        return np.eye(3)
    if rotation.euler is not None:
        rx, ry, rz = np.radians(rotation.euler)
        cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
        mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        return mz @ my @ mx
    axis = np.asarray(rotation.axis, dtype=np.float64)
    x, y, z = unit(axis)
    a = np.radians(rotation.angle)
    c, s, t = np.cos(a), np.sin(a), 1 - np.cos(a)
    return np.array([[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
                     [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
                     [t * x * z - s * y, t * y * z + s * x, t * z * z + c]])
