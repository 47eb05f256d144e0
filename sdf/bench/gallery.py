"""The gallery's scenes: every example of openapi/examples/ and the large skeletal scenes.

The large skeletal scenes are the sizes a skeleton's cost used to grow with: a Bézier helix of
the contract's most control points, a long Catmull-Rom random walk with a varying radius, a
long polyline and a blend of many segments. They are generated here from fixed seeds, so every
run meshes the same scenes; ``write_scenes`` puts each, with the sphere they are compared to,
into a folder as a benchmark request file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[2] / "openapi" / "examples"
SPHERE = {"scene": {"type": "sphere", "radius": 1.0}, "bounds": {"min": [-1.1] * 3, "max": [1.1] * 3}}
MAX_BEZIER_POINTS = 64


def _walk(count: int, step: float, seed: int) -> np.ndarray:
    """A random walk of ``count`` points, ``step`` apart, folded back into [−1, 1]³."""
    rng = np.random.default_rng(seed)
    points = [np.zeros(3)]
    direction = np.array([1.0, 0.0, 0.0])
    for _ in range(count - 1):
        direction = direction + 0.8 * rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        nxt = points[-1] + step * direction
        outside = np.abs(nxt) > 1.0
        direction[outside] *= -1
        points.append(np.clip(nxt, -1.0, 1.0))
    return np.round(np.array(points), 6)


def bezier_helix() -> dict:
    """64 control points on a helix (three turns), radius 0.08."""
    t = np.linspace(0.0, 6 * math.pi, MAX_BEZIER_POINTS)
    points = np.stack([0.8 * np.cos(t), 0.8 * np.sin(t), t / (3 * math.pi) - 1.0], axis=1)
    return {"type": "skeleton", "shape": "bezier", "points": np.round(points, 6).tolist(), "radius": 0.08}


def catmull_rom_walk() -> dict:
    """120 points of a random walk through Catmull-Rom spans, radius varying 0.04–0.1."""
    points = _walk(120, 0.15, seed=17)
    radius = np.round(0.07 + 0.03 * np.sin(np.arange(120) * 0.3), 6)
    return {"type": "skeleton", "shape": "catmull_rom", "points": points.tolist(), "radius": radius.tolist()}


def long_polyline() -> dict:
    """300 points of a random walk as a polyline, radius 0.05."""
    return {"type": "skeleton", "shape": "polyline", "points": _walk(300, 0.08, seed=3).tolist(),
            "radius": 0.05}


def segment_blend() -> dict:
    """A blend of 60 segment skeletons (the steps of a random walk), radius 0.08."""
    walk = _walk(61, 0.2, seed=60)
    children = [{"type": "skeleton", "shape": "segment", "points": [a.tolist(), b.tolist()], "radius": 0.08}
                for a, b in zip(walk[:-1], walk[1:])]
    return {"type": "blend", "children": children}


LARGE = {"bezier_helix_64": bezier_helix, "catmull_rom_walk_120": catmull_rom_walk,
         "polyline_300": long_polyline, "segment_blend_60": segment_blend}


def write_scenes(folder: Path, resolution: int) -> list[Path]:
    """The sphere, every example and every large skeletal scene as request files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    requests = {"sphere": dict(SPHERE)}
    for path in sorted(EXAMPLES.glob("*.json")):
        example = json.loads(path.read_text())
        requests[path.stem] = {"scene": example["scene"], **({"bounds": example["bounds"]}
                                                             if "bounds" in example else {})}
    for name, make in LARGE.items():
        requests[name] = {"scene": make()}
    paths = []
    for name, request in requests.items():
        path = folder / f"{name}.json"
        path.write_text(json.dumps(request | {"resolution": resolution}))
        paths.append(path)
    return paths


# --- timing: one scene per child process ---------------------------------------------------------


def run_gallery_case(case: dict) -> dict:
    """Meshes one scene: the first run on a freshly loaded node (so its one-off costs, such as a
    skeleton's segment index, count) and then ``repeat`` runs on that node; seconds and counts."""
    import statistics
    import time

    import sdf

    request = json.loads(Path(case["scene_path"]).read_text())
    bounds, resolution = request.get("bounds"), int(case["resolution"])
    sdf.mesh(sdf.load(SPHERE["scene"]), 16)  # imports only: the scene's own caches stay cold
    started = time.perf_counter()
    node = sdf.load(request["scene"])
    mesh = sdf.mesh(node, resolution, bounds)
    first = time.perf_counter() - started
    seconds = []
    for _ in range(int(case["repeat"])):
        mesh = None
        started = time.perf_counter()
        mesh = sdf.mesh(node, resolution, bounds)
        seconds.append(time.perf_counter() - started)
    return {"first": first, "seconds": seconds, "median": statistics.median(seconds),
            "triangles": len(mesh.faces)}


def gallery_child() -> int:
    """Entry point of a gallery case's child process: the case on stdin, the result on stdout."""
    import sys

    sys.stdout.write("\n" + json.dumps(run_gallery_case(json.loads(sys.stdin.read()))) + "\n")
    return 0


def gallery_table(rows: list[dict]) -> str:
    """Markdown: per scene and resolution, seconds (first and median) and the ratio to the sphere."""
    lines = ["| scene | res | first s | median s | × sphere | triangles |", "| --- | --- | --- | --- | --- | --- |"]
    sphere = {r["resolution"]: r for r in rows if r["scene"] == "sphere" and "median" in r}
    for r in rows:
        head = f"| {r['scene']} | {r['resolution']} |"
        if "median" not in r:
            lines.append(f"{head} failed: {r.get('error', '?')} | — | — | — |")
            continue
        base = sphere.get(r["resolution"])
        ratio = f"{r['median'] / base['median']:.1f}" if base else "—"
        lines.append(f"{head} {r['first']:.3f} | {r['median']:.3f} | {ratio} | {r['triangles']:,} |")
    return "\n".join(lines)
