"""The playground (GET /) in a real headless Chromium (Debian's, driven by playwright): it loads
with no console error and no request leaving the server, draws the default example, marks invalid
scenes at their pointers, follows the resolution, downloads files and runs long meshes as jobs."""

from __future__ import annotations

import io
import json
import re
import shutil
import struct
import tempfile
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from svc_helpers import ROOT, run_server

sync_api = pytest.importorskip("playwright.sync_api")
Image = pytest.importorskip("PIL.Image")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader"]
BACKGROUND = (0x1B, 0x1F, 0x27)  # viewer.js BACKGROUND
JOB_RESOLUTION = 72  # the test server sends meshes at this resolution or above through /v1/jobs
API_KEY = "playground-test-key"
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p, tempfile.TemporaryDirectory(prefix="sdf-chromium-") as profile:
        context = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=ARGS, accept_downloads=True,
            viewport={"width": 1280, "height": 800})
        try:
            yield context
        finally:
            context.close()


@pytest.fixture(scope="module")
def base():
    env = {"SDF_PLAYGROUND_JOB_RESOLUTION": str(JOB_RESOLUTION), "SDF_MAX_RESOLUTION": "128"}
    with run_server(env) as (url, _):
        yield url


class Page:
    """A playground tab that records console errors, page errors and every request it makes."""

    def __init__(self, context, base: str):
        self.base = base
        self.page = context.new_page()
        self.errors, self.requests, self.responses = [], [], []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append((r.method, r.url)))
        self.page.on("response", self.responses.append)
        self.page.add_init_script("window.__csp = []; document.addEventListener('securitypolicyviolation', "
                                  "(e) => window.__csp.push(e.violatedDirective + ' ' + e.blockedURI));")

    def open(self):
        self.page.goto(self.base + "/")
        self.wait_result(0)
        return self

    def results(self) -> int:
        return int(self.page.evaluate("() => Number(document.body.dataset.results || 0)"))

    def wait_result(self, before: int):
        self.page.wait_for_function(  # functions, not expressions: the page's CSP forbids eval
            "(n) => Number(document.body.dataset.results || 0) > n || document.body.dataset.state === 'error'",
            arg=before, timeout=TIMEOUT_MS)
        state = self.page.evaluate("() => document.body.dataset.state")
        assert state == "done", self.page.locator("#status").inner_text()

    def number(self, element_id: str) -> int:
        return int(self.page.locator(f"#{element_id}").inner_text().replace(",", ""))

    def set_resolution(self, value: int):
        before = self.results()
        self.page.locator("#resolution").fill(str(value))
        self.page.locator("#resolution").dispatch_event("change")
        self.wait_result(before)

    def close(self):
        self.page.close()


@pytest.fixture
def page(browser, base):
    tab = Page(browser, base)
    yield tab
    tab.close()


def shape_fraction(png: bytes) -> float:
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return float((np.abs(image - np.array(BACKGROUND)).sum(axis=2) > 40).mean())


def changed_fraction(before: bytes, after: bytes) -> float:
    """The share of the shape's pixels in ``before`` that look different in ``after``."""
    first, second = (np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int) for png in (before, after))
    shape = np.abs(first - np.array(BACKGROUND)).sum(axis=2) > 40
    return float((np.abs(second - first).sum(axis=2) > 40)[shape].mean())


def test_page_loads_offline_and_draws_the_default_example(page, base):
    page.open()
    assert page.errors == [], page.errors
    assert page.page.evaluate("() => window.__csp") == []
    hosts = {urlsplit(url).netloc for _, url in page.requests}
    assert hosts == {urlsplit(base).netloc}, hosts
    assert any(url.endswith("/static/three/build/three.module.js") for _, url in page.requests)
    assert ("POST", base + "/v1/mesh") in page.requests
    # the canvas shows a shape: count the pixels that are not the background
    fraction = shape_fraction(page.page.locator("#canvas").screenshot())
    assert 0.02 < fraction < 0.9, fraction
    # the counts shown are the server's for the same request
    config = httpx.get(base + "/playground/config.json").json()
    example = next(e for e in config["examples"] if e["name"] == config["default_example"])
    request = {**example["request"], "resolution": int(page.page.locator("#resolution").input_value()), "format": "glb"}
    r = httpx.post(base + "/v1/mesh", json=request, timeout=60)
    assert page.number("triangles") == int(r.headers["x-mesh-triangles"]) > 100
    assert page.number("vertices") == int(r.headers["x-mesh-vertices"])
    stages = page.page.locator("#timing tbody td:first-child").all_inner_texts()
    assert {"parse", "validate"} <= {s.split(" ")[0] for s in stages}, stages
    response = page.page.request.get(base + "/")
    assert "default-src 'self'" in response.headers["content-security-policy"]


def test_wireframe_toggle_and_gallery(page):
    page.open()
    solid_png = page.page.locator("#canvas").screenshot()
    page.page.locator("#wireframe").check()
    changed = changed_fraction(solid_png, page.page.locator("#canvas").screenshot())
    # between the edges the shading gives way to the background and the far side's edges (a dense mesh
    # covers as many pixels as a solid one, and a dark part is the background's colour either way)
    assert changed > 0.3, changed
    before = page.results()
    page.page.locator("#gallery button[data-name=pebble]").click()
    page.wait_result(before)
    assert page.page.locator("#gallery button.current").get_attribute("data-name") == "pebble"
    pebble = json.loads((ROOT / "openapi" / "examples" / "pebble.json").read_text())
    assert json.loads(page.page.locator("#source").input_value()) == pebble["scene"]
    assert page.errors == []


def test_invalid_scene_is_marked_at_its_pointer(page):
    page.open()
    source = page.page.locator("#source")
    text = source.input_value()
    first = text.index('"radius"')
    broken = text[:first] + re.sub(r'"radius": [0-9.]+', '"radius": -1', text[first:], count=1)
    source.fill(broken)
    page.page.wait_for_function("() => document.body.dataset.state === 'error'", timeout=TIMEOUT_MS)
    items = page.page.locator("#errors li").all_inner_texts()
    assert len(items) == 1, items
    line = broken[:broken.index('"radius": -1')].count("\n") + 1
    pointer = re.search(r"(/scene\S*/radius)", items[0]).group(1)
    assert items[0].startswith(f"line {line} "), items
    assert re.fullmatch(r"/scene(/children/\d+)+/radius", pointer), pointer
    # the offending key and value are marked in the text, the message written beside them
    assert page.page.locator("#backdrop mark").all_inner_texts() == ['"radius": -1']
    assert pointer in page.page.locator("#backdrop .note").inner_text()
    assert page.page.locator(f"#gutter div:nth-child({line})").get_attribute("class") == "bad"
    # a syntax error is shown at once, without asking the server
    posts = sum(1 for method, _ in page.requests if method == "POST")
    source.fill('{"type": "sphere", "radius": }')
    page.page.locator("#run").click()
    page.page.wait_for_function("() => document.querySelector('#errors li')?.textContent.includes('JSON')")
    assert page.page.locator("#errors li").inner_text().startswith("line 1 ")
    assert sum(1 for method, _ in page.requests if method == "POST") == posts
    # and fixing it clears the errors
    before = page.results()
    source.fill('{"type": "sphere", "radius": 1}')
    page.page.locator("#run").click()
    page.wait_result(before)
    assert page.page.locator("#errors li").count() == 0


def test_resolution_changes_the_triangle_count(page):
    page.open()
    page.set_resolution(24)
    coarse = page.number("triangles")
    page.set_resolution(48)
    fine = page.number("triangles")
    assert fine > 2 * coarse > 0, (coarse, fine)


def test_download_buttons_return_the_files(page, tmp_path):
    page.open()
    page.set_resolution(32)
    triangles = page.number("triangles")
    with page.page.expect_download(timeout=TIMEOUT_MS) as info:
        page.page.locator("#downloads button[data-format=stl]").click()
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    data = path.read_bytes()
    assert path.suffix == ".stl"
    assert struct.unpack("<I", data[80:84])[0] == triangles and len(data) == 84 + 50 * triangles
    import trimesh

    assert trimesh.load(path, force="mesh").is_watertight
    with page.page.expect_download(timeout=TIMEOUT_MS) as info:
        page.page.locator("#downloads button[data-format=glb]").click()
    assert info.value.suggested_filename.endswith(".glb")
    assert open(info.value.path(), "rb").read(4) == b"glTF"


def test_long_meshes_run_as_jobs_with_a_progress_bar(page, base):
    page.open()
    page.set_resolution(JOB_RESOLUTION + 24)
    urls = [url for _, url in page.requests]
    assert base + "/v1/jobs" in urls
    polls = [r for r in page.responses if re.search(r"/v1/jobs/[0-9a-f]{32}$", r.url)]
    assert polls and polls[-1].json()["status"] == "done" and polls[-1].json()["progress"] == 1
    result = next(r for r in page.responses if r.url.endswith("/result"))
    assert page.number("triangles") == int(result.headers["x-mesh-triangles"])
    assert re.search(r"job [0-9a-f]{8}… done 100%", page.page.locator("#job").get_attribute("data-last"))
    assert page.page.locator("#job").is_hidden()
    assert page.errors == []


def test_api_key_field(browser):
    with run_server({"SDF_API_KEY": API_KEY}) as (url, _):
        tab = Page(browser, url)
        try:
            tab.page.goto(url + "/")
            tab.page.wait_for_function("() => document.body.dataset.state === 'error'", timeout=TIMEOUT_MS)
            assert "401" in tab.page.locator("#status").inner_text()
            box = tab.page.locator("#api-key")
            assert box.is_visible()
            box.fill(API_KEY)
            box.dispatch_event("change")
            tab.wait_result(0)
            assert tab.page.evaluate("() => localStorage.getItem('sdf-playground-api-key')") == API_KEY
            assert tab.number("triangles") > 100
        finally:
            tab.page.evaluate("() => localStorage.clear()")
            tab.close()


def _mesh_file(fmt: str) -> bytes:
    import sdf

    return sdf.mesh(sdf.load({"type": "torus", "major_radius": 0.9, "minor_radius": 0.35}), 20).export(fmt)


def test_a_mesh_file_is_uploaded_and_becomes_the_scene_or_joins_it(page, tmp_path):
    import hashlib

    page.open()
    data = _mesh_file("off")
    path = tmp_path / "ring.off"
    path.write_bytes(data)
    asset_id = "sha256:" + hashlib.sha256(data).hexdigest()
    before = page.results()
    page.page.locator("#mesh-file").set_input_files(str(path))  # the "mesh file…" button
    page.wait_result(before)
    assert json.loads(page.page.locator("#source").input_value()) == {"type": "mesh", "asset": asset_id}
    upload = next(r for r in page.responses if r.url.endswith("/v1/assets"))
    assert upload.status == 201 and upload.request.headers["content-type"] == "model/x-off"
    assert upload.headers["location"] == f"/v1/assets/{asset_id}"
    assert page.number("triangles") > 500
    assert "triangles, closed, volume" in page.page.locator("#asset-note").inner_text()
    # with "add" checked, a file dropped on the page joins the scene in a union
    page.page.locator("#mesh-add").check()
    stl = _mesh_file("stl")
    before = page.results()
    page.page.evaluate("""(bytes) => {
        const data = new DataTransfer();
        data.items.add(new File([new Uint8Array(bytes)], "ring.stl"));
        for (const kind of ["dragenter", "dragover"]) {
            document.body.dispatchEvent(new DragEvent(kind, {dataTransfer: data, bubbles: true, cancelable: true}));
        }
        window.__dropShown = !document.getElementById("drop").hidden;
        document.body.dispatchEvent(new DragEvent("drop", {dataTransfer: data, bubbles: true, cancelable: true}));
    }""", list(stl))
    page.wait_result(before)
    assert page.page.evaluate("() => window.__dropShown") and page.page.locator("#drop").is_hidden()
    stl_id = "sha256:" + hashlib.sha256(stl).hexdigest()
    assert json.loads(page.page.locator("#source").input_value()) == {
        "type": "union", "children": [{"type": "mesh", "asset": asset_id}, {"type": "mesh", "asset": stl_id}]}
    # a file the server does not read is refused on the page, without a request
    posts = sum(1 for method, url in page.requests if url.endswith("/v1/assets"))
    (tmp_path / "notes.txt").write_text("hello")
    page.page.locator("#mesh-file").set_input_files(str(tmp_path / "notes.txt"))
    page.page.wait_for_function("() => document.body.dataset.state === 'error'", timeout=TIMEOUT_MS)
    assert "notes.txt: not a mesh file" in page.page.locator("#status").inner_text()
    assert sum(1 for method, url in page.requests if url.endswith("/v1/assets")) == posts
    assert page.errors == []
