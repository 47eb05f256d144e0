"""The node catalogue: every node type with its keys, defaults, JSON schema and one example.

The schemas come from ``sdf.scene`` (the same models that validate scenes), so the catalogue
cannot drift from what the service accepts. The example of a type is the smallest request in
``openapi/examples/`` whose scene has that type at its root (and needs no explicit bounds), or else
the minimal one written here; ``used_in`` names every example file that uses the type.
"""

from __future__ import annotations

import json
import logging
from functools import lru_cache
from pathlib import Path

from pydantic import TypeAdapter
from pydantic_core import PydanticUndefined, to_jsonable_python

from sdf.scene import MODELS, SceneNode

log = logging.getLogger("service.catalogue")
EXAMPLES_DIR = Path(__file__).resolve().parent.parent / "openapi" / "examples"

_SPHERE = {"type": "sphere", "radius": 1}
_BOX = {"type": "box", "size": [1.5, 1.5, 1.5]}
_BOUNDED = {"type": "sphere", "radius": 1.5}
MINIMAL = {
    "sphere": _SPHERE,
    "ellipsoid": {"type": "ellipsoid", "radii": [1.5, 1, 0.5]},
    "box": {"type": "box", "size": [2, 1, 0.5], "rounding": 0.1},
    "cylinder": {"type": "cylinder", "radius": 0.5, "height": 2},
    "cone": {"type": "cone", "radius": 0.7, "height": 1.5},
    "capsule": {"type": "capsule", "a": [-1, 0, 0], "b": [1, 0, 0], "radius": 0.4},
    "torus": {"type": "torus", "major_radius": 1, "minor_radius": 0.3},
    "plane": {"type": "intersection", "children": [{"type": "plane", "normal": [0, 0, 1], "offset": 0.2},
                                                   _SPHERE]},
    "superellipsoid": {"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [0.3, 0.3]},
    "gyroid": {"type": "intersection", "children": [{"type": "gyroid", "period": 1, "thickness": 0.1},
                                                    _BOUNDED]},
    "schwarz_p": {"type": "intersection", "children": [{"type": "schwarz_p", "period": 1}, _BOUNDED]},
    "diamond": {"type": "intersection", "children": [{"type": "diamond", "period": 1, "thickness": 0.1},
                                                     _BOUNDED]},
    "skeleton": {"type": "skeleton", "shape": "catmull_rom", "points": [[-1, 0, 0], [0, 0.5, 0], [1, 0, 0]],
                 "radius": [0.2, 0.35, 0.2]},
    "blend": {"type": "blend", "children": [
        {"type": "skeleton", "shape": "point", "points": [[-0.5, 0, 0]], "radius": 0.5},
        {"type": "skeleton", "shape": "point", "points": [[0.5, 0, 0]], "radius": 0.5}]},
    "union": {"type": "union", "smooth": 0.2, "children": [_SPHERE, {**_BOX, "center": [1, 0, 0]}]},
    "intersection": {"type": "intersection", "children": [_SPHERE, _BOX]},
    "difference": {"type": "difference", "children": [_BOX, _SPHERE]},
    "complement": {"type": "intersection", "children": [{"type": "complement", "child": _SPHERE},
                                                        {"type": "box", "size": [3, 3, 3]}]},
    "morph": {"type": "morph", "t": 0.5, "children": [_SPHERE, _BOX]},
    "shell": {"type": "shell", "thickness": 0.1, "child": _SPHERE},
    "offset": {"type": "offset", "distance": 0.2, "child": _BOX},
    "transform": {"type": "transform", "translate": [0, 0, 1], "rotate": {"axis": [0, 0, 1], "angle": 45},
                  "scale": [1, 2, 1], "child": _BOX},
    "twist": {"type": "twist", "rate": 45, "child": {"type": "box", "size": [1, 1, 3]}},
    "bend": {"type": "bend", "rate": 20, "child": {"type": "box", "size": [3, 0.5, 0.5]}},
    "taper": {"type": "taper", "rate": 0.2, "child": {"type": "cylinder", "radius": 0.5, "height": 2}},
    "mirror": {"type": "mirror", "axes": ["x"], "child": {"type": "sphere", "radius": 0.5,
                                                          "center": [1, 0, 0]}},
    "repeat": {"type": "repeat", "spacing": [1, 1, 1], "count": [3, 1, 1],
               "child": {"type": "sphere", "radius": 0.4}},
}
CATEGORIES = {
    "primitive": ("sphere", "ellipsoid", "box", "cylinder", "cone", "capsule", "torus", "plane",
                  "superellipsoid"),
    "lattice": ("gyroid", "schwarz_p", "diamond"),
    "skeletal": ("skeleton", "blend"),
    "boolean": ("union", "intersection", "difference", "complement", "morph"),
    "modifier": ("shell", "offset"),
    "transform": ("transform", "twist", "bend", "taper", "mirror", "repeat"),
}
DESCRIPTIONS = {
    "sphere": "exact sphere", "ellipsoid": "ellipsoid (a bounded-slope approximation of distance)",
    "box": "box with full edge lengths `size`, optionally rounded", "cylinder": "capped cylinder along z",
    "cone": "capped cone along z, base at z = center − height/2", "capsule": "segment a–b swept by a sphere",
    "torus": "torus in the xy-plane", "plane": "half-space dot(n̂, p) < offset (unbounded)",
    "superellipsoid": "Barr superellipsoid; e1 north-south, e2 east-west",
    "gyroid": "triply periodic gyroid network or sheet (unbounded)",
    "schwarz_p": "triply periodic Schwarz P network or sheet (unbounded)",
    "diamond": "triply periodic diamond network or sheet (unbounded)",
    "skeleton": "surface at distance `radius` from a point, segment or curve; a blob inside a blend",
    "blend": "BlobTree sum of the children's potentials; the surface is F = iso",
    "union": "union of the children (smooth > 0 blends them)",
    "intersection": "intersection of the children", "difference": "the first child minus all the rest",
    "complement": "inside and outside swapped (unbounded)", "morph": "(1 − t)·f_a + t·f_b",
    "shell": "hollow wall of `thickness` centred on the surface", "offset": "grow (+) or shrink (−)",
    "transform": "translate, rotate (axis-angle or euler, degrees) and scale the child",
    "twist": "twist about z, degrees per unit length", "bend": "bend in the xz-plane along x",
    "taper": "scale change per unit length along z", "mirror": "reflect the positive side onto the negative",
    "repeat": "copies spaced by `spacing`, `count` per axis (infinite without it)",
}


def example_files(directory: Path = EXAMPLES_DIR) -> dict[str, dict]:
    """The requests in ``directory`` (``{"summary", "description", "scene", ...}``), by file stem."""
    out = {}
    for path in sorted(directory.glob("*.json")) if directory.is_dir() else []:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            log.warning("ignoring example %s: %s", path, exc)
            continue
        if isinstance(data, dict) and isinstance(data.get("scene"), dict):
            out[path.stem] = data
    return out


def types_in(scene: dict) -> set[str]:
    """Every node type used in a scene (an iterative walk)."""
    found, stack = set(), [scene]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            found.add(node.get("type"))
            stack.extend(node.get("children", []) if isinstance(node.get("children"), list) else [])
            stack.append(node.get("child"))
    return found - {None}


def example_for(node_type: str, files: dict[str, dict]) -> dict | None:
    """The smallest example file whose root is ``node_type`` and that needs no explicit bounds;
    otherwise the minimal example written here."""
    matches = [(len(json.dumps(req["scene"])), stem) for stem, req in files.items()
               if req["scene"].get("type") == node_type and "bounds" not in req]
    return files[min(matches)[1]]["scene"] if matches else MINIMAL.get(node_type)


def _keys(model) -> list[dict]:
    out = []
    for name, field in model.model_fields.items():
        if name == "type":
            continue
        default = None if field.is_required() else field.get_default(call_default_factory=True)
        out.append({"name": name, "required": field.is_required(),
                    "default": None if default is PydanticUndefined else to_jsonable_python(default),
                    "description": field.description})
    return out


def _category(node_type: str) -> str:
    return next((name for name, types in CATEGORIES.items() if node_type in types), "other")


@lru_cache(maxsize=1)
def catalogue() -> dict:
    """The /v1/nodes document (built once: it depends only on the library)."""
    schema = TypeAdapter(SceneNode).json_schema(ref_template="#/$defs/{model}")
    defs = schema.get("$defs", {})
    mapping = schema.get("discriminator", {}).get("mapping", {})
    files = example_files()
    nodes = []
    for node_type, model in MODELS.items():
        name = mapping.get(node_type, f"#/$defs/{model.__name__}").rsplit("/", 1)[-1]
        nodes.append({"type": node_type, "category": _category(node_type),
                      "description": DESCRIPTIONS.get(node_type) or (model.__doc__ or "").strip(),
                      "keys": _keys(model), "schema": defs.get(name, {}), "example": example_for(node_type, files),
                      "used_in": sorted(stem for stem, req in files.items() if node_type in types_in(req["scene"]))})
    return {"count": len(nodes), "nodes": nodes, "$defs": defs}
