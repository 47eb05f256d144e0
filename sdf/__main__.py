"""The command line: ``python -m sdf mesh|validate|bench``.

``mesh`` accepts a bare scene or a ``/v1/mesh`` request body (its bounds and resolution are the
defaults, flags override them) and shows a progress bar on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

import sdf
from sdf.allocator import keep_freed_memory
from sdf.io.gltf_compress import COMPRESSIONS
from sdf.mesh import METHODS, MeshSettings, mesh_with
from sdf.mesh.cluster import dask_executor
from sdf.mesh.settings import EXTRACTORS

tqdm.monitor_interval = 0  # no monitor thread: a one-thread process may fork the mesher's workers


def _read_request(path: str) -> dict:
    text = sys.stdin.read() if path == "-" else Path(path).read_text()
    data = json.loads(text)
    if isinstance(data, dict) and "scene" in data and "type" not in data:
        return data
    return {"scene": data}


def _mesh(args) -> int:
    request = _read_request(args.scene)
    fmt = args.format or (Path(args.output).suffix.lstrip(".").lower() if args.output else "glb")
    if fmt not in sdf.EXPORTERS:
        raise ValueError(f"unknown format {fmt!r}; use one of {', '.join(sdf.EXPORTERS)}")
    compression = args.compression or request.get("compression", "none")
    if compression != "none" and fmt not in ("glb", "gltf"):  # before meshing, not after
        raise ValueError(f"compression {compression!r} is for glb and gltf, not {fmt}")
    node = sdf.load(request["scene"])
    settings = MeshSettings(
        resolution=args.resolution or request.get("resolution", 128), bounds=request.get("bounds"),
        method=args.method, booleans=request.get("booleans", "field"),
        extractor=args.extractor or request.get("extractor", "marching_cubes"),
        simplify=args.simplify if args.simplify is not None else request.get("simplify", 0.0),
        decimate=args.decimate if args.decimate is not None else request.get("decimate"),
        smooth=args.smooth if args.smooth is not None else request.get("smooth"))
    started = time.perf_counter()
    with tqdm(total=100, unit="%", disable=args.quiet, file=sys.stderr,
              bar_format="{l_bar}{bar}| {elapsed}<{remaining}") as bar:
        def progress(fraction: float) -> None:
            bar.update(round(100 * fraction) - bar.n)

        with dask_executor(args.dask) if args.dask else contextlib.nullcontext() as executor:
            mesh = mesh_with(node, settings, progress=progress, executor=executor)
        progress(1.0)
    data = mesh.export(fmt, compression)
    if args.output:
        Path(args.output).write_bytes(data)
    else:
        sys.stdout.buffer.write(data)
    if not args.quiet:
        print(f"{len(mesh.vertices)} vertices, {len(mesh.faces)} triangles, volume {mesh.volume:.6g}, "
              f"{time.perf_counter() - started:.2f} s", file=sys.stderr)
    return 0


def _validate(args) -> int:
    request = _read_request(args.scene)
    node = sdf.load(request["scene"])
    box = sdf.bounds(node)
    count, depth = sdf.scene.check_size(request["scene"])
    print(json.dumps({"valid": True, "node_count": count, "depth": depth,
                      "bounds": None if box is None else {"min": box[0].tolist(), "max": box[1].tolist()}}))
    return 0


def _warm(args) -> int:
    from sdf.jit import ENABLED
    from sdf.warm import warm

    seconds = warm()
    print(f"kernels {'ready' if ENABLED else 'off (numpy references)'} in {seconds:.2f} s")
    return 0


def _bench(args) -> int:
    from sdf.bench import main as bench_main

    return bench_main(args.rest)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sdf", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("mesh", help="polygonize a scene and write a mesh file")
    m.add_argument("scene", help="scene or /v1/mesh request JSON file ('-' for stdin)")
    m.add_argument("-o", "--output", help="output file; its extension picks the format")
    m.add_argument("-f", "--format", choices=sorted(sdf.EXPORTERS), help="format (default: from -o, else glb)")
    m.add_argument("-r", "--resolution", type=int, help="cells along the longest side (default 128)")
    m.add_argument("-c", "--compression", choices=COMPRESSIONS,
                   help="glb/gltf geometry compression (default none): quantize, meshopt or draco")
    m.add_argument("-m", "--method", choices=METHODS, default="auto")
    m.add_argument("--extractor", choices=EXTRACTORS, help="marching_cubes (default) or dual (sharp edges)")
    m.add_argument("--simplify", type=float, metavar="CELLS", help="with --extractor dual: tolerance in cells")
    m.add_argument("--dask", metavar="ADDRESS",
                   help="run the sparse mesher's blocks on the Dask scheduler at ADDRESS (tcp://host:8786)")
    m.add_argument("--decimate", type=float, metavar="FRACTION",
                   help="keep about this fraction of the triangles, in (0, 1]; the mesh stays closed, "
                        "manifold and of the same volume")
    m.add_argument("--smooth", type=int, metavar="N", help="Taubin smoothing iterations (volume-preserving)")
    m.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    m.set_defaults(run=_mesh)
    v = sub.add_parser("validate", help="validate a scene and print its node count, depth and bounds")
    v.add_argument("scene")
    v.set_defaults(run=_validate)
    w = sub.add_parser("warm", help="load (or compile, the first time) every compiled kernel: the image's build runs it")
    w.set_defaults(run=_warm)
    b = sub.add_parser("bench", help="benchmark the meshers on the benchmark scenes", add_help=False)
    b.add_argument("rest", nargs=argparse.REMAINDER)
    b.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    keep_freed_memory()
    if argv[:1] == ["bench"]:  # the benchmark parses its own options
        return _bench(argparse.Namespace(rest=argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except sdf.SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
