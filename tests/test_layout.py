"""The layout's promises: imports point one way between the stages, and MeshSettings is the one
documented, checked, shippable object behind ``sdf.mesh``."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import pickle
from pathlib import Path

import numpy as np
import pytest

import sdf
from sdf.mesh import MeshSettings, mesh_with

ROOT = Path(__file__).resolve().parents[1]
# Each stage and what it may import at module level (call-time imports inside functions are the
# sugar methods and sdf.mesh's post-processing step, documented where they are made).
ALLOWED = {
    "sdf.errors": set(),
    "sdf.nodes": set(),
    "sdf.eval": {"sdf.nodes", "sdf.errors"},
    "sdf.scene": {"sdf.nodes", "sdf.errors", "sdf.eval"},
    "sdf.mesh": {"sdf.nodes", "sdf.errors", "sdf.eval"},
    "sdf.io": {"sdf.nodes", "sdf.errors", "sdf.eval", "sdf.mesh"},  # trace.py draws the field itself
    "sdf.verify": {"sdf.nodes", "sdf.errors", "sdf.eval", "sdf.mesh"},
    "sdf.post": {"sdf.eval", "sdf.mesh"},
}


def _stage(module: str) -> str | None:
    return next((s for s in ALLOWED if module == s or module.startswith(s + ".")), None)


def _module_level_imports(path: Path) -> set[str]:
    """sdf modules imported at module level (not inside functions, not under TYPE_CHECKING)."""
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node) if not isinstance(node, (ast.FunctionDef, ast.ClassDef)) else ():
            if isinstance(sub, ast.ImportFrom) and sub.module and sub.level == 0:
                found.add(sub.module)
                found.update(f"{sub.module}.{a.name}" for a in sub.names if sub.module == "sdf")
            elif isinstance(sub, ast.Import):
                found.update(a.name for a in sub.names)
    return {m for m in found if m == "sdf" or m.startswith(("sdf.", "service"))}


def _modules(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


def test_stages_import_one_way():
    wrong = []
    for module, path in _modules("sdf"):
        stage = _stage(module)
        for imported in _module_level_imports(path):
            if imported.startswith("service"):
                wrong.append(f"{module} imports the service ({imported})")
            target = _stage(imported)
            if stage is None or target is None or target == stage:
                continue
            if target not in ALLOWED[stage]:
                wrong.append(f"{module} ({stage}) imports {imported} ({target})")
    assert not wrong, "imports against the stage order:\n" + "\n".join(wrong)


def test_the_check_sees_a_wrong_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from sdf.mesh.grid import Grid\nfrom sdf import nodes\n"
                   "def f():\n    from sdf.io import export\n")
    assert _module_level_imports(bad) == {"sdf.mesh.grid", "sdf", "sdf.nodes"}
    assert _stage("sdf.mesh.grid") not in ALLOWED["sdf.eval"]


def test_every_setting_is_documented_beside_its_field():
    source = inspect.getsource(MeshSettings)
    lines = source.splitlines()
    for field in dataclasses.fields(MeshSettings):
        at = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{field.name}:"))
        assert lines[at - 1].strip().startswith("#"), f"MeshSettings.{field.name} has no comment above it"


@pytest.mark.parametrize(("options", "named"), [
    ({"resolution": 1}, "resolution"), ({"resolution": 2.5}, "resolution"),
    ({"method": "marching"}, "method"), ({"booleans": "crisp"}, "booleans"),
    ({"decimate": 0}, "decimate"), ({"decimate": 1.5}, "decimate"), ({"smooth": -1}, "smooth"),
    ({"smooth": True}, "smooth"), ({"bounds": {"min": [0, 0, 0], "max": [1, 0, 1]}}, "bounds"),
    ({"bounds": ([0, 0], [1, 1])}, "bounds"), ({"bounds": ([0, 0, 0], [1, 1, float("inf")])}, "bounds"),
])
def test_bad_settings_are_refused_naming_the_value(options, named):
    with pytest.raises(ValueError, match=named):
        MeshSettings(**options)
    with pytest.raises(ValueError, match=named):
        sdf.mesh(sdf.load({"type": "sphere", "radius": 1}), **{"resolution": 16, **options})


def test_settings_are_frozen_normalised_and_ship_to_a_worker():
    settings = MeshSettings(resolution=np.int64(24), bounds={"min": [-1, -1, -1], "max": [1, 1, 1]},
                            decimate=0.5)
    assert settings.resolution == 24 and type(settings.resolution) is int
    assert settings.bounds == ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.resolution = 32
    assert pickle.loads(pickle.dumps(settings)) == settings
    assert hash(settings) == hash(MeshSettings(resolution=24, bounds=([-1, -1, -1], [1, 1, 1]), decimate=0.5))


def test_the_keyword_form_is_the_settings_form():
    node = sdf.load({"type": "difference", "children": [{"type": "box", "size": [2, 2, 2]},
                                                        {"type": "sphere", "radius": 1.2}]})
    for options in ({}, {"booleans": "exact"}, {"decimate": 0.5}, {"method": "dense", "smooth": 2}):
        a = sdf.mesh(node, 24, **options)
        b = mesh_with(node, MeshSettings(resolution=24, **options))
        assert a.faces.tobytes() == b.faces.tobytes() and a.vertices.tobytes() == b.vertices.tobytes()
    assert len(sdf.mesh(node, 24, decimate=0.5).faces) < len(sdf.mesh(node, 24).faces)


def test_extraction_is_reported_before_post_processing():
    calls = []
    node = sdf.load({"type": "sphere", "radius": 1})
    mesh_with(node, MeshSettings(resolution=16, smooth=2), on_extracted=lambda: calls.append(1))
    assert calls == [1]
