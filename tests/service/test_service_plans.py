"""Mesh plans remembered by the bytes of their bodies (service.plans): same bytes, same plan; a budget
that holds; bodies naming assets and large bodies never kept; the setting turns it off."""

from __future__ import annotations

import json

from svc_helpers import make_client

from service.plans import ENTRY_FACTOR, PlanMemo

TETRA = (b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
         b"3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")  # a closed, outward tetrahedron


def test_the_memo_keeps_recent_plans_under_its_budget():
    memo = PlanMemo(budget_bytes=10 * 100 * ENTRY_FACTOR, max_body=1000)
    bodies = [b"x" * 99 + bytes([i]) for i in range(25)]  # 100 bytes each: ten fit
    for i, body in enumerate(bodies):
        memo.put(body, i)
        memo.get(bodies[0])  # the first one stays the most recently used
    assert len(memo) == 10 and memo.held <= memo.budget
    assert memo.get(bodies[0]) == 0 and memo.get(bodies[-1]) == 24 and memo.get(bodies[5]) is None
    memo.put(b"y" * 1001, "too big")
    assert memo.get(b"y" * 1001) is None


def _stages(response) -> list[str]:
    return [part.split(";")[0].strip() for part in response.headers["server-timing"].split(",")]


def test_a_repeated_body_skips_parsing_unless_it_names_an_asset_or_the_memo_is_off():
    body = json.dumps({"scene": {"type": "sphere", "radius": 0.8642}, "resolution": 16}).encode()
    headers = {"content-type": "application/json"}
    with make_client() as client:
        first, again = (client.post("/v1/mesh", content=body, headers=headers) for _ in range(2))
        assert first.status_code == again.status_code == 200 and first.content == again.content
        assert _stages(first)[:2] == ["parse", "validate"] and _stages(again)[0] == "plan"
        assert first.headers["etag"] == again.headers["etag"]
        asset = client.post("/v1/assets", content=TETRA, headers={"content-type": "model/x-off"}).json()["id"]
        named = json.dumps({"scene": {"type": "mesh", "asset": asset}, "resolution": 16}).encode()
        for _ in range(2):  # an asset may expire: a body that names one is planned anew each time
            meshed = client.post("/v1/mesh", content=named, headers=headers)
            assert meshed.status_code == 200 and _stages(meshed)[:2] == ["parse", "validate"], meshed.text
        assert len(client.app.state.services.plans) == 1
    with make_client(plan_memo_bytes=0) as client:
        assert client.app.state.services.plans is None
        again = [client.post("/v1/mesh", content=body, headers=headers) for _ in range(2)][1]
        assert _stages(again)[:2] == ["parse", "validate"]
