"""Bytes and encode time of each glTF compression mode against gltfpack, on the benchmark scenes.

Run from the repository root: ``python tests/bench_gltf_compress.py [--resolution 256] [--repeat 3]
[--scenes S1 S3]`` (gltfpack from ``npm ci --prefix tests/js``). Meshes each benchmark scene
(sdf/bench/scenes) once, then, on the same mesh in the same run: our export with each
``compression`` (best of ``--repeat``), and gltfpack ``-c`` / ``-cc`` on our uncompressed GLB
(best of ``--repeat``, timed as a whole process: node's start-up, about 0.05 s, included).
Prints a Markdown table. Not a test (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchkit import best_of  # noqa: E402

import sdf  # noqa: E402
from sdf.bench import DEFAULT_SCENES  # noqa: E402
from sdf.io.export import export  # noqa: E402

GLTFPACK = ROOT / "tests" / "js" / "node_modules" / ".bin" / "gltfpack"
MODES = ("none", "quantize", "meshopt", "draco")


def gltfpack(source: Path, flag: str, repeat: int) -> tuple[float, int]:
    target = source.with_name(f"{source.stem}{flag}.glb")
    seconds, _ = best_of(repeat, lambda: subprocess.run(
        [str(GLTFPACK), "-i", str(source), "-o", str(target), flag], check=True, capture_output=True))
    return seconds, target.stat().st_size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scenes", nargs="*", help="name prefixes (S1 … S5); default all")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-gltf-") as folder:
        for path in sorted(DEFAULT_SCENES.glob("S*.json")):
            if args.scenes and not any(path.name.startswith(s) for s in args.scenes):
                continue
            case = json.loads(path.read_text())
            bounds = case.get("bounds")
            mesh = sdf.mesh(sdf.load(case["scene"]), resolution=args.resolution,
                            bounds=None if bounds is None else (bounds["min"], bounds["max"]))
            row = {"scene": path.stem, "triangles": len(mesh.faces)}
            for mode in MODES:
                seconds, data = best_of(args.repeat, lambda: export(mesh, "glb", mode))
                row[mode] = (seconds, len(data))
                if mode == "none":
                    source = Path(folder) / f"{path.stem}.glb"
                    source.write_bytes(data)
            if GLTFPACK.exists():
                row["-c"] = gltfpack(source, "-c", args.repeat)
                row["-cc"] = gltfpack(source, "-cc", args.repeat)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    columns = list(MODES) + (["-c", "-cc"] if GLTFPACK.exists() else [])
    print(f"resolution {args.resolution}, best of {args.repeat}; MB (s)")
    print("| scene | triangles | " + " | ".join(c if c in MODES else f"gltfpack {c}" for c in columns)
          + " | meshopt / gltfpack -cc | meshopt s per M triangles |")
    print("|" + "---|" * (len(columns) + 4))
    for row in rows:
        cells = [f"{row[c][1] / 1e6:.3f} ({row[c][0]:.3f})" for c in columns]
        ratio = f"{row['meshopt'][1] / row['-cc'][1]:.3f}" if "-cc" in row else "-"
        per = row["meshopt"][0] / (row["triangles"] / 1e6)
        print(f"| {row['scene']} | {row['triangles']:,} | " + " | ".join(cells) + f" | {ratio} | {per:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
