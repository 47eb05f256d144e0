"""Checked mesh plans remembered by the exact bytes of the body that asked for them.

A client that sends the same body again (the playground after an undo, a page reloading its meshes, a
client re-downloading a result) would otherwise pay for parsing, validating and building the same
scene before its cache hit: about half of a cache hit's time on this stack. A plan depends only on
the body and the server's settings, which stay as they are for the life of the app, so the same bytes
always plan the same; a body that names uploaded assets is not remembered (an asset may expire).

Small bodies only (``max_body``), least recently used out first, under a byte budget that counts each
entry as ``ENTRY_FACTOR`` times its body (the built scene behind it is bigger than its JSON).
"""

from __future__ import annotations

from collections import OrderedDict

ENTRY_FACTOR = 64  # bytes held per byte of body: the body, its built tree and the plan, generously


class PlanMemo:
    """``get(body)`` → the plan made for these bytes before, or None; ``put(body, plan)``."""

    def __init__(self, budget_bytes: int, max_body: int = 16 * 1024):
        self.budget, self.max_body = budget_bytes, max_body
        self._plans: OrderedDict[bytes, object] = OrderedDict()
        self.held = 0

    def get(self, body: bytes):
        plan = self._plans.get(body)
        if plan is not None:
            self._plans.move_to_end(body)
        return plan

    def put(self, body: bytes, plan) -> None:
        cost = len(body) * ENTRY_FACTOR
        if len(body) > self.max_body or cost > self.budget or body in self._plans:
            return
        self._plans[body] = plan
        self.held += cost
        while self.held > self.budget:
            old, _ = self._plans.popitem(last=False)
            self.held -= len(old) * ENTRY_FACTOR

    def __len__(self) -> int:
        return len(self._plans)
