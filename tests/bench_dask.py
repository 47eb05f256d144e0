"""Benchmark: a scene meshed locally (sdf.mesh's default executor) and on a Dask cluster.

    python tests/bench_dask.py                                  # S3 at 512³, LocalCluster of 2
    python tests/bench_dask.py --scene S5_capsules --resolution 256 --repeats 5
    python tests/bench_dask.py --scheduler tcp://host:8786      # an existing cluster

Prints one row per setting (median, min and max of the repeats) and checks that the meshes are
identical. Not collected by pytest (no test_ prefix). On a shared 2-core machine a LocalCluster of
2 workers competes for the same cores as the local pool: it measures the overhead of shipping
blocks and their surfaces, not a speed-up; the gain comes from workers on other machines.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from benchkit import timed

import sdf
from sdf.bench import DEFAULT_SCENES
from sdf.mesh.cluster import dask_executor

BENCH = DEFAULT_SCENES


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="S3_blobs", help="a benchmark scene (default S3_blobs)")
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    parser.add_argument("--scheduler", help="use this scheduler instead of a LocalCluster")
    args = parser.parse_args(argv)
    request = json.loads((BENCH / f"{args.scene}.json").read_text())
    node = sdf.load(request["scene"])

    def local():
        return sdf.mesh(node, args.resolution, request["bounds"])

    rows = [("local, default executor", *timed(args.repeats, local))]
    cluster = None
    if args.scheduler is None:
        from distributed import LocalCluster

        started = time.perf_counter()
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
        print(f"LocalCluster of {args.workers} workers started in {time.perf_counter() - started:.1f} s")
    address = args.scheduler or cluster.scheduler_address
    try:
        with dask_executor(address) as pool:
            def remote():
                return sdf.mesh(node, args.resolution, request["bounds"], executor=pool)

            remote()  # the workers import sdf and numpy on their first task
            label = f"Dask, {args.workers} workers" if cluster else f"Dask at {address}"
            rows.append((label, *timed(args.repeats, remote)))
    finally:
        if cluster is not None:
            cluster.close()
    meshes = [row[2] for row in rows]
    same = all(np.array_equal(meshes[0].vertices, m.vertices) and np.array_equal(meshes[0].faces, m.faces)
               for m in meshes[1:])
    print(f"\n{args.scene} at {args.resolution}³: {len(meshes[0].faces):,} triangles, meshes identical: {same}")
    print("| where | median s | min s | max s |\n| --- | --- | --- | --- |")
    for label, times, _ in rows:
        print(f"| {label} | {statistics.median(times):.2f} | {min(times):.2f} | {max(times):.2f} |")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
