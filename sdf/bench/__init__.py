"""The benchmark: ``python -m sdf bench`` — the five benchmark scenes, sparse against dense and peers.

Every case (scene × resolution × method) runs in a fresh Python process, so its peak memory is its
own: the child meshes once at 16³ to import and warm everything, notes its resident set, then
meshes ``--repeat`` times and reports the median seconds and its peak RSS (``ru_maxrss``). With
``--peer-python`` (or ``SDF_PEER_PYTHON``) naming the python of an environment where fogleman/sdf
(``sdfcad`` on PyPI) is installed, ``tests/peers/fogleman_scenes.py`` meshes the same scene on the
same grid in that environment, in the same run, and the table gets the ratio to it; a second
peer row, "fogleman fused", meshes each scene's hand-fused numpy function
(``tests/peers/fused_scenes.py``: what a user who optimises fogleman/sdf by hand writes) with the
same ``generate`` on the same grid. ``--gallery`` times every example scene and the large skeletal
scenes (``sdf.bench.gallery``) against a sphere instead.

    python -m sdf bench [--resolutions 128,256,512] [--repeat 3] [--only S1,S5] [--no-dense]
                        [--peer-python /tmp/peer-venv/bin/python] [--json results.json]

Timings are whole ``sdf.mesh`` calls (sampling, extraction, welding and field normals); the
peer's are whole ``generate`` calls (a triangle soup: no welding, no normals).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DEFAULT_SCENES = Path(__file__).resolve().parent / "scenes"  # shipped with the package
PEER_SCRIPT = REPO / "tests" / "peers" / "fogleman_scenes.py"
METHODS = ("sparse", "dense")
WARMUP_RESOLUTION = 16
COLUMNS = ("scene", "res", "method", "median s", "runs", "samples", "primitive evals", "triangles",
           "peak RSS MiB", "Δ RSS MiB", "dense / this", "fogleman / this", "fused / this")
PEERS = ("fogleman/sdf", "fogleman fused")


# --- one case, in a child process ----------------------------------------------------------------


def _rss_mib() -> float:
    """The current resident set of this process (MiB), from /proc where there is one."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return _peak_mib()


def _peak_mib() -> float:
    """Peak RSS of this process plus, as if they all peaked at once, each worker process's peak
    (an upper bound: forked workers share the parent's pages, and both figures count them)."""
    from sdf.mesh.sparse import worker_count

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * worker_count()
    return (own + workers) / (1024 * 1024 if sys.platform == "darwin" else 1024)  # bytes on macOS


def run_case(case: dict) -> dict:
    """Meshes one scene ``case["repeat"]`` times in this process: seconds, counts, memory."""
    import numpy as np

    import sdf
    from sdf.eval.prune import primitive_count
    from sdf.mesh.grid import make_grid, mesh_bounds
    from sdf.mesh.sparse import SparseStats

    request = json.loads(Path(case["scene_path"]).read_text())
    node = sdf.load(request["scene"])
    bounds = request.get("bounds")
    method, resolution = case["method"], int(case["resolution"])
    dtype = np.dtype(case.get("dtype", "float64")).type
    sdf.mesh(node, WARMUP_RESOLUTION, bounds, method=method, dtype=dtype)  # imports, caches
    baseline = _rss_mib()
    seconds, stats, mesh = [], None, None
    for _ in range(int(case["repeat"])):
        mesh = stats = None  # let the previous run's mesh go before the next one starts
        stats = SparseStats()
        started = time.perf_counter()
        mesh = sdf.mesh(node, resolution, bounds, method=method, dtype=dtype, stats=stats)
        seconds.append(time.perf_counter() - started)
    grid = make_grid(*mesh_bounds(node, resolution, bounds), resolution)
    if method == "dense":
        samples = math.prod(grid.samples)
        primitives = samples * primitive_count(node)
    else:
        samples, primitives = stats.samples, stats.primitive_evaluations
    return {"seconds": seconds, "median": statistics.median(seconds), "samples": samples,
            "primitive_evaluations": primitives, "triangles": len(mesh.faces),
            "vertices": len(mesh.vertices), "peak_rss_mib": _peak_mib(),
            "delta_rss_mib": _peak_mib() - baseline,
            "grid": {"origin": list(grid.origin), "step": grid.step, "samples": list(grid.samples)},
            "stats": None if method == "dense" else {
                "interval_boxes": stats.interval_boxes, "leaves": stats.leaves,
                "levels": list(stats.levels),
                "dense_primitive_evaluations": stats.dense_primitive_evaluations}}


def _child() -> int:
    """Entry point of a case's child process: the case as JSON on stdin, the result on stdout."""
    case = json.loads(sys.stdin.read())
    result = run_case(case)
    sys.stdout.write("\n" + json.dumps(result) + "\n")
    return 0


def _last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise ValueError("no JSON result in the output")


def _spawn(cmd: list[str], stdin: str, env: dict, timeout: float | None) -> dict:
    """Runs a child; its JSON result, or {"error": ...} when it failed or ran out of time."""
    try:
        done = subprocess.run(cmd, check=False, input=stdin, capture_output=True, text=True, env=env,
                              timeout=timeout, cwd=str(REPO))
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s"}
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or [f"exit {done.returncode}"]
        return {"error": tail[0][:200]}
    try:
        return _last_json(done.stdout)
    except ValueError as exc:
        return {"error": str(exc)}


def _ours(case: dict, timeout: float | None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    code = "import sys; from sdf.bench import _child; sys.exit(_child())"
    return _spawn([sys.executable, "-c", code], json.dumps(case), env, timeout)


def _peer(python: str, script: Path, scene_path: Path, resolution: int, repeat: int,
          grid: dict | None, timeout: float | None, fused: bool = False) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    cmd = [python, str(script), str(scene_path), "--resolution", str(resolution),
           "--repeat", str(repeat)] + (["--fused"] if fused else [])
    if grid is not None:  # our grid, so both sample exactly the same points
        cmd += ["--origin=" + ",".join(repr(v) for v in grid["origin"]), f"--step={grid['step']!r}",
                "--samples=" + ",".join(str(v) for v in grid["samples"])]
    return _spawn(cmd, "", env, timeout)


# --- the table -----------------------------------------------------------------------------------


def _millions(value) -> str:
    return "—" if value is None else f"{value / 1e6:.2f} M"


def _ratio(num: dict | None, den: dict) -> str:
    if not num or "median" not in num or "median" not in den or den["median"] <= 0:
        return "—"
    return f"{num['median'] / den['median']:.2f}×"


def table(results: list[dict]) -> str:
    """The Markdown table of ``results`` (rows as run_benchmark returns them)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + " --- |" * len(COLUMNS)]
    by_key = {(r["scene"], r["resolution"], r["method"]): r for r in results}
    for r in results:
        dense = by_key.get((r["scene"], r["resolution"], "dense"))
        peer = by_key.get((r["scene"], r["resolution"], "fogleman/sdf"))
        fused = by_key.get((r["scene"], r["resolution"], "fogleman fused"))
        head = [r["scene"], str(r["resolution"]), r["method"]]
        if "median" not in r:
            note = r.get("skipped") or f"failed: {r.get('error', '?')}"
            lines.append("| " + " | ".join(head + [note] + ["—"] * (len(COLUMNS) - 4)) + " |")
            continue
        is_peer = r["method"] in PEERS
        cells = head + [
            f"{r['median']:.3f}", str(len(r["seconds"])), _millions(r.get("samples")),
            _millions(r.get("primitive_evaluations")), f"{r['triangles']:,}",
            f"{r['peak_rss_mib']:.0f}", f"{r['delta_rss_mib']:.0f}",
            "—" if is_peer else _ratio(dense, r), "—" if is_peer else _ratio(peer, r),
            "—" if is_peer else _ratio(fused, r)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _revision() -> str | None:
    """The repository's commit, with "+changes" when sdf/ differs from it (None outside git)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], check=False, cwd=str(REPO),
                              capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "sdf"], check=False,
                               cwd=str(REPO), capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def _header(meta: dict) -> str:
    def load(values) -> str:
        return ", ".join(f"{x:.2f}" for x in values)

    notes = [
        (f"Machine: {meta['cpus']} CPUs, {meta['platform']}; Python {meta['python']}, "
         f"numpy {meta['numpy']}; dtype {meta['dtype']}; code {meta.get('revision') or '?'}."),
        (f"Load average (1, 5, 15 min): {load(meta['load_start'])} at the start, "
         f"{load(meta['load_end'])} at the end; {meta['wall_s']:.0f} s in all."),
        ("median s: median of `runs` whole meshing calls (ours: `sdf.mesh` with welding and "
         "normals; fogleman/sdf: `generate`, a triangle soup)."),
        ("samples: grid samples evaluated (ours: the normals' gradient evaluations not counted; fogleman: "
         "every point passed to its field); primitive evals: Σ samples × primitives in the "
         "(pruned) tree."),
        ("peak RSS: `ru_maxrss` of the fresh child process of each case, plus its worker processes' "
         "peak times their number (an upper bound); Δ RSS: the peak less "
         f"the child's resident set after imports and a warm-up mesh at {WARMUP_RESOLUTION}³."),
        ("dense / this, fogleman / this, fused / this: their median seconds over this row's (> 1: this "
         "row is faster); fused: fogleman's `generate` given the scene as one hand-fused numpy function."),
    ]
    if meta.get("skips"):
        notes.append("Skipped: " + "; ".join(meta["skips"]) + ".")
    return "\n".join(f"- {n}" for n in notes)


# --- the command ---------------------------------------------------------------------------------


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}")
    if not values or min(values) < 2:
        raise argparse.ArgumentTypeError("resolutions must be integers ≥ 2")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sdf bench", description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=Path, default=DEFAULT_SCENES,
                   help="folder of /v1/mesh request bodies (default: the five in sdf/bench/scenes)")
    p.add_argument("--only", default="", help="comma-separated scene names or prefixes (S1,S5_capsules)")
    p.add_argument("--resolutions", type=_int_list, default=None,
                   help="cells along the longest side, comma-separated (default 128,256,512; "
                        "256 with --gallery)")
    p.add_argument("--gallery", action="store_true",
                   help="time every example scene and the large skeletal scenes against a sphere")
    p.add_argument("--repeat", type=int, default=3, help="runs per case; the median is reported")
    p.add_argument("--no-dense", action="store_true", help="skip the dense method")
    p.add_argument("--dense-max", type=int, default=256,
                   help="skip dense above this resolution (default 256; it is O(n³))")
    p.add_argument("--dense-repeat", type=int, help="runs per dense case (default: --repeat)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--peer-python", default=os.environ.get("SDF_PEER_PYTHON"),
                   help="python of an environment with sdfcad (fogleman/sdf); env SDF_PEER_PYTHON")
    p.add_argument("--peer-script", type=Path, default=PEER_SCRIPT)
    p.add_argument("--peer-max", type=int, default=256, help="skip the peer above this resolution")
    p.add_argument("--peer-repeat", type=int, help="runs per peer case (default: --repeat)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per case before giving up")
    p.add_argument("--json", type=Path, help="also write the raw results to this file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    return p


def _scene_files(folder: Path, only: str) -> list[Path]:
    if not folder.is_dir():
        raise ValueError(f"no scene folder {folder} (give --scenes DIR)")
    files = sorted(folder.glob("*.json"))
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    if wanted:
        files = [f for f in files if any(f.stem.startswith(w) for w in wanted)]
    if not files:
        raise ValueError(f"no scene in {folder} matches {only or '*.json'!r}")
    return files


def run_benchmark(args) -> tuple[list[dict], dict]:
    """Every case of ``args``: (rows, meta) — rows in table order, each a dict."""
    import numpy as np

    files = _scene_files(args.scenes, args.only)
    peer = args.peer_python
    if peer and not args.peer_script.is_file():
        raise ValueError(f"no peer script {args.peer_script} (give --peer-script PATH)")
    say = (lambda *_: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    meta = {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "dtype": args.dtype, "repeat": args.repeat,
            "resolutions": args.resolutions, "scenes": [f.stem for f in files], "peer_python": peer,
            "load_start": list(os.getloadavg()), "skips": [], "revision": _revision()}
    if args.no_dense:
        meta["skips"].append("dense (--no-dense)")
    elif any(r > args.dense_max for r in args.resolutions):
        meta["skips"].append(f"dense above {args.dense_max}³ (--dense-max)")
    if peer and any(r > args.peer_max for r in args.resolutions):
        meta["skips"].append(f"fogleman/sdf above {args.peer_max}³ (--peer-max)")
    started = time.perf_counter()
    rows = []
    for path in files:
        for resolution in args.resolutions:
            grid = None
            for method in METHODS:
                row = {"scene": path.stem, "resolution": resolution, "method": method}
                if method == "dense" and (args.no_dense or resolution > args.dense_max):
                    if not args.no_dense:
                        rows.append(row | {"skipped": "skipped"})
                    continue
                repeat = args.dense_repeat or args.repeat if method == "dense" else args.repeat
                case = {"scene_path": str(path.resolve()), "resolution": resolution,
                        "method": method, "repeat": repeat, "dtype": args.dtype}
                row |= _ours(case, args.timeout) | {"load": list(os.getloadavg())}
                grid = grid or row.get("grid")
                rows.append(row)
                say(_progress(row))
            for name in PEERS if peer else ():
                row = {"scene": path.stem, "resolution": resolution, "method": name}
                if resolution > args.peer_max:
                    rows.append(row | {"skipped": "skipped"})
                    continue
                row |= _peer(peer, args.peer_script, path.resolve(), resolution,
                             args.peer_repeat or args.repeat, grid, args.timeout,
                             fused=name == "fogleman fused")
                row["load"] = list(os.getloadavg())
                rows.append(row)
                say(_progress(row))
    meta["load_end"] = list(os.getloadavg())
    meta["wall_s"] = time.perf_counter() - started
    return rows, meta


def run_gallery(args) -> list[dict]:
    """Every gallery scene (sdf.bench.gallery) at each resolution, sparse, each in a fresh child."""
    import tempfile

    from sdf.bench.gallery import write_scenes

    say = (lambda *_: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    code = "import sys; from sdf.bench.gallery import gallery_child; sys.exit(gallery_child())"
    rows = []
    with tempfile.TemporaryDirectory(prefix="sdf-gallery-") as folder:
        files = write_scenes(Path(folder), max(args.resolutions))
        files = [files[0]] + _scene_files(Path(folder), args.only)  # the sphere first, always
        for path in dict.fromkeys(files):
            for resolution in args.resolutions:
                case = {"scene_path": str(path), "resolution": resolution, "repeat": args.repeat}
                row = {"scene": path.stem, "resolution": resolution}
                row |= _spawn([sys.executable, "-c", code], json.dumps(case), env, args.timeout)
                rows.append(row | {"load": list(os.getloadavg())})
                say(f"{path.stem} {resolution}³: " + (f"{row['median']:.3f} s (first {row['first']:.3f})"
                                                      if "median" in row else row.get("error", "?")))
    return rows


def _progress(row: dict) -> str:
    what = f"{row['scene']} {row['resolution']}³ {row['method']}"
    if "median" not in row:
        return f"{what}: {row.get('error', 'skipped')}"
    return (f"{what}: {row['median']:.3f} s ({', '.join(f'{s:.2f}' for s in row['seconds'])}), "
            f"{row['triangles']:,} triangles, peak {row['peak_rss_mib']:.0f} MiB")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `python -m sdf bench -- --repeat 1`: argparse.REMAINDER keeps the "--"
        argv = argv[1:]
    args = build_parser().parse_args(argv)
    if args.resolutions is None:
        args.resolutions = [256] if args.gallery else [128, 256, 512]
    if args.repeat < 1 or (args.dense_repeat or 1) < 1 or (args.peer_repeat or 1) < 1:
        print("error: repeats must be ≥ 1", file=sys.stderr)
        return 2
    if args.gallery:
        from sdf.bench.gallery import gallery_table

        started, load = time.perf_counter(), os.getloadavg()
        try:
            rows = run_gallery(args)
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"- Machine: {os.cpu_count()} CPUs; code {_revision() or '?'}; load average "
              f"{load[0]:.2f} → {os.getloadavg()[0]:.2f}; {time.perf_counter() - started:.0f} s in all.")
        print("- first s: load + mesh of a fresh node (one-off costs included); median s: of `--repeat` "
              "meshes of that node; × sphere: median over the sphere's, same run.")
        print()
        print(gallery_table(rows))
        if args.json:
            args.json.write_text(json.dumps({"results": rows}, indent=1) + "\n")
        return 1 if any("error" in r for r in rows) else 0
    try:
        rows, meta = run_benchmark(args)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(_header(meta))
    print()
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps({"meta": meta, "results": rows}, indent=1) + "\n")
    failed = [r for r in rows if "error" in r]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
