"""The playground in real Chromium (issue 16): compressed meshes decoded by three.js's MeshoptDecoder,
links that reopen the scene and its options, undo after a gallery click, downloads named after the
scene, a stale view on error, the 390 px layout, and the catalogue link with the API key."""

from __future__ import annotations

import json
import re
import struct

import pytest
from svc_helpers import run_server
from test_playground import API_KEY, TIMEOUT_MS, Page, base, browser, shape_fraction  # noqa: F401

TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3, "name": "ring"}


def _glb_doc(data: bytes) -> dict:
    return json.loads(data[20:20 + struct.unpack_from("<I", data, 12)[0]])


@pytest.fixture
def page(browser, base):  # noqa: F811
    tab = Page(browser, base)
    yield tab
    tab.close()


def _mesh_posts(page: Page) -> list[dict]:
    return [json.loads(r.request.post_data) for r in page.responses
            if r.url.endswith("/v1/mesh") and r.request.method == "POST"]


def _type(page: Page, text: str) -> None:
    """Replace the editor's text as a person would (so that it is on the undo stack)."""
    source = page.page.locator("#source")
    source.focus()
    page.page.keyboard.press("Control+A")
    page.page.keyboard.insert_text(text)


def test_the_view_loads_meshopt_glb_and_decodes_it(page):
    page.open()
    assert page.errors == [] and page.page.evaluate("() => window.__csp") == []
    mesh = next(r for r in page.responses if r.url.endswith("/v1/mesh"))
    assert json.loads(mesh.request.post_data)["compression"] == "meshopt"
    doc = _glb_doc(mesh.body())
    assert "EXT_meshopt_compression" in doc["extensionsRequired"]
    assert any(url.endswith("/static/three/examples/jsm/libs/meshopt_decoder.module.js") for _, url in page.requests)
    assert 0.02 < shape_fraction(page.page.locator("#canvas").screenshot()) < 0.9
    # the default example has colours: the view draws them, and can be switched to normals
    assert page.page.locator("#shading").is_enabled()
    coloured = page.page.locator("#canvas").screenshot()
    page.page.locator("#shading").select_option("normals")
    assert page.page.locator("#canvas").screenshot() != coloured


def test_a_copied_link_reopens_the_scene_and_its_options(page, browser, base):  # noqa: F811
    page.open()
    before = page.results()
    page.page.locator("#auto").uncheck()
    _type(page, json.dumps(TORUS, indent=2))
    page.page.locator("#opt-booleans").select_option("exact")
    page.wait_result(before)
    before = page.results()
    page.page.locator("#opt-decimate").fill("0.5")
    page.page.locator("#opt-decimate").dispatch_event("change")
    page.wait_result(before)
    hash_before = page.page.evaluate("() => location.hash")
    page.page.locator("#opt-compression").select_option("draco")
    page.page.wait_for_function("(h) => location.hash !== h", arg=hash_before, timeout=TIMEOUT_MS)
    url = page.page.url
    assert "#v1=" in url
    text = page.page.locator("#source").input_value()
    other = Page(browser, base)
    try:
        other.page.goto(url)
        other.wait_result(0)
        assert other.page.locator("#source").input_value() == text
        assert other.page.locator("#opt-booleans").input_value() == "exact"
        assert other.page.locator("#opt-decimate").input_value() == "0.5"
        assert other.page.locator("#opt-compression").input_value() == "draco"
        sent = _mesh_posts(other)[-1]
        assert sent["scene"] == TORUS and sent["booleans"] == "exact" and sent["decimate"] == 0.5
        assert other.errors == []
    finally:
        other.close()
    # an edit not yet meshed survives a reload too
    hash_before = page.page.evaluate("() => location.hash")
    _type(page, json.dumps({**TORUS, "minor_radius": 0.2}))
    page.page.wait_for_function("(h) => location.hash !== h", arg=hash_before, timeout=TIMEOUT_MS)
    page.page.reload()
    page.wait_result(0)
    assert json.loads(page.page.locator("#source").input_value())["minor_radius"] == 0.2


def test_undo_after_a_gallery_click_restores_the_edits(page):
    page.open()
    edited = json.dumps({**TORUS, "minor_radius": 0.25})
    _type(page, edited)
    before = page.results()
    page.page.locator("#gallery button[data-name=pebble]").click()
    page.wait_result(before)
    assert page.page.locator("#source").input_value() != edited
    assert "Ctrl+Z" in page.page.locator("#asset-note").inner_text()
    page.page.locator("#source").focus()
    page.page.keyboard.press("Control+Z")
    assert page.page.locator("#source").input_value() == edited
    # a Tab typed into the editor is undone like any typing
    page.page.keyboard.press("End")
    page.page.keyboard.press("Tab")
    assert page.page.locator("#source").input_value() == edited + "  "
    page.page.keyboard.press("Control+Z")
    assert page.page.locator("#source").input_value() == edited


def test_downloads_are_named_after_the_scene_and_compressed_as_chosen(page):
    page.open()
    before = page.results()
    _type(page, json.dumps(TORUS))
    page.wait_result(before)
    page.page.locator("#opt-compression").select_option("draco")
    with page.page.expect_download(timeout=TIMEOUT_MS) as info:
        page.page.locator("#downloads button[data-format=glb]").click()
    assert info.value.suggested_filename == "ring.glb"
    data = open(info.value.path(), "rb").read()
    assert _glb_doc(data)["extensionsRequired"] == ["KHR_draco_mesh_compression"]
    before = page.results()
    _type(page, json.dumps({k: v for k, v in TORUS.items() if k != "name"}))
    page.wait_result(before)
    with page.page.expect_download(timeout=TIMEOUT_MS) as info:
        page.page.locator("#downloads button[data-format=stl]").click()
    assert info.value.suggested_filename == "scene.stl"


def test_an_error_marks_the_view_stale(page):
    page.open()
    assert not page.page.locator("#stale-note").is_visible()
    _type(page, json.dumps({"type": "sphere", "radius": -1}))
    page.page.wait_for_function("() => document.body.dataset.state === 'error'", timeout=TIMEOUT_MS)
    assert page.page.locator("#stale-note").is_visible()
    assert "stale" in page.page.locator("#view").get_attribute("class")
    before = page.results()
    _type(page, json.dumps({"type": "sphere", "radius": 1}))
    page.page.wait_for_function("(n) => Number(document.body.dataset.results || 0) > n", arg=before,
                                timeout=TIMEOUT_MS)  # (the page is still in its error state until then)
    assert not page.page.locator("#stale-note").is_visible()


def test_the_390_px_layout_has_no_overlapping_controls(browser, base):  # noqa: F811
    tab = Page(browser, base)
    try:
        tab.page.set_viewport_size({"width": 390, "height": 844})
        tab.open()
        boxes = tab.page.evaluate("""() => {
            const out = [];
            for (const el of document.querySelectorAll(
                    'header a, header input, .bar > *, .bar label > *, #gallery button, #editor, #view')) {
                const r = el.getBoundingClientRect();
                if (r.width && r.height && getComputedStyle(el).visibility !== 'hidden')
                    out.push({id: el.id || el.textContent.trim().slice(0, 20), x: r.x, y: r.y, w: r.width, h: r.height,
                              path: [...document.querySelectorAll('*')].indexOf(el)});
            }
            return {boxes: out, width: document.documentElement.scrollWidth};
        }""")
        assert boxes["width"] <= 390, boxes["width"]
        items = boxes["boxes"]
        assert len(items) > 40
        overlaps = []
        for i, a in enumerate(items):
            for b in items[i + 1:]:
                dx = min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"])
                dy = min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"])
                nested = tab.page.evaluate(
                    "([i, j]) => { const all = document.querySelectorAll('*'); "
                    "return all[i].contains(all[j]) || all[j].contains(all[i]); }", [a["path"], b["path"]]) \
                    if dx > 1 and dy > 1 else True
                if not nested:
                    overlaps.append((a["id"], b["id"]))
        assert overlaps == [], overlaps
        assert tab.errors == []
    finally:
        tab.close()


def test_the_catalogue_link_sends_the_key(browser):  # noqa: F811
    with run_server({"SDF_API_KEY": API_KEY}) as (url, _):
        tab = Page(browser, url)
        try:
            tab.page.goto(url + "/")
            tab.page.wait_for_function("() => document.body.dataset.state === 'error'", timeout=TIMEOUT_MS)
            tab.page.locator("#api-key").fill(API_KEY)
            tab.page.locator("#api-key").dispatch_event("change")
            tab.wait_result(0)
            with tab.page.context.expect_page(timeout=TIMEOUT_MS) as info:
                tab.page.locator("#nodes-link").click()
            catalogue = info.value
            catalogue.wait_for_load_state()
            catalogue.wait_for_url(re.compile(r"^blob:"), timeout=TIMEOUT_MS)
            body = json.loads(catalogue.locator("body").inner_text())
            assert body["count"] > 20 and "sphere" in json.dumps(body["nodes"])
            catalogue.close()
        finally:
            tab.page.evaluate("() => localStorage.clear()")
            tab.close()
