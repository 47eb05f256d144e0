"""The OpenAPI document: FastAPI's, plus the request envelopes, every node type's schema, and the
request examples from ``openapi/examples/``. ``openapi/openapi.json`` is this, committed; a test
fails when it drifts (regenerate with ``python -m service --write-openapi``).

The document depends on the code and the examples only, never on settings.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import TypeAdapter

from sdf.scene import SceneNode
from service.catalogue import EXAMPLES_DIR, example_files
from service.deps import API_KEY_SCHEME
from service.models import (
    SCENE_MARK,
    EvaluateRequest,
    MeshRequest,
    RenderRequest,
    ValidateRequest,
    VerifyRequest,
)

log = logging.getLogger("service.openapi")
SPEC_PATH = Path(__file__).resolve().parent.parent / "openapi" / "openapi.json"
REF = "#/components/schemas/{model}"
DESCRIPTION = """Implicit modeling over HTTP: send a scene of signed distance fields, get a closed,
manifold mesh back (glb, gltf, obj, stl, ply, off, 3mf), sample the field, validate scenes, or run long
meshing as jobs. Errors are `application/problem+json` (RFC 9457); validation errors carry JSON
Pointers into the request. Limits are the server's `SDF_*` settings: past one, a 413 names it."""
DEFAULT_EXAMPLES = {
    "sphere": {"summary": "a sphere", "value": {"scene": {"type": "sphere", "radius": 1},
                                                "resolution": 64, "format": "glb"}},
    "csg": {"summary": "a rounded box minus a sphere, as STL", "value": {
        "scene": {"type": "difference", "smooth": 0.05, "children": [
            {"type": "box", "size": [2, 2, 2], "rounding": 0.2},
            {"type": "sphere", "radius": 1.25}]},
        "resolution": 96, "format": "stl"}},
}
EVALUATE_EXAMPLE = {"summary": "two points of a sphere", "value": {
    "scene": {"type": "sphere", "radius": 1}, "points": [[0, 0, 0], [2, 0, 0]], "gradient": True}}

VERIFY_EXAMPLE = {"summary": "a box cut by a sphere, intersected with a cylinder", "value": {
    "scene": {"type": "intersection", "children": [
        {"type": "difference", "children": [{"type": "box", "size": [2, 2, 2]}, {"type": "sphere", "radius": 1.25}]},
        {"type": "cylinder", "radius": 0.9, "height": 3}]}, "resolution": 64}}


def load_examples(directory: Path = EXAMPLES_DIR) -> dict:
    """OpenAPI examples from the requests in ``directory`` (summary and description kept apart)."""
    examples = {}
    for stem, data in example_files(directory).items():
        value = {k: v for k, v in data.items() if k not in ("summary", "description")}
        examples[stem] = {"summary": data.get("summary") or stem.replace("_", " "), "value": value}
        if data.get("description"):
            examples[stem]["description"] = data["description"]
    return examples or DEFAULT_EXAMPLES


SCENE_SCHEMA = {"$ref": "#/components/schemas/SceneNode"}


def _link_scenes(schema):
    """Replaces the envelopes' scene placeholders by a $ref to SceneNode."""
    if isinstance(schema, dict):
        for key, value in schema.items():
            if isinstance(value, dict) and value.get(SCENE_MARK):
                schema[key] = dict(SCENE_SCHEMA)
            else:
                _link_scenes(value)
    elif isinstance(schema, list):
        for value in schema:
            _link_scenes(value)
    return schema


def _components() -> dict:
    schemas = {}
    for model in (MeshRequest, RenderRequest, EvaluateRequest, ValidateRequest, VerifyRequest):
        schema = _link_scenes(model.model_json_schema(ref_template=REF))
        schemas.update(schema.pop("$defs", {}))
        schemas[model.__name__] = schema
    scene = TypeAdapter(SceneNode).json_schema(ref_template=REF)
    nodes = scene.pop("$defs", {})
    union = {"oneOf": scene["oneOf"], "discriminator": scene["discriminator"]}
    schemas.update(_refer_to_scene(nodes, union))
    schemas["SceneNode"] = {**union, "description": "a scene node: one of the node types, discriminated "
                            "by `type` (see /v1/nodes)"}
    return schemas


def _refer_to_scene(schema, union: dict):
    """Every inline copy of the node union (in child / children) becomes a $ref to SceneNode."""
    if isinstance(schema, dict):
        if {k: schema.get(k) for k in ("oneOf", "discriminator")} == union:
            rest = {k: v for k, v in schema.items() if k not in union}
            return {**rest, **SCENE_SCHEMA} if not rest else {**rest, "allOf": [dict(SCENE_SCHEMA)]}
        return {k: _refer_to_scene(v, union) for k, v in schema.items()}
    if isinstance(schema, list):
        return [_refer_to_scene(v, union) for v in schema]
    return schema


def _add_examples(spec: dict, examples: dict) -> None:
    """Request examples once under components/examples, referred to by /v1/mesh and /v1/jobs."""
    spec["components"]["examples"] = examples
    refs = {name: {"$ref": f"#/components/examples/{name}"} for name in examples}
    for path in ("/v1/mesh", "/v1/jobs"):
        spec["paths"][path]["post"]["requestBody"]["content"]["application/json"]["examples"] = refs
    spec["paths"]["/v1/validate"]["post"]["requestBody"]["content"]["application/json"]["examples"] = {
        name: {"summary": ex["summary"], "value": {"scene": ex["value"]["scene"]}} for name, ex in examples.items()}
    spec["paths"]["/v1/evaluate"]["post"]["requestBody"]["content"]["application/json"]["examples"] = {
        "sphere": EVALUATE_EXAMPLE}
    spec["paths"]["/v1/verify"]["post"]["requestBody"]["content"]["application/json"]["examples"] = {
        "csg": VERIFY_EXAMPLE}


def _problems_for_validation(spec: dict) -> None:
    """FastAPI documents its own 422 shape; this service answers 422 as a problem (service.problems)."""
    from service.deps import ERRORS

    for operations in spec["paths"].values():
        for operation in operations.values():
            response = operation.get("responses", {}).get("422")
            if response and "HTTPValidationError" in json.dumps(response):
                operation["responses"]["422"] = ERRORS[422]
    for name in ("HTTPValidationError", "ValidationError"):
        spec["components"]["schemas"].pop(name, None)


def _problems_on_every_error(spec: dict) -> None:
    """Every 4xx/5xx an operation declares has its problem body, and ``default`` (any other status) is a
    problem too, so that a generated client parses every error it meets."""
    from service.deps import DEFAULT_ERROR, problem

    for operations in spec["paths"].values():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            for status, response in responses.items():
                if status[:1] in "45" and "$ref" not in response and not response.get("content"):
                    responses[status] = {**response, **problem(response.get("description") or status)}
            responses.setdefault("default", DEFAULT_ERROR)


def _optional_key(spec: dict) -> None:
    """The API key as an optional scheme: the server checks it only when ``SDF_API_KEY`` is set. The
    document's ``security`` says "none, or the key" (``[{}, {key}]``) and the operations inherit it;
    an operation-level requirement would make generators demand the key on every call."""
    schemes = spec.setdefault("components", {}).setdefault("securitySchemes", {})
    schemes.update(API_KEY_SCHEME)
    spec["security"] = [{}, *({name: []} for name in schemes)]
    for operations in spec["paths"].values():
        for operation in operations.values():
            if all(set(req) <= set(schemes) for req in operation.get("security", [{"": []}])):
                operation.pop("security", None)


def build(app: FastAPI) -> dict:
    """The full document for ``app``."""
    spec = get_openapi(title=app.title, version=app.version, description=DESCRIPTION, routes=app.routes,
                       tags=app.openapi_tags)
    spec.setdefault("components", {}).setdefault("schemas", {}).update(_components())
    _problems_for_validation(spec)
    _problems_on_every_error(spec)
    _optional_key(spec)
    spec["components"]["schemas"] = dict(sorted(spec["components"]["schemas"].items()))
    _add_examples(spec, load_examples())
    return spec


def install(app: FastAPI) -> None:
    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = build(app)
        return app.openapi_schema

    app.openapi = openapi


def render(spec: dict) -> str:
    return json.dumps(spec, indent=2, ensure_ascii=False) + "\n"


def write(app: FastAPI, path: Path = SPEC_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(app.openapi()))
    return path
