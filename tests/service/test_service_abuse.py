"""SPEC §6.7, attacked on purpose on a real server process (loopback): the event loop never stalls,
memory has a ceiling per worker, job results a byte budget, slow bodies time out, and the small
gaps (HEAD, /readyz, If-None-Match: *, nosniff, CSP) and the 500s of issue 18 stay fixed.

Each attack is bounded in count and time; the figures it measures are printed (``pytest -s``).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from svc_helpers import SPHERE, poll_job, run_server

BIG_UNION = b'{"scene":{"type":"union","children":[' + b"1," * (2 * 1024 * 1024 - 1) + b"1]}}"  # 4 MiB


_POLLER = """
import sys, time, httpx
base, stop = sys.argv[1], time.monotonic() + float(sys.argv[2])
worst, count = 0.0, 0
with httpx.Client(base_url=base, timeout=30) as client:
    while time.monotonic() < stop:
        start = time.perf_counter()
        assert client.get("/healthz").status_code == 200
        worst, count = max(worst, time.perf_counter() - start), count + 1
        time.sleep(0.02)
print(worst, count)
"""


class _Latency:
    """Polls ``/healthz`` every 20 ms from a process of its own (so the attacking threads of this one
    do not delay it) for ``seconds``; ``worst`` is the slowest answer."""

    def __init__(self, base: str, seconds: float):
        self.base, self.seconds = base, seconds

    def __enter__(self):
        self._process = subprocess.Popen([sys.executable, "-c", _POLLER, self.base, str(self.seconds)],
                                         stdout=subprocess.PIPE, text=True)
        time.sleep(0.5)  # the poller's imports
        return self

    def __exit__(self, *exc):
        out, _ = self._process.communicate(timeout=self.seconds + 30)
        worst, count = out.split()
        self.worst, self.count = float(worst), int(count)


@pytest.fixture(scope="module")
def live():
    with run_server({"SDF_WORKERS": "1", "SDF_QUEUE": "4"}) as (base, process):
        yield base


def test_a_huge_children_list_is_refused_before_validation_and_the_loop_keeps_answering(live):
    """Issue 18: 4 MB of `children: [1, 1, …]` took 11 s to refuse and stalled /healthz 10 s (45 s for
    four). Now the size check refuses the list by its length, all of it off the loop."""
    assert len(BIG_UNION) > 4_000_000
    headers = {"Content-Type": "application/json"}

    def attack(path):
        start = time.perf_counter()
        r = httpx.post(live + path, content=BIG_UNION, headers=headers, timeout=60)
        return r, time.perf_counter() - start

    with _Latency(live, 4.0) as latency, ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(attack, ["/v1/validate", "/v1/mesh"] * 4))
    print(f"\n/healthz worst {latency.worst * 1000:.0f} ms over {latency.count} polls; "
          f"8 big bodies answered in {max(t for _, t in answers):.2f} s at most")
    for r, _ in answers:
        assert r.status_code == 413, r.text[:300]
        body = r.json()
        assert body["setting"] == "SDF_MAX_NODES" and body["errors"][0]["kind"] == "too_many_nodes"
    assert latency.count >= 3
    assert latency.worst < 0.5


REPEAT_2_64 = {"type": "repeat", "spacing": [1, 1, 1], "count": [2**64, 1, 1],
               "child": {"type": "sphere", "radius": 0.3}}


@pytest.mark.parametrize("path", ["/v1/mesh", "/v1/render", "/v1/jobs"])
def test_a_repeat_count_past_int64_is_no_500(live, path):
    """Issue 18: count 2⁶⁴ made an object array in the bounds (TypeError → 500); now it is a number."""
    r = httpx.post(live + path, json={"scene": REPEAT_2_64, "resolution": 16, "width": 64, "height": 64}
                   if path == "/v1/render" else {"scene": REPEAT_2_64, "resolution": 16}, timeout=60)
    assert r.status_code < 500, r.text[:300]


def test_extreme_numbers_point_at_what_is_wrong(live):
    """Bounds of ±1e308 overflowed max − min into NaN cells ("cannot convert float NaN to integer" at
    pointer ""); numbers whose squares overflow are refused where they stand, by verify too."""
    huge = {"min": [-1e308] * 3, "max": [1e308] * 3}
    for path in ("/v1/mesh", "/v1/render", "/v1/verify"):
        r = httpx.post(live + path, json={"scene": SPHERE, "resolution": 16, "bounds": huge}, timeout=30)
        assert r.status_code == 422, r.text[:300]
        assert [e["pointer"] for e in r.json()["errors"]] == ["/bounds"], r.text[:300]
        assert "NaN" not in r.text
    # numbers past ±1e150 (whose squares overflow) are refused at the number itself
    far = {"type": "union", "children": [{**SPHERE, "center": [1e308, 0, 0]}, {**SPHERE, "center": [-1e308, 0, 0]}]}
    for path in ("/v1/mesh", "/v1/verify"):
        r = httpx.post(live + path, json={"scene": far, "resolution": 16}, timeout=30)
        assert r.status_code == 422, r.text[:300]
        assert [e["pointer"] for e in r.json()["errors"]] == ["/scene/children/0/center",
                                                             "/scene/children/1/center"], r.text[:300]
        assert "out of range" in r.text and "NaN" not in r.text


@pytest.mark.parametrize("path", ["/v1/mesh", "/v1/verify", "/v1/render", "/v1/jobs"])
def test_numbers_sent_as_strings_are_refused(live, path):
    r = httpx.post(live + path, json={"scene": SPHERE, "resolution": "64"}, timeout=30)
    assert r.status_code == 422 and r.json()["errors"][0]["pointer"] == "/resolution", r.text[:300]


def test_head_works_wherever_get_does(live):
    for path in ("/healthz", "/readyz", "/v1/nodes", "/", "/docs", "/openapi.json", "/static/playground/index.html"):
        got, head = httpx.get(live + path, timeout=30), httpx.head(live + path, timeout=30)
        assert head.status_code == got.status_code == 200, path
        assert head.content == b"" and head.headers["content-type"] == got.headers["content-type"], path
    assert httpx.head(live + "/v1/mesh", timeout=30).status_code == 405  # POST only: no GET, no HEAD


def test_every_answer_says_nosniff_and_pages_carry_their_csp(live):
    answers = [httpx.get(live + p, timeout=30) for p in ("/healthz", "/metrics", "/v1/nodes", "/nowhere",
                                                         "/static/playground/app.js")]
    answers.append(httpx.post(live + "/v1/validate", json={"scene": SPHERE}, timeout=30))
    answers.append(httpx.post(live + "/v1/validate", content=b"{", timeout=30))
    for r in answers:
        assert r.headers["x-content-type-options"] == "nosniff", r.url
    for path in ("/", "/docs", "/static/playground/index.html"):
        policy = httpx.get(live + path, timeout=30).headers["content-security-policy"]
        assert "default-src 'self'" in policy and "script-src 'self'" in policy, path
    docs = httpx.get(live + "/docs", timeout=30).headers["content-security-policy"]
    assert "'sha256-" in docs and "unsafe-eval" not in docs and "script-src 'self' 'unsafe-inline'" not in docs
    copy = httpx.get(live + "/static/playground/index.html", timeout=30).headers["content-security-policy"]
    assert "'wasm-unsafe-eval'" in copy and "'unsafe-eval'" not in copy  # its MeshoptDecoder compiles WebAssembly


def test_if_none_match_star_never_answers_for_a_result_that_does_not_exist(live):
    body = {"scene": {**SPHERE, "radius": 0.777}, "resolution": 12}
    first = httpx.post(live + "/v1/mesh", json=body, headers={"If-None-Match": "*"}, timeout=60)
    assert first.status_code == 200 and first.content  # never computed: computed now, not 304
    again = httpx.post(live + "/v1/mesh", json=body, headers={"If-None-Match": "*"}, timeout=60)
    assert again.status_code == 304  # now it exists (cached)
    assert httpx.post(live + "/v1/mesh", json=body, headers={"If-None-Match": first.headers["etag"]},
                      timeout=60).status_code == 304


def test_readyz_503_says_not_ready():
    with run_server({"SDF_WORKERS": "1", "SDF_QUEUE": "0"}) as (base, process):
        with httpx.Client(base_url=base, timeout=30) as client:
            job = client.post("/v1/jobs", json={"scene": {"type": "gyroid", "period": 0.3, "thickness": 0.02},
                                                "bounds": {"min": [-1] * 3, "max": [1] * 3}, "resolution": 192})
            assert job.status_code == 202, job.text[:300]
            for _ in range(100):  # the one worker busy, the queue (0) full
                r = client.get("/readyz")
                if r.status_code == 503:
                    break
                time.sleep(0.05)
            assert r.status_code == 503, r.text
            body = r.json()
            assert body["state"]["status"] == "not ready" and body["detail"].startswith("not ready")


def _slow_post(port: int, path: str = "/v1/validate") -> socket.socket:
    """A connection that announces a 100-byte body and sends its first byte only."""
    conn = socket.create_connection(("127.0.0.1", port), timeout=15)
    conn.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                 "Content-Length: 100\r\n\r\n{".encode())
    return conn


def _answer(conn: socket.socket) -> tuple[bytes, bool]:
    """What the server sent, and whether it then closed the connection."""
    data = b""
    try:
        while chunk := conn.recv(65536):
            data += chunk
        return data, True
    except TimeoutError:
        return data, False
    finally:
        conn.close()


def test_slow_bodies_get_408_and_are_closed_and_connections_are_capped():
    """Issue 18: 400 connections sending a byte every 5 s all stayed open. Now each body has
    SDF_BODY_TIMEOUT_S to arrive (408, connection closed) and SDF_MAX_CONNECTIONS caps them."""
    with run_server({"SDF_BODY_TIMEOUT_S": "1.5", "SDF_MAX_CONNECTIONS": "24"}) as (base, process):
        port = int(base.rsplit(":", 1)[1])
        start = time.monotonic()
        slow = [_slow_post(port) for _ in range(16)]
        time.sleep(0.3)
        assert httpx.get(base + "/healthz", timeout=5).status_code == 200  # served meanwhile
        answers = [_answer(c) for c in slow]
        took = time.monotonic() - start
        print(f"\n16 slow bodies answered 408 and closed within {took:.1f} s")
        for data, closed in answers:
            assert data.startswith(b"HTTP/1.1 408"), data[:200]
            assert b"SDF_BODY_TIMEOUT_S" in data and closed
        assert took < 10
        # past the cap, uvicorn refuses at once (503) instead of holding the connection
        held = [_slow_post(port) for _ in range(30)]
        time.sleep(0.3)
        refused = httpx.get(base + "/healthz", timeout=5)
        codes = [_answer(c)[0][:12] for c in held]
        assert refused.status_code == 503 or any(c == b"HTTP/1.1 503" for c in codes), codes
        assert httpx.get(base + "/healthz", timeout=5).status_code == 200  # and serves again after


def _rss(pid: int) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def test_job_results_stay_under_their_byte_budget():
    """Issue 18: 24 jobs with 109 MiB results took the API process from 101 MiB to 2.9 GiB. Now results
    live under SDF_JOB_RESULT_BYTES: after 100 large jobs the process holds about the budget, the
    oldest jobs say their result was dropped and the newest still download."""
    budget = 24 * 1024 * 1024
    env = {"SDF_JOB_RESULT_BYTES": str(budget), "SDF_CACHE_BYTES": "0", "SDF_WORKERS": "2",
           "SDF_MAX_RESOLUTION": "160"}
    with run_server(env) as (base, process), httpx.Client(base_url=base, timeout=60) as client:
        before = _rss(process.pid)
        ids, size = [], 0
        for round_ in range(10):
            batch = [client.post("/v1/jobs", json={"scene": {**SPHERE, "radius": 0.5 + (10 * round_ + i) / 1000},
                                                   "resolution": 96, "format": "obj"}) for i in range(10)]
            assert all(r.status_code == 202 for r in batch), batch[0].text
            for r in batch:
                status = poll_job(base, r.headers["location"])
                assert status["status"] == "done", status
                ids.append(status["id"])
            size = size or len(client.get(f"/v1/jobs/{ids[-1]}/result").content)
        held = _rss(process.pid) - before
        print(f"\n100 jobs of {size / 2**20:.1f} MiB: API process RSS {before / 2**20:.0f} → "
              f"{(before + held) / 2**20:.0f} MiB ({held / 2**20:+.0f} MiB; budget {budget / 2**20:.0f} MiB)")
        assert 100 * size > 4 * budget  # the results would not fit
        assert held < budget + 96 * 1024 * 1024
        oldest = client.get(f"/v1/jobs/{ids[0]}").json()
        assert oldest["status"] == "done" and "SDF_JOB_RESULT_BYTES" in oldest["error"]["detail"], oldest
        assert client.get(f"/v1/jobs/{ids[0]}/result").status_code == 404
        newest = client.get(f"/v1/jobs/{ids[-1]}/result")
        assert newest.status_code == 200 and len(newest.content) > size // 2


def _descendants(pid: int) -> list[int]:
    """Every process under ``pid`` (by the parent ids of /proc/*/stat)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                parents[int(entry)] = int(open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    out, todo = [], [pid]
    while todo:
        here = todo.pop()
        kids = [child for child, parent in parents.items() if parent == here]
        out.extend(kids)
        todo.extend(kids)
    return out


class _PeakRss:
    """The largest RSS of any process under ``pid`` (the fork server, the workers), polled every 10 ms."""

    def __init__(self, pid: int):
        self.pid, self.peak, self._stop = pid, 0, threading.Event()

    def __enter__(self):
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def _poll(self):
        while not self._stop.is_set():
            for child in _descendants(self.pid):
                try:
                    self.peak = max(self.peak, _rss(child))
                except (OSError, AssertionError):
                    pass
            time.sleep(0.01)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)


def test_a_worker_has_a_memory_ceiling():
    """Issue 18: a smooth union of 9,999 tiny spheres at 256³ (620 KB) grew a worker past 12 GiB. Now
    the estimate refuses it with 413 naming SDF_WORKER_MEMORY_BYTES before any worker starts (and a
    fine gyroid's millions of triangles: the estimate counts the surface), and work the estimate
    lets through (smoothing, which it does not model) meets the worker's RLIMIT_DATA: MemoryError,
    413, the worker replaced, its RSS under the ceiling throughout."""
    import random

    ceiling = 700 * 1024 * 1024
    rng = random.Random(1)
    spheres = {"type": "union", "smooth": 0.1, "children": [
        {"type": "sphere", "radius": 0.01, "center": [round(rng.uniform(-1, 1), 3) for _ in range(3)]}
        for _ in range(9999)]}
    env = {"SDF_WORKER_MEMORY_BYTES": str(ceiling), "SDF_MAX_RESOLUTION": "256", "SDF_REQUEST_TIMEOUT_S": "60"}
    with run_server(env) as (base, process), httpx.Client(base_url=base, timeout=90) as client:
        with _PeakRss(process.pid) as rss:
            start = time.perf_counter()
            r = client.post("/v1/mesh", json={"scene": spheres, "resolution": 256})
            refused_in = time.perf_counter() - start
            assert r.status_code == 413, r.text[:300]
            assert r.json()["setting"] == "SDF_WORKER_MEMORY_BYTES" and r.json()["limit_value"] == ceiling
            gyroid = {"scene": {"type": "gyroid", "period": 0.2, "thickness": 0.03}, "resolution": 256,
                      "bounds": {"min": [-1] * 3, "max": [1] * 3}}
            r = client.post("/v1/mesh", json=gyroid)
            assert r.status_code == 413 and r.json()["estimate_bytes"] > ceiling, r.text[:300]
            r = client.post("/v1/mesh", json={"scene": SPHERE, "resolution": 256, "smooth": 100})
            assert r.status_code == 413, r.text[:300]
            assert r.json()["setting"] == "SDF_WORKER_MEMORY_BYTES" and r.json()["limit_value"] == ceiling
            assert "estimate_bytes" not in r.json()  # found past the ceiling while it ran
        print(f"\n9,999 spheres at 256³ refused in {refused_in:.2f} s; the smoothing stopped at its ceiling: "
              f"worker peak RSS {rss.peak / 2**20:.0f} MiB under {ceiling / 2**20:.0f} MiB")
        assert 0 < rss.peak < ceiling
        assert client.post("/v1/mesh", json={"scene": SPHERE, "resolution": 32}).status_code == 200
        assert 'sdf_worker_restarts_total{reason="memory"} 1.0' in client.get("/metrics").text  # replaced
