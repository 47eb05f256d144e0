"""The JSON scene language: validation and loading into the immutable node tree.

``load(scene)`` validates a dict, JSON text or file and returns the immutable node tree. Every
problem is reported at once, with a JSON Pointer to the offending value. Depth and node count
are checked by an iterative walk *before* pydantic sees the data, so a 10,000-deep tree is a
clean error rather than a RecursionError. The models themselves are in ``sdf.scene.models``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from sdf import nodes as n
from sdf.errors import SceneError, pointer
from sdf.scene.build import Sources, build_node
from sdf.scene.models import (
    MAX_BEZIER_POINTS,
    MODELS,
    NODE_TYPES,
    SCENE_ADAPTER,
    NodeModel,
    Rotation,
    SceneNode,
)

MAX_NODES = 10_000
MAX_DEPTH = 128
MAX_ERRORS = 100  # problems listed in one SceneError; the rest are counted
MAP_KEYS = ("field", "from", "to")  # a graded parameter's keys (models.FieldMap), for pointers

__all__ = [
    "MAX_BEZIER_POINTS", "MAX_DEPTH", "MAX_ERRORS", "MAX_NODES", "MODELS", "NODE_TYPES", "NodeModel",
    "Rotation", "SceneNode", "Sources", "asset_ids", "check_size", "load", "validate",
]

def _read(scene) -> Any:
    """Raw JSON data from a dict (or any already-parsed value), JSON text or bytes, or a path."""
    if isinstance(scene, Path) or (isinstance(scene, str) and not scene.lstrip().startswith(("{", "["))):
        try:
            path = Path(scene)
            if path.exists() and not path.is_file():  # a folder, or a device such as /dev/zero
                raise OSError(0, "not a regular file")
            scene = path.read_text()
        except (OSError, ValueError) as exc:  # ValueError: a NUL byte or undecodable text
            reason = getattr(exc, "strerror", None) or str(exc)
            raise SceneError.single([], f"cannot read scene file {_short(str(scene))}: {reason}",
                                    "file_error") from None
    if not isinstance(scene, (str, bytes, bytearray)):
        return scene  # already parsed: validation says what is wrong with it
    try:
        return json.loads(scene)
    except RecursionError:
        raise SceneError.single([], "the JSON is nested too deeply to parse (scenes are limited to "
                                f"{MAX_DEPTH} levels by default, max_depth)", "too_deep") from None
    except json.JSONDecodeError as exc:
        raise SceneError.single([], f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}",
                                "json_invalid") from None
    except ValueError as exc:  # undecodable bytes, an integer with too many digits
        raise SceneError.single([], f"not valid JSON: {exc}", "json_invalid") from None


def _short(value: Any, limit: int = 80) -> str:
    """repr() cut to ``limit`` characters (and safe for integers too long to print)."""
    try:
        text = repr(value)
    except ValueError:
        text = f"<{type(value).__name__} too large to print>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_size(raw: Any, max_nodes: int = MAX_NODES, max_depth: int = MAX_DEPTH) -> tuple[int, int]:
    """Counts nodes and depth by an iterative walk; raises SceneError past either limit."""
    stack, count, deepest = [(raw, 1, ())], 0, 0
    while stack:
        obj, depth, path = stack.pop()
        if not isinstance(obj, dict):
            continue
        if depth > max_depth:
            raise SceneError.single(path, f"the scene is nested deeper than the limit of {max_depth} "
                                    "levels (max_depth)", "too_deep")
        count += 1
        deepest = max(deepest, depth)
        if count > max_nodes:
            raise SceneError.single([], f"the scene has more than the limit of {max_nodes} nodes "
                                    "(max_nodes)", "too_many_nodes")
        if isinstance(obj.get("child"), dict):
            stack.append((obj["child"], depth + 1, path + ("child",)))
        if isinstance(obj.get("children"), list):
            if count + len(stack) + len(obj["children"]) > max_nodes:  # every entry would be a node:
                # refuse a list of a million at once, before pydantic reports each entry of it
                raise SceneError.single([], f"the scene has more than the limit of {max_nodes} nodes "
                                        "(max_nodes)", "too_many_nodes")
            for i, c in enumerate(obj["children"]):
                stack.append((c, depth + 1, path + ("children", i)))
        for key, value in obj.items():  # the node of a graded parameter's map (SPEC §6.2)
            if key not in ("child", "children") and isinstance(value, dict) and isinstance(
                    value.get("field"), dict):
                stack.append((value["field"], depth + 1, path + (key, "field")))
    return count, deepest


def _data_path(raw: Any, loc: tuple) -> list:
    """The real keys and indices of a pydantic error location, without the tags pydantic inserts.

    A tag names the branch of a union: the node type of a dict at a node position, or the form
    (number or list) of a skeleton's radius. A string is a real key only where the data is a dict
    that holds it, or a node that lacks it (a missing key).
    """
    out, here, tagged = [], raw, False
    for part in loc:
        if isinstance(here, dict) and isinstance(part, str):
            node_type = here.get("type") if isinstance(here.get("type"), str) else None
            if not tagged and part == node_type and part in MODELS:
                tagged = True  # the discriminator's tag comes first, before any key of the node
                continue
            if part not in here and not (node_type in MODELS and part in MODELS[node_type].model_fields
                                         or node_type is None and part in MAP_KEYS):
                continue
        elif isinstance(part, str) and not isinstance(here, dict):
            continue  # a union tag applied to a number or a list
        tagged = False
        if isinstance(here, dict) and part in here:
            here = here[part]
        elif isinstance(here, list) and isinstance(part, int) and 0 <= part < len(here):
            here = here[part]
        else:
            here = None
        out.append(part)
    return out


def _message(error: dict) -> str:
    kind, msg = error["type"], error["msg"]
    if kind == "union_tag_invalid":
        return (f"unknown node type {_short(error['input'].get('type'))}; valid types are "
                + ", ".join(NODE_TYPES))
    if kind == "union_tag_not_found":
        return "a node needs a \"type\"; valid types are " + ", ".join(NODE_TYPES)
    if kind == "model_attributes_type":
        return f"a node must be a JSON object with a \"type\" (got {_short(error.get('input'))})"
    if kind == "extra_forbidden":
        return "unknown key; check its spelling against the node's keys in the catalogue"
    if kind == "missing":
        if error["loc"] and isinstance(error["loc"][-1], int):
            return f"too few values: item {error['loc'][-1]} is missing (vectors are [x, y, z])"
        return "this key is required"
    msg = msg.removeprefix("Value error, ")
    if "input" in error and not isinstance(error["input"], (dict, list)) and "got" not in msg:
        msg += f" (got {_short(error['input'])})"
    return msg


def validate(raw: Any, max_nodes: int = MAX_NODES, max_depth: int = MAX_DEPTH,
             sources: Sources | None = None) -> NodeModel:
    """Validates raw JSON data into the scene models; raises SceneError listing every problem.

    Each ``mesh`` node's source is resolved here, with ``sources`` (assets, whether paths may be
    read, the triangle limit; the defaults of :class:`Sources` without it)."""
    check_size(raw, max_nodes, max_depth)
    try:
        return SCENE_ADAPTER.validate_python(raw, context={"sources": sources or Sources()})
    except ValidationError as exc:
        errors = [{"pointer": pointer(_data_path(raw, e["loc"])), "message": _message(e), "kind": e["type"]}
                  for e in exc.errors(include_url=False)[:MAX_ERRORS]]
        if exc.error_count() > MAX_ERRORS:
            errors.append({"pointer": "", "message": f"... and {exc.error_count() - MAX_ERRORS} more "
                           "problems", "kind": "too_many_errors"})
        raise SceneError(errors) from None
    except RecursionError:
        raise SceneError.single([], "the scene is nested too deeply", "too_deep") from None


def asset_ids(raw: Any) -> set[str]:
    """The asset ids that the ``mesh`` nodes of raw JSON data name, by an iterative walk (into
    every list and every dict value, so nodes under a graded parameter's map are found too).

    >>> sorted(asset_ids({"type": "union", "children": [{"type": "mesh", "asset": "sha256:ab"},
    ...                   {"type": "shell", "thickness": {"field": {"type": "mesh", "asset": "x"}}}]}))
    ['sha256:ab', 'x']
    """
    found, stack = set(), [raw]
    while stack:
        obj = stack.pop()
        if isinstance(obj, dict):
            if obj.get("type") == "mesh" and isinstance(obj.get("asset"), str):
                found.add(obj["asset"])
            stack.extend(obj.values())
        elif isinstance(obj, list):
            stack.extend(obj)
    return found


def load(scene, max_nodes: int = MAX_NODES, max_depth: int = MAX_DEPTH,
         sources: Sources | None = None) -> n.Node:
    """Parses and validates a scene (dict, JSON text or path) into an immutable node tree.

    Every problem in the scene is reported at once, each with a JSON Pointer to the value at
    fault. Node count and depth are checked before validation, by an iterative walk.

    Parameters
    ----------
    scene : dict, str, bytes, pathlib.Path or Node
        The scene as parsed JSON data, as JSON text (a string that starts with ``{`` or ``[``),
        or as the path of a JSON file. A :class:`~sdf.nodes.Node` is returned unchanged.
    max_nodes : int, optional
        Most nodes the scene may have (default ``MAX_NODES``, 10,000).
    max_depth : int, optional
        Deepest nesting allowed, the root alone being 1 (default ``MAX_DEPTH``, 128).
    sources : Sources, optional
        Where ``mesh`` nodes may take their triangles from: uploaded assets, whether a file path
        may be read, the triangle limit (default ``Sources()``: no assets, paths allowed).

    Returns
    -------
    Node
        The root of the immutable node tree; call it on points (N, 3) for field values.

    Raises
    ------
    SceneError
        If the file cannot be read, the text is not JSON, the scene is over a limit, or any
        value is invalid. ``SceneError.errors`` lists every problem as
        ``{"pointer", "message", "kind"}``.

    Examples
    --------
    >>> load({"type": "sphere", "radius": 1})
    Sphere(radius=1.0, center=(0.0, 0.0, 0.0))
    >>> load('{"type": "box", "size": [2, 1, 1]}')
    Box(size=(2.0, 1.0, 1.0), center=(0.0, 0.0, 0.0), rounding=0.0)
    >>> scene = {"type": "union", "children": [{"type": "sphere", "radius": -1},
    ...                                        {"type": "sphere"}]}
    >>> try:
    ...     load(scene)
    ... except SceneError as exc:
    ...     for e in exc.errors:
    ...         print(e["pointer"], e["kind"])
    /children/0/radius greater_than
    /children/1/radius missing
    >>> load({"type": "sphere", "radius": 1}, max_depth=0)
    Traceback (most recent call last):
      ...
    sdf.errors.SceneError: invalid scene (1 problem):
      /: the scene is nested deeper than the limit of 0 levels (max_depth)
    """
    if isinstance(scene, n.Node):
        return scene
    model = validate(_read(scene), max_nodes, max_depth, sources)
    try:
        return build_node(model, sources)
    except RecursionError:  # only with a max_depth raised past what Python's stack allows
        raise SceneError.single([], "the scene is nested too deeply", "too_deep") from None
