"""With SDF_DASK_SCHEDULER: large meshes run on the cluster (same bytes as local), small ones stay local."""

from __future__ import annotations

import httpx
import pytest
from svc_helpers import free_port, poll_job, run_server

import sdf
from sdf.mesh import MeshSettings
from sdf.mesh import cluster as mesh_cluster
from service import cluster

pytest.importorskip("distributed")
TORUS = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}


def test_large_meshes_run_on_the_cluster_small_ones_locally(dask_cluster, dask_tasks_executed):
    env = {"SDF_DASK_SCHEDULER": dask_cluster.scheduler_address, "SDF_DASK_MIN_RESOLUTION": "64"}
    expected = sdf.mesh(sdf.load(TORUS), 64).export("stl")
    with run_server(env) as (base, _):
        before = dask_tasks_executed(dask_cluster)
        small = httpx.post(base + "/v1/mesh", json={"scene": TORUS, "resolution": 40, "format": "stl"}, timeout=60)
        assert small.status_code == 200
        assert dask_tasks_executed(dask_cluster) == before, "a mesh below SDF_DASK_MIN_RESOLUTION used the cluster"
        large = httpx.post(base + "/v1/mesh", json={"scene": TORUS, "resolution": 64, "format": "stl"}, timeout=60)
        assert large.status_code == 200, large.text
        assert dask_tasks_executed(dask_cluster) > before, "the mesh did not run on the cluster"
        assert large.content == expected
        job = httpx.post(base + "/v1/jobs", json={"scene": {**TORUS, "minor_radius": 0.25}, "resolution": 72},
                         timeout=30).headers["location"]
        status = poll_job(base, job)
        assert status["status"] == "done", status


def test_dual_meshes_on_the_cluster_equal_local_ones(dask_cluster, dask_tasks_executed):
    box = {"type": "box", "size": [1.0, 0.8, 0.6], "center": [0.013, -0.021, 0.037]}
    expected = sdf.mesh(sdf.load(box), 64, extractor="dual").export("stl")
    env = {"SDF_DASK_SCHEDULER": dask_cluster.scheduler_address, "SDF_DASK_MIN_RESOLUTION": "64"}
    with run_server(env) as (base, _):
        before = dask_tasks_executed(dask_cluster)
        r = httpx.post(base + "/v1/mesh", json={"scene": box, "resolution": 64, "format": "stl", "extractor": "dual"},
                       timeout=120)
        assert r.status_code == 200, r.text
        assert dask_tasks_executed(dask_cluster) > before, "the dual mesh's blocks did not run on the cluster"
        assert r.content == expected


def test_an_unreachable_cluster_falls_back_to_local_meshing(monkeypatch, caplog):
    monkeypatch.setattr(mesh_cluster, "CONNECT_TIMEOUT_S", 0.5)
    node = sdf.load(TORUS)
    address = f"tcp://127.0.0.1:{free_port()}"
    mesh, _ = cluster.mesh_field(node, MeshSettings(resolution=32), scheduler=address)
    assert "meshing locally" in caplog.text and address in caplog.text
    assert mesh.faces.tobytes() == sdf.mesh(node, 32).faces.tobytes()
