"""The compiled kernels' cache: an image whose sources are read-only loads its kernels from the
seed compiled at build time instead of compiling them (sdf/jit.py, the Dockerfile's warm step)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sdf import jit

ROOT = Path(__file__).resolve().parents[1]
REPORT = "from sdf.warm import warm; from sdf.jit import cache_stats; import json; warm(); print(json.dumps(cache_stats()))"


def _run(env: dict) -> dict:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "SDF_JIT"))}
    out = subprocess.run([sys.executable, "-c", REPORT], env={**clean, **env}, cwd=ROOT,
                         capture_output=True, text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_read_only_sources_move_the_cache_to_the_temp_dir(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(jit.os, "access", lambda path, mode: False)
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path))
    target = jit._cache_dir()
    assert target == tmp_path / f"sdf-numba-{os.getuid()}"
    assert os.environ["NUMBA_CACHE_DIR"] == str(target)


def test_seed_fills_only_an_empty_cache(monkeypatch, tmp_path):
    seed, target = tmp_path / "seed", tmp_path / "cache"
    (seed / "sdf_mesh").mkdir(parents=True)
    (seed / "sdf_mesh" / "k.nbi").write_bytes(b"index")
    monkeypatch.setenv("SDF_JIT_SEED", str(seed))
    jit._seed(target)
    assert (target / "sdf_mesh" / "k.nbi").read_bytes() == b"index"
    (seed / "sdf_mesh" / "k.nbi").write_bytes(b"newer")
    jit._seed(target)  # a cache already there is numba's own: never overwritten
    assert (target / "sdf_mesh" / "k.nbi").read_bytes() == b"index"


@pytest.mark.skipif(not jit.ENABLED, reason="numba not installed or SDF_JIT=0")
def test_kernels_load_from_the_seed_instead_of_compiling(tmp_path):
    seed = tmp_path / "seed"
    built = _run({"NUMBA_CACHE_DIR": str(seed)})  # the image's build step
    assert built["kernels"] > 0 and built["hits"] + built["misses"] > 0
    started = _run({"NUMBA_CACHE_DIR": str(tmp_path / "run"), "SDF_JIT_SEED": str(seed)})
    assert started["misses"] == 0 and started["hits"] > 0, started


def test_off_switch_runs_the_numpy_references():
    assert _run({"SDF_JIT": "0"}) == {"kernels": 0, "hits": 0, "misses": 0}
