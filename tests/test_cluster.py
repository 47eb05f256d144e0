"""Meshing on a Dask cluster (2 worker processes on loopback) gives the local mesh, bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.mesh.cluster import dask_executor

pytest.importorskip("distributed")
ROOT = Path(__file__).resolve().parents[1]
BENCH = DEFAULT_SCENES
SCENES = [p for p in (BENCH / "S2_csg.json", BENCH / "S3_blobs.json", BENCH / "S5_capsules.json") if p.exists()]


def _request(path: Path) -> dict:
    return json.loads(path.read_text())


def assert_identical(local: sdf.Mesh, remote: sdf.Mesh) -> None:
    for name in ("vertices", "faces", "normals"):
        a, b = getattr(local, name), getattr(remote, name)
        assert a.shape == b.shape and np.array_equal(a, b), f"{name} differ"


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_cluster_mesh_equals_local_mesh(dask_cluster, dask_tasks_executed, path):
    request = _request(path)
    node = sdf.load(request["scene"])
    local = sdf.mesh(node, 64, request["bounds"])
    before = dask_tasks_executed(dask_cluster)
    with dask_executor(dask_cluster.scheduler_address) as pool:
        remote = sdf.mesh(node, 64, request["bounds"], executor=pool)
    assert dask_tasks_executed(dask_cluster) > before, "no region ran on the cluster"
    assert len(local.faces) > 1000
    assert_identical(local, remote)


def test_cluster_dual_mesh_equals_local_dual_mesh(dask_cluster, dask_tasks_executed):
    """extractor="dual": the blocks' crossing cells come from the cluster, the dual pass runs here."""
    request = _request(BENCH / "S2_csg.json")
    node = sdf.load(request["scene"])
    local = sdf.mesh(node, 40, request["bounds"], extractor="dual")
    before = dask_tasks_executed(dask_cluster)
    with dask_executor(dask_cluster.scheduler_address) as pool:
        remote = sdf.mesh(node, 40, request["bounds"], extractor="dual", executor=pool)
    assert dask_tasks_executed(dask_cluster) > before, "no block ran on the cluster"
    assert len(local.faces) > 1.5 * len(sdf.mesh(node, 40, request["bounds"]).faces)  # dual's: about twice
    assert_identical(local, remote)


def test_cluster_workers_import_this_checkout(dask_cluster):
    from distributed import Client

    with Client(dask_cluster.scheduler_address, set_as_default=False) as client:
        files = client.run(lambda: __import__("sdf").__file__)
    assert set(files.values()) == {sdf.__file__}


def test_unreachable_scheduler_names_the_address():
    with pytest.raises(ConnectionError, match="127.0.0.1:9"), dask_executor("tcp://127.0.0.1:9", timeout_s=1):
        pass


def test_command_line_meshes_on_the_cluster(dask_cluster, tmp_path):
    scene = tmp_path / "torus.json"
    scene.write_text(json.dumps({"type": "torus", "major_radius": 1, "minor_radius": 0.3}))
    out = {}
    for where, extra in (("local", []), ("cluster", ["--dask", dask_cluster.scheduler_address])):
        out[where] = tmp_path / f"{where}.stl"
        subprocess.run([sys.executable, "-m", "sdf", "mesh", str(scene), "-r", "48", "-q", "-o", str(out[where]),
                        *extra], cwd=ROOT, check=True, timeout=120)
    assert out["local"].read_bytes() == out["cluster"].read_bytes()
