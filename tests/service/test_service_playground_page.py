"""GET / without a browser: the page, its CSP, every module it imports served by the app itself."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from urllib.parse import urljoin

from svc_helpers import ROOT

IMPORT = re.compile(r"""(?:^|\n)\s*(?:import|export)\s[^;]*?\bfrom\s*['"]([^'"]+)['"]|import\(\s*['"]([^'"]+)['"]""")


def test_page_csp_allows_only_its_own_import_map(client):
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    policy = r.headers["content-security-policy"]
    assert "default-src 'self'" in policy and "connect-src 'self'" in policy
    # no inline code or eval; only WebAssembly compiling (three.js's MeshoptDecoder: 'wasm-unsafe-eval')
    assert "unsafe" not in policy.replace("'wasm-unsafe-eval'", "")
    inline = re.findall(r'<script type="importmap">(.*?)</script>', r.text, re.S)
    assert len(inline) == 1
    digest = base64.b64encode(hashlib.sha256(inline[0].encode()).digest()).decode()
    assert f"'sha256-{digest}'" in policy
    assert "<script>" not in r.text and "http://" not in r.text and "https://" not in r.text


def test_every_asset_and_module_import_is_served_locally(client):
    html = client.get("/").text
    imports = json.loads(re.search(r'<script type="importmap">(.*?)</script>', html, re.S).group(1))["imports"]
    queue = re.findall(r'(?:src|href)="(/[^"]*)"', html)
    seen = set()
    while queue:
        url = queue.pop()
        if url in seen:
            continue
        seen.add(url)
        r = client.get(url)
        assert r.status_code == 200, url
        if not url.endswith(".js"):
            continue
        for match in IMPORT.finditer(r.text):
            spec = match.group(1) or match.group(2)
            if spec in imports:
                target = imports[spec]
            elif any(spec.startswith(prefix) for prefix in imports if prefix.endswith("/")):
                prefix = next(p for p in imports if p.endswith("/") and spec.startswith(p))
                target = imports[prefix] + spec[len(prefix):]
            else:
                assert spec.startswith("."), f"{url} imports {spec!r}: neither relative nor in the import map"
                target = urljoin(url, spec)
            queue.append(target)
    assert "/static/three/build/three.core.js" in seen and "/static/playground/editor.js" in seen
    assert (ROOT / "service" / "static" / "three" / "LICENSE").read_text().startswith("The MIT License")


def test_config_lists_the_examples_and_the_limits(client):
    config = client.get("/playground/config.json").json()
    stems = sorted(p.stem for p in (ROOT / "openapi" / "examples").glob("*.json"))
    assert [e["name"] for e in config["examples"]] == stems
    assert all("scene" in e["request"] and "format" not in e["request"] for e in config["examples"])
    assert config["max_resolution"] == 64
    assert config["formats"] == ["glb", "gltf", "obj", "stl", "ply", "off", "3mf"]
    assert config["default_example"] in stems and config["api_key_required"] is False
    assert config["start_resolution"] <= config["max_resolution"]
