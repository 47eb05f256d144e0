"""The node catalogue: every node type with its keys, defaults, JSON schema and one example.

The schemas come from ``sdf.scene`` (the same models that validate scenes), so the catalogue
cannot drift from what the service accepts. The example of a type is the smallest request in
``openapi/examples/`` whose scene has that type at its root (and needs no explicit bounds), or else
the minimal one its model declares; ``used_in`` names every example file that uses the type.
Category, description and minimal example are class variables of the models too.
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

# Each model in sdf.scene declares its category, description and minimal example; these views
# are derived from them (categories in the order their first type appears).
MINIMAL = {node_type: model.minimal for node_type, model in MODELS.items()}
DESCRIPTIONS = {node_type: model.description for node_type, model in MODELS.items()}
CATEGORIES = {category: tuple(t for t, model in MODELS.items() if model.category == category)
              for category in dict.fromkeys(model.category for model in MODELS.values())}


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
    otherwise the minimal example its model declares."""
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
        nodes.append({"type": node_type, "category": model.category, "description": model.description,
                      "keys": _keys(model), "schema": defs.get(name, {}), "example": example_for(node_type, files),
                      "used_in": sorted(stem for stem, req in files.items() if node_type in types_in(req["scene"]))})
    return {"count": len(nodes), "nodes": nodes, "$defs": defs}
