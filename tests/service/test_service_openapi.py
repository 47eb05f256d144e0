"""The committed openapi/openapi.json is what the app generates; it documents every node type."""

from __future__ import annotations

import difflib
import json

from service import openapi
from service.app import create_app
from service.settings import Settings
from sdf.scene import MODELS


def generated() -> dict:
    return create_app(Settings(workers=1)).openapi()


def test_committed_spec_has_not_drifted():
    assert openapi.SPEC_PATH.is_file(), "run: python -m service --write-openapi"
    committed = openapi.SPEC_PATH.read_text()
    fresh = openapi.render(generated())
    if json.loads(committed) != json.loads(fresh):
        diff = "".join(list(difflib.unified_diff(committed.splitlines(True), fresh.splitlines(True),
                                                 "committed", "generated"))[:60])
        raise AssertionError("openapi/openapi.json is out of date with the app: run "
                             "`python -m service --write-openapi` and commit the result\n" + diff)


def test_spec_does_not_depend_on_settings():
    other = create_app(Settings(workers=3, max_resolution=17, api_key="x", cors_origins=["*"])).openapi()
    assert other == generated()


def test_spec_documents_every_node_type_and_error():
    spec = generated()
    schemas = spec["components"]["schemas"]
    mapping = schemas["SceneNode"]["discriminator"]["mapping"]
    assert sorted(mapping) == sorted(MODELS)
    for ref in mapping.values():
        assert ref.split("/")[-1] in schemas
    mesh = spec["paths"]["/v1/mesh"]["post"]
    assert mesh["operationId"] == "mesh"
    assert mesh["requestBody"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/MeshRequest"}
    assert schemas["MeshRequest"]["properties"]["scene"] == {"$ref": "#/components/schemas/SceneNode"}
    assert mesh["requestBody"]["content"]["application/json"]["examples"]
    assert {"200", "304", "413", "422", "503", "504"} <= set(mesh["responses"])
    assert "model/gltf-binary" in mesh["responses"]["200"]["content"]
    ids = {op["operationId"] for path in spec["paths"].values() for op in path.values()}
    assert ids == {"mesh", "render", "evaluate", "validate", "verify", "list_nodes", "create_job", "get_job",
                   "get_job_result", "delete_job",
                   "create_asset", "get_asset",
                   "healthz", "readyz", "metrics"}
    assert "HTTPValidationError" not in json.dumps(spec)
    verify = spec["paths"]["/v1/verify"]["post"]
    assert verify["operationId"] == "verify"
    assert verify["responses"]["200"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/VerifyResponse"}
    assert {"413", "422", "503", "504"} <= set(verify["responses"])
    assert schemas["VerifyRequest"]["properties"]["scene"] == {"$ref": "#/components/schemas/SceneNode"}
    assert "VerifyBoolean" in schemas


def test_examples_come_from_openapi_examples(tmp_path):
    (tmp_path / "ring.json").write_text(json.dumps({"summary": "A ring", "description": "a torus",
                                                    "scene": {"type": "torus", "major_radius": 1,
                                                              "minor_radius": 0.2}, "resolution": 64}))
    (tmp_path / "req.json").write_text(json.dumps({"scene": {"type": "sphere", "radius": 2}, "format": "stl"}))
    (tmp_path / "broken.json").write_text("{")
    (tmp_path / "list.json").write_text("[]")
    examples = openapi.load_examples(tmp_path)
    assert set(examples) == {"ring", "req"}
    assert examples["ring"] == {"summary": "A ring", "description": "a torus", "value": {
        "scene": {"type": "torus", "major_radius": 1, "minor_radius": 0.2}, "resolution": 64}}
    assert examples["req"]["value"]["format"] == "stl" and examples["req"]["summary"] == "req"


def test_every_committed_example_is_in_the_docs():
    spec = generated()
    stems = {p.stem for p in openapi.EXAMPLES_DIR.glob("*.json")}
    assert stems <= set(spec["components"]["examples"])
    refs = spec["paths"]["/v1/mesh"]["post"]["requestBody"]["content"]["application/json"]["examples"]
    assert all(ref["$ref"].split("/")[-1] in spec["components"]["examples"] for ref in refs.values())
