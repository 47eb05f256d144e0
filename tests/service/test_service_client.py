"""The served OpenAPI document works for clients: every example validates against its request
schema (and the server agrees with the schema on the edges), and a client generated from
``/openapi.json`` by openapi-python-client downloads a mesh and a PNG as bytes, parses problems,
and needs no API key when the server sets none.

openapi-python-client lives in its own venv, cached under ``tests/.cache`` (or ``$SDF_TEST_CACHE``)
and keyed by its version, so only the first run pays for the install (about 10 s); the rest of the
generated-client test takes a few seconds.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import textwrap
import venv
from pathlib import Path

import httpx
import jsonschema
import pytest
import referencing
import referencing.jsonschema
import trimesh
from svc_helpers import ROOT

OPC_VERSION = "0.29.1"
# What the generated package needs to run (httpx and attrs come with the generator itself).
CLIENT_DEPS = ("python-dateutil",)
CACHE = Path(os.environ.get("SDF_TEST_CACHE") or ROOT / "tests" / ".cache")
EXAMPLES = sorted((ROOT / "openapi" / "examples").glob("*.json"))
SPHERE = {"type": "sphere", "radius": 1}


@pytest.fixture(scope="module")
def served(server) -> dict:
    return httpx.get(server + "/openapi.json", timeout=30).json()


def validator(spec: dict, ref: str) -> jsonschema.Draft202012Validator:
    """A validator of ``ref`` (a JSON Pointer into ``spec``) that resolves the document's own $refs."""
    resource = referencing.Resource.from_contents(spec, default_specification=referencing.jsonschema.DRAFT202012)
    registry = referencing.Registry().with_resource("urn:openapi", resource)
    spec_refs = json.loads(json.dumps({"$ref": ref}).replace('"#/', '"urn:openapi#/'))
    return jsonschema.Draft202012Validator(spec_refs, registry=registry,
                                           format_checker=jsonschema.Draft202012Validator.FORMAT_CHECKER)


def request_schema(spec: dict, path: str) -> str:
    ref = spec["paths"][path]["post"]["requestBody"]["content"]["application/json"]["schema"]["$ref"]
    return ref


def _errors(check: jsonschema.Draft202012Validator, value) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path)) or '(root)'}: {e.message[:300]}"
            for e in check.iter_errors(value)]


# --- the schemas accept exactly what the server accepts ----------------------------------------


def test_there_are_examples():
    assert len(EXAMPLES) >= 25


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_validates_against_the_served_request_schema(served, path):
    data = {k: v for k, v in json.loads(path.read_text()).items() if k not in ("summary", "description")}
    for route in ("/v1/mesh", "/v1/jobs"):
        assert not _errors(validator(served, request_schema(served, route)), data), (route, path.name)
    problems = _errors(validator(served, request_schema(served, "/v1/validate")), {"scene": data["scene"]})
    assert not problems, problems


def test_every_example_in_the_document_validates(served):
    """The document's own request examples (mesh, jobs, validate, evaluate, verify, render)."""
    checked = 0
    for path, operations in served["paths"].items():
        for operation in operations.values():
            content = operation.get("requestBody", {}).get("content", {}).get("application/json")
            if not content or "$ref" not in content["schema"]:
                continue
            check = validator(served, content["schema"]["$ref"])
            for name, example in content.get("examples", {}).items():
                if "$ref" in example:
                    example = served["components"]["examples"][example["$ref"].rsplit("/", 1)[1]]
                assert not _errors(check, example["value"]), (path, name)
                checked += 1
    assert checked >= 3 * len(EXAMPLES)


# (body, accepted): the served schema and the server (200, or a 4xx) agree on each
_EDGES = [
    ({"scene": {"type": "sphere", "radius": 1, "color": "#a0B0c0"}}, True),
    ({"scene": {"type": "sphere", "radius": 1, "color": [1, 0.5, 0]}}, True),
    ({"scene": {"type": "sphere", "radius": 1, "color": "#abc"}}, False),
    ({"scene": {"type": "sphere", "radius": 1, "color": "red"}}, False),
    ({"scene": {"type": "sphere", "radius": 1, "color": [1, 0.5, 2]}}, False),
    ({"scene": {"type": "transform", "scale": 2, "child": SPHERE}}, True),
    ({"scene": {"type": "transform", "scale": [1, 2, 3], "child": SPHERE}}, True),
    ({"scene": {"type": "transform", "scale": 0, "child": SPHERE}}, False),
    ({"scene": {"type": "transform", "scale": "2", "child": SPHERE}}, False),
    ({"scene": {"type": "transform", "scale": True, "child": SPHERE}}, False),
    ({"scene": {"type": "sphere", "radius": "1"}}, False),
    ({"scene": {"type": "repeat", "spacing": [1, 1, 1], "count": [2, 1, 1], "child": SPHERE}}, True),
]
_MESH_EDGES = [
    ({"scene": SPHERE, "resolution": 8}, True),
    ({"scene": SPHERE, "resolution": "8"}, False),
    ({"scene": SPHERE, "resolution": 8, "bounds": {"min": [-2, -2, -2], "max": [2, 2, 2]}}, True),
    ({"scene": SPHERE, "resolution": 8, "bounds": {"min": ["-2", -2, -2], "max": [2, 2, 2]}}, False),
    ({"scene": SPHERE, "resolution": 8, "decimate": "0.5"}, False),
    ({"scene": SPHERE, "resolution": 8, "smooth": True}, False),
    ({"scene": SPHERE, "resolution": 8, "format": "stl"}, True),
    ({"scene": SPHERE, "resolution": 8, "format": "STL"}, False),
]


def test_schema_and_server_agree_on_the_edges(served, server):
    scene_check = validator(served, request_schema(served, "/v1/validate"))
    mesh_check = validator(served, request_schema(served, "/v1/mesh"))
    with httpx.Client(base_url=server, timeout=60) as http:
        for cases, route, check in ((_EDGES, "/v1/validate", scene_check), (_MESH_EDGES, "/v1/mesh", mesh_check)):
            for body, ok in cases:
                status = http.post(route, json=body).status_code
                schema_ok = not _errors(check, body)
                assert (status == 200, schema_ok) == (ok, ok), (route, body, status, _errors(check, body))


# --- the document's shape for generators ------------------------------------------------------


def test_binary_answers_are_bytes_and_errors_are_problems(served):
    binary = {"type": "string", "format": "binary"}
    for path, method in (("/v1/mesh", "post"), ("/v1/jobs/{job_id}/result", "get"), ("/v1/render", "post")):
        content = served["paths"][path][method]["responses"]["200"]["content"]
        assert next(iter(content)) == "application/octet-stream", path  # what generators read as bytes
        assert all(media["schema"] == binary for media in content.values()), path
    assert "image/png" in served["paths"]["/v1/render"]["post"]["responses"]["200"]["content"]
    for path, operations in served["paths"].items():
        for method, operation in operations.items():
            for status, response in operation["responses"].items():
                if status[0] in "45" or status == "default":
                    schema = response["content"]["application/problem+json"]["schema"]
                    assert schema == {"$ref": "#/components/schemas/ProblemBody"}, (method, path, status)
            assert "default" in operation["responses"], (method, path)
            assert "security" not in operation, (method, path)  # inherits the optional key
    assert served["security"] == [{}, {"APIKeyHeader": []}]


def test_octet_stream_is_answered_when_asked_for(server):
    body = {"scene": SPHERE, "resolution": 10, "format": "stl"}
    with httpx.Client(base_url=server, timeout=60) as http:
        own = http.post("/v1/mesh", json=body)
        asked = http.post("/v1/mesh", json=body, headers={"Accept": "application/octet-stream"})
        both = http.post("/v1/mesh", json=body, headers={"Accept": "model/stl, application/octet-stream"})
    assert own.headers["content-type"] == both.headers["content-type"] == "model/stl"
    assert asked.headers["content-type"] == "application/octet-stream"
    assert asked.content == own.content and "accept" in asked.headers["vary"].lower()


# --- a generated client -----------------------------------------------------------------------


@contextlib.contextmanager
def _locked(path: Path):
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def generator_venv() -> Path:
    """The cached venv with openapi-python-client (created from PyPI on first use); skips when pip
    cannot install it (no index reachable)."""
    home = CACHE / f"openapi-python-client-{OPC_VERSION}"
    python = home / "bin" / "python"
    ready = home / ".installed"
    with _locked(CACHE / f"openapi-python-client-{OPC_VERSION}.lock"):
        if ready.is_file():
            return python
        venv.EnvBuilder(with_pip=True, clear=True).create(home)
        install = subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                                  f"openapi-python-client=={OPC_VERSION}", *CLIENT_DEPS],
                                 capture_output=True, text=True, timeout=600)
        if install.returncode != 0:
            pytest.skip(f"cannot install openapi-python-client=={OPC_VERSION} from the package index into "
                        f"{home}: {(install.stderr or install.stdout).strip()[-800:]}")
        ready.write_text(OPC_VERSION + "\n")
    return python


CLIENT_SCRIPT = textwrap.dedent('''
    import json, sys, time
    sys.path.insert(0, sys.argv[1])
    from sdf_client import Client
    from sdf_client.api.jobs import create_job, get_job, get_job_result
    from sdf_client.api.mesh import mesh
    from sdf_client.api.render import render
    from sdf_client.api.validate import validate
    from sdf_client.models import MeshRequest, Problem, RenderRequest, ValidateRequest
    from sdf_client.types import File

    out, report = sys.argv[3], {}
    client = Client(base_url=sys.argv[2], timeout=120, raise_on_unexpected_status=True)
    scene = {"type": "transform", "scale": 1.5, "child": {"type": "sphere", "radius": 0.8, "color": "#3a9d5d"}}
    for fmt in ("glb", "gltf", "stl", "obj", "ply", "off"):
        got = mesh.sync_detailed(client=client, body=MeshRequest.from_dict(
            {"scene": scene, "resolution": 16, "format": fmt}))
        assert isinstance(got.parsed, File), (fmt, got.status_code, got.content[:200])
        open(f"{out}/mesh.{fmt}", "wb").write(got.parsed.payload.read())
        report[fmt] = int(got.headers["x-mesh-triangles"])
    picture = render.sync(client=client, body=RenderRequest.from_dict(
        {"scene": scene, "resolution": 16, "width": 64, "height": 48, "color": "#d9a441"}))
    assert isinstance(picture, File), picture
    open(f"{out}/render.png", "wb").write(picture.payload.read())
    bad = validate.sync(client=client, body=ValidateRequest.from_dict(
        {"scene": {"type": "sphere", "radius": -1}}))
    assert isinstance(bad, Problem), bad
    report["problem"] = [bad.status, [e.pointer for e in bad.errors]]
    job = create_job.sync(client=client, body=MeshRequest.from_dict({"scene": scene, "resolution": 12,
                                                                     "format": "stl"}))
    for _ in range(600):
        status = get_job.sync(job.id, client=client)
        if status.status in ("done", "failed"):
            break
        time.sleep(0.05)
    report["job"] = status.status
    result = get_job_result.sync(job.id, client=client)
    assert isinstance(result, File), result
    open(f"{out}/job.stl", "wb").write(result.payload.read())
    missing = get_job_result.sync("0" * 32, client=client)
    report["missing_job"] = missing.status if isinstance(missing, Problem) else repr(missing)
    json.dump(report, open(f"{out}/report.json", "w"))
''')


@pytest.mark.timeout(900)
def test_a_generated_client_downloads_a_mesh_and_a_png(served, server, tmp_path):
    python = generator_venv()
    (tmp_path / "openapi.json").write_text(json.dumps(served))
    generate = subprocess.run([str(python), "-m", "openapi_python_client", "generate", "--path",
                               str(tmp_path / "openapi.json"), "--meta", "none",
                               "--output-path", str(tmp_path / "sdf_client")],
                              capture_output=True, text=True, timeout=300)
    log = generate.stdout + generate.stderr
    assert generate.returncode == 0, log
    # The one known gap: POST /v1/assets takes the mesh in its own media type, which the generator
    # cannot send (it sends only JSON, forms and application/octet-stream bodies).
    warnings = [w for w in log.split("WARNING")[1:] if "POST /v1/assets" not in w]
    assert not warnings, log
    out = tmp_path / "out"
    out.mkdir()
    run = subprocess.run([str(python), "-c", CLIENT_SCRIPT, str(tmp_path), server, str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads((out / "report.json").read_text())
    for fmt in ("glb", "gltf", "stl", "obj", "ply", "off"):
        loaded = trimesh.load(out / f"mesh.{fmt}", file_type=fmt, force="mesh", process=False)
        assert len(loaded.faces) == report[fmt] > 0, fmt
        assert abs(loaded.extents.max() - 2.4) < 0.2, (fmt, loaded.extents)  # scale 1.5 × diameter 1.6
    assert trimesh.load(out / "job.stl", force="mesh").is_watertight and report["job"] == "done"
    Image = pytest.importorskip("PIL.Image")
    with Image.open(out / "render.png") as picture:
        assert picture.format == "PNG" and picture.size == (64, 48)
    assert report["problem"] == [422, ["/scene/radius"]]
    assert report["missing_job"] == 404

