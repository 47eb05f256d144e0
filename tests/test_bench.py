"""Smoke test of ``python -m sdf bench``: one small scene, one resolution, one run, no peer."""

from __future__ import annotations

import json

from sdf import bench

SPHERE = {"scene": {"type": "sphere", "radius": 1.0, "center": [0.0, 0.0, 0.0]},
          "bounds": {"min": [-1.1, -1.1, -1.1], "max": [1.1, 1.1, 1.1]}, "resolution": 256}


def test_bench_prints_a_row_per_method(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("SDF_PEER_PYTHON", raising=False)
    (tmp_path / "S1_sphere.json").write_text(json.dumps(SPHERE))
    out_json = tmp_path / "results.json"
    code = bench.main(["--scenes", str(tmp_path), "--resolutions", "32", "--repeat", "1", "-q",
                       "--json", str(out_json)])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(line for line in lines if line.startswith("| scene"))
    assert [c.strip() for c in header.strip("|").split("|")] == list(bench.COLUMNS)
    rows = {cells[2]: cells for cells in ([c.strip() for c in line.strip("|").split("|")]
                                          for line in lines if line.startswith("| S1_sphere"))}
    assert set(rows) == {"sparse", "dense"}
    for cells in rows.values():
        assert cells[1] == "32" and float(cells[3]) > 0 and int(cells[7].replace(",", "")) > 0
    assert rows["sparse"][7] == rows["dense"][7]  # the same mesh, so the same triangle count
    assert rows["dense"][10] == "1.00×" and rows["sparse"][11] == "—"  # no peer given
    results = json.loads(out_json.read_text())["results"]
    assert {r["method"] for r in results} == {"sparse", "dense"}
    assert all(r["peak_rss_mib"] > 0 and r["samples"] > 0 for r in results)


def test_default_scenes_ship_with_the_package():
    assert sorted(p.stem for p in bench.DEFAULT_SCENES.glob("*.json")) == [
        "S1_sphere", "S2_csg", "S3_blobs", "S4_gyroid", "S5_capsules"]
    assert bench.DEFAULT_SCENES.resolve().is_relative_to(bench.REPO)  # inside the repository
    assert (bench.REPO / "sdf" / "bench" / "__init__.py").is_file()
    assert bench.main(["--scenes", str(bench.REPO / "no-such-folder"), "-q"]) == 2


def test_peer_script_matches_our_grid(tmp_path, capsys):
    """Only where a peer environment is named (SDF_PEER_PYTHON): fogleman/sdf on our grid."""
    import os

    import pytest

    peer = os.environ.get("SDF_PEER_PYTHON")
    if not peer:
        pytest.skip("SDF_PEER_PYTHON is not set (a python with sdfcad installed)")
    (tmp_path / "S1_sphere.json").write_text(json.dumps(SPHERE))
    code = bench.main(["--scenes", str(tmp_path), "--resolutions", "32", "--repeat", "1", "-q",
                       "--no-dense", "--peer-python", peer])
    assert code == 0
    rows = [[c.strip() for c in line.strip("|").split("|")]
            for line in capsys.readouterr().out.splitlines() if line.startswith("| S1_sphere")]
    assert [r[2] for r in rows] == ["sparse", "fogleman/sdf", "fogleman fused"]
    assert rows[0][7] == rows[1][7] == rows[2][7]  # a sphere on the same samples: the same triangles
    assert rows[0][11].endswith("×") and rows[0][12].endswith("×")


def test_allocator_pad_is_set_for_this_process_and_its_children(monkeypatch):
    """glibc accepts the top pad, and a child started afterwards sees it in its environment."""
    import subprocess
    import sys

    from sdf import allocator

    monkeypatch.delenv(allocator.ENV, raising=False)
    assert allocator.keep_freed_memory(allocator.TOP_PAD) is sys.platform.startswith("linux")
    child = subprocess.run([sys.executable, "-c", f"import os; print(os.environ['{allocator.ENV}'])"],
                           capture_output=True, text=True, check=True)
    assert int(child.stdout) == allocator.TOP_PAD
    assert allocator.keep_freed_memory() is False  # set already: glibc applied it at start-up


def test_gallery_times_scenes_against_the_sphere(capsys):
    """--gallery: the sphere first, then the chosen gallery scenes, each with its ratio to it."""
    code = bench.main(["--gallery", "--resolutions", "12", "--repeat", "1", "-q",
                       "--only", "segment_blend_60,snowman"])
    assert code == 0
    rows = [[c.strip() for c in line.strip("|").split("|")]
            for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "---" not in line]
    assert [r[0] for r in rows[1:]] == ["sphere", "segment_blend_60", "snowman"]
    assert rows[1][4] == "1.0" and all(float(r[3]) > 0 and float(r[4]) > 0 for r in rows[1:])
