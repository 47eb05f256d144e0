"""Every class of bad input is a problem+json 4xx that says what to do."""

from __future__ import annotations

import json

import pytest

from svc_helpers import make_client

SPHERE = {"type": "sphere", "radius": 1}
JSON = {"content-type": "application/json"}


def nest(depth: int) -> dict:
    node = SPHERE
    for _ in range(depth - 1):
        node = {"type": "offset", "distance": 0.0, "child": node}
    return node


def assert_problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"] and body["type"].startswith("/problems/")
    return body


def test_404_and_405_are_problems(client):
    assert_problem(client.get("/v1/nothing"), 404)
    body = assert_problem(client.get("/v1/mesh"), 405)
    assert "POST" in body["detail"]
    assert client.get("/v1/mesh").headers["allow"] == "POST"
    assert_problem(client.put("/healthz"), 405)


@pytest.mark.parametrize("payload, words", [
    (b"{", "not valid JSON"),
    (b"{'scene': 1}", "not valid JSON"),
    (b"", "empty"),
    (b"   ", "empty"),
    (b"\xff\xfe{}", "not valid JSON"),
    (b'{"resolution": ' + b"9" * 5000 + b"}", "not valid JSON"),
    (b"[" * 50_000 + b"]" * 50_000, "nested too deeply"),
    (b'{"a":' * 50_000 + b"1" + b"}" * 50_000, "nested too deeply"),
])
def test_malformed_json_is_400(client, payload, words):
    for path in ("/v1/mesh", "/v1/evaluate", "/v1/validate", "/v1/jobs"):
        body = assert_problem(client.post(path, content=payload, headers=JSON), 400)
        assert words.lower() in body["detail"].lower()


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_nan_and_infinity_are_422_with_their_pointer(client, literal):
    text = f'{{"scene": {{"type": "union", "children": [{{"type": "sphere", "radius": 1}}, ' \
           f'{{"type": "sphere", "radius": 1, "center": [0, {literal}, 0]}}]}}}}'
    body = assert_problem(client.post("/v1/mesh", content=text, headers=JSON), 422)
    assert body["errors"][0]["pointer"] == "/scene/children/1/center/1"
    assert "finite" in body["errors"][0]["message"]
    body = assert_problem(client.post("/v1/evaluate", content=f'{{"scene": {{"type": "sphere", "radius": 1}}, '
                                      f'"points": [[0, 0, {literal}]]}}', headers=JSON), 422)
    assert body["errors"][0]["pointer"] == "/points/0/2"


@pytest.mark.parametrize("payload", [b"[]", b"1", b'"scene"', b"null", b"true"])
def test_a_body_that_is_not_an_object_is_422(client, payload):
    body = assert_problem(client.post("/v1/mesh", content=payload, headers=JSON), 422)
    assert "JSON object" in body["detail"]


def test_wrong_content_type_is_415(client):
    assert_problem(client.post("/v1/mesh", content=b"scene=sphere",
                               headers={"content-type": "application/x-www-form-urlencoded"}), 415)
    r = client.post("/v1/validate", content=json.dumps({"scene": SPHERE}))  # no content type: lenient
    assert r.status_code == 200


def test_depth_and_node_limits_are_413_naming_the_limit():
    with make_client(max_depth=8, max_nodes=20) as c:
        body = assert_problem(c.post("/v1/validate", json={"scene": nest(9)}), 413)
        assert body["limit"] == "max_depth" and body["limit_value"] == 8 and body["setting"] == "SDF_MAX_DEPTH"
        assert c.post("/v1/validate", json={"scene": nest(8)}).json()["depth"] == 8
        many = {"type": "union", "children": [SPHERE] * 20}
        body = assert_problem(c.post("/v1/mesh", json={"scene": many}), 413)
        assert body["limit"] == "max_nodes" and body["limit_value"] == 20


def test_a_10000_deep_scene_is_a_clean_4xx(client):
    text = '{"type": "offset", "distance": 0, "child": ' * 10_000 + json.dumps(SPHERE) + "}" * 10_000
    r = client.post("/v1/validate", content='{"scene": ' + text + "}", headers=JSON)
    assert r.status_code in (400, 413)
    assert r.headers["content-type"] == "application/problem+json"
    text = '{"type": "offset", "distance": 0, "child": ' * 500 + json.dumps(SPHERE) + "}" * 500
    body = assert_problem(client.post("/v1/validate", content='{"scene": ' + text + "}", headers=JSON), 413)
    assert body["limit"] == "max_depth"


def test_body_size_is_checked_while_streaming():
    with make_client(max_body_bytes=4096) as c:
        big = json.dumps({"scene": SPHERE, "points": [[0.123456789, 0.1, 0.1]] * 400}).encode()
        body = assert_problem(c.post("/v1/evaluate", content=big, headers=JSON), 413)
        assert body["limit"] == "max_body_bytes" and body["limit_value"] == 4096

        def chunks():  # no Content-Length: the limit must trip while reading
            for _ in range(100):
                yield b" " * 1000

        body = assert_problem(c.post("/v1/evaluate", content=chunks(), headers=JSON), 413)
        assert body["setting"] == "SDF_MAX_BODY_BYTES"
        ok = c.post("/v1/evaluate", json={"scene": SPHERE, "points": [[0, 0, 0]]})
        assert ok.status_code == 200


def test_points_limit_and_bad_points():
    with make_client(max_points=10) as c:
        body = assert_problem(c.post("/v1/evaluate", json={"scene": SPHERE, "points": [[0, 0, 0]] * 11}), 413)
        assert body["limit"] == "max_points" and body["limit_value"] == 10
        for points, pointer in (([[0, 0]], "/points/0"), ([[0, 0, 0], [0, "x", 0]], "/points/1/1"),
                                ([[0, 0, 0], [0, 0, True]], "/points/1/2"), ([5], "/points/0"),
                                ([[0, 0, 10 ** 400]], "/points/0/2")):
            body = assert_problem(c.post("/v1/evaluate", json={"scene": SPHERE, "points": points}), 422)
            assert body["errors"][0]["pointer"] == pointer
        body = assert_problem(c.post("/v1/evaluate", json={"scene": SPHERE, "points": "all"}), 422)
        assert body["errors"][0]["pointer"] == "/points"


def test_job_ids_that_do_not_exist(client):
    assert_problem(client.get("/v1/jobs/" + "0" * 32), 404)
    assert_problem(client.get("/v1/jobs/not-a-job"), 404)
    assert_problem(client.get("/v1/jobs/../../etc/passwd"), 404)
    assert_problem(client.get("/v1/jobs/" + "0" * 32 + "/result"), 404)


def test_problem_types_are_described(client):
    for r in (client.post("/v1/mesh", json={"scene": {"type": "sphere", "radius": -1}}), client.get("/nope"),
              client.post("/v1/mesh", content=b"{", headers=JSON)):
        kind = r.json()["type"]
        described = client.get(kind)
        assert described.status_code == 200 and described.json()["description"], kind
    assert client.get("/problems/no-such-kind").status_code == 404
