"""Who is calling: the client a request's work is shared out to, and throttling of wrong keys.

A client is its API key when the server sets ``SDF_API_KEY`` (several keys, comma-separated, are
several clients, named ``key-1``, ``key-2``… so that no key reaches a log or a metric), else its
address. Behind a proxy listed in ``SDF_TRUSTED_PROXIES`` (addresses or networks) the address is
the forwarded one: the right-most ``X-Forwarded-For`` entry that is not itself a trusted proxy
(entries further left are the client's own word), or ``X-Real-IP``. Forwarding headers from any
other peer are ignored.

``require_api_key`` (service.deps) records the caller in ``CALLER`` for the rest of the request, so
``service.work.run`` knows whose share the work uses and which connection to watch for a
disconnect, without each route passing them on.
"""

from __future__ import annotations

import contextvars
import hashlib
import ipaddress
import math
import secrets
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass

from starlette.requests import Request

from service.problems import Problem

CALLER: contextvars.ContextVar[Caller | None] = contextvars.ContextVar("sdf_caller", default=None)
WINDOW_S = 60.0  # wrong keys are counted per address over this window
TRACKED = 10_000  # addresses remembered by the throttle (the oldest are forgotten first)


@dataclass(frozen=True)
class Caller:
    client: str  # "key-N" or the address
    request: Request


def networks(entries: list[str]) -> list[ipaddress.IPv4Network | ipaddress.IPv6Network]:
    """``SDF_TRUSTED_PROXIES`` entries as networks (a bare address is a network of one)."""
    return [ipaddress.ip_network(e.strip(), strict=False) for e in entries if e.strip()]


def _trusted(address: str, trusted: list) -> bool:
    try:
        ip = ipaddress.ip_address(address.strip())
    except ValueError:
        return False
    return any(ip in net for net in trusted if ip.version == net.version)


def address_of(request: Request, trusted: list) -> str:
    """The client's address: the peer, or what a trusted proxy says the peer was.

    >>> from starlette.requests import Request
    >>> def req(peer, **headers):
    ...     return Request({"type": "http", "client": (peer, 1), "headers": [
    ...         (k.replace("_", "-").encode(), v.encode()) for k, v in headers.items()]})
    >>> proxies = networks(["10.0.0.0/8"])
    >>> address_of(req("10.0.0.5", x_forwarded_for="6.6.6.6, 1.2.3.4, 10.0.0.9"), proxies)
    '1.2.3.4'
    >>> address_of(req("10.0.0.5", x_real_ip="1.2.3.4"), proxies)
    '1.2.3.4'
    >>> address_of(req("5.5.5.5", x_forwarded_for="1.2.3.4"), proxies)
    '5.5.5.5'
    """
    peer = request.client.host if request.client else "unknown"
    if not trusted or not _trusted(peer, trusted):
        return peer
    forwarded = request.headers.get("x-forwarded-for")
    if forwarded:
        hops = [h.strip() for h in forwarded.split(",") if h.strip()]
        for hop in reversed(hops):
            if not _trusted(hop, trusted):
                return hop
        return hops[0] if hops else peer
    real = request.headers.get("x-real-ip", "").strip()
    return real or peer


class Throttle:
    """Failures per address over the last ``WINDOW_S`` seconds; past ``limit`` the address waits.

    >>> t = Throttle(2)
    >>> t.fail("a"); t.fail("a"); t.retry_after("a") > 0, t.retry_after("b")
    (True, 0)
    """

    def __init__(self, limit: int, window_s: float = WINDOW_S):
        self.limit, self.window_s = limit, window_s
        self._seen: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def _recent(self, address: str, now: float) -> deque[float] | None:
        times = self._seen.get(address)
        if times is None:
            return None
        while times and times[0] <= now - self.window_s:
            times.popleft()
        if not times:
            del self._seen[address]
            return None
        return times

    def retry_after(self, address: str) -> int:
        """Seconds until ``address`` may try a key again (0: now)."""
        if self.limit <= 0:
            return 0
        now = time.monotonic()
        with self._lock:
            times = self._recent(address, now)
            if times is None or len(times) < self.limit:
                return 0
            return max(1, math.ceil(times[-self.limit] + self.window_s - now))

    def fail(self, address: str) -> None:
        if self.limit <= 0:
            return
        now = time.monotonic()
        with self._lock:
            times = self._recent(address, now)
            if times is None:
                times = self._seen[address] = deque(maxlen=self.limit)
            times.append(now)
            self._seen.move_to_end(address)
            while len(self._seen) > TRACKED:
                self._seen.popitem(last=False)


class Gate:
    """The API keys, the trusted proxies and the wrong-key throttle of one app (``gate(request)``)."""

    def __init__(self, settings):
        keys = settings.api_key.split(",") if settings.api_key else []
        self._digests = [hashlib.sha256(k.strip().encode()).digest() for k in keys if k.strip()]
        self.trusted = networks(settings.trusted_proxies)
        self.throttle = Throttle(settings.auth_failures)

    def _key_index(self, key: str) -> int | None:
        """Which key this is (1-based), compared in constant time against every key."""
        digest = hashlib.sha256(key.encode()).digest()
        found = 0
        for i, expected in enumerate(self._digests, 1):
            if secrets.compare_digest(digest, expected):
                found = i
        return found or None

    def admit(self, request: Request, key: str | None) -> Caller:
        """The caller of ``request``, recorded in ``CALLER``; 401 for a missing or wrong key, 429 for
        an address that sent ``SDF_AUTH_FAILURES`` wrong keys within a minute."""
        address = address_of(request, self.trusted)
        client = address
        if self._digests:
            wait = self.throttle.retry_after(address)
            if wait:
                raise Problem(429, f"too many wrong API keys from this address; retry in {wait} s",
                              "too-many-attempts", headers={"Retry-After": str(wait)})
            index = None if key is None else self._key_index(key)
            if index is None:
                if key is not None:
                    self.throttle.fail(address)
                said = "is missing" if key is None else "is wrong"
                raise Problem(401, f"the X-API-Key header {said}: this server needs an API key on /v1 calls",
                              "unauthorized", headers={"WWW-Authenticate": 'APIKey header="X-API-Key"'})
            client = f"key-{index}"
        caller = Caller(client, request)
        CALLER.set(caller)
        return caller


def gate(request: Request, settings) -> Gate:
    """The app's Gate, made on first use."""
    state = request.app.state
    found = getattr(state, "sdf_gate", None)
    if found is None:
        found = state.sdf_gate = Gate(settings)
    return found
