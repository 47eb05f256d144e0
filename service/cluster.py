"""Large meshes on the Dask cluster of ``SDF_DASK_SCHEDULER``; everything else stays local.

The route decides (``scheduler_for``: only at ``SDF_DASK_MIN_RESOLUTION`` and above, since a small
mesh is faster on the worker's own threads than shipped to a cluster) and passes the address to
the worker process, which meshes with ``mesh_field``. A cluster that cannot be reached, or that
goes away mid-mesh, is logged and the mesh is made locally: the same mesh, only slower.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import CancelledError

import sdf
from sdf.mesh import MeshSettings, cluster, mesh_with

log = logging.getLogger("service.cluster")
_UNREACHABLE = (ConnectionError, OSError, TimeoutError, CancelledError)


def scheduler_for(settings, resolution: int) -> str | None:
    """The scheduler address a mesh of ``resolution`` should use, or None for local meshing."""
    if settings.dask_scheduler and resolution >= settings.dask_min_resolution:
        return settings.dask_scheduler
    return None


def mesh_field(node, settings: MeshSettings, progress=None,
               scheduler: str | None = None) -> tuple[sdf.Mesh, float]:
    """``sdf.mesh.mesh_with`` with its blocks on the cluster at ``scheduler`` (when given and
    reachable). Also returns ``time.perf_counter()`` at the end of the extraction, before any
    decimation or smoothing (the "mesh" and "post" stages of Server-Timing)."""
    extracted = []

    def run(executor=None) -> sdf.Mesh:
        return mesh_with(node, settings, progress=progress, executor=executor,
                         on_extracted=lambda: extracted.append(time.perf_counter()))

    if scheduler:
        if settings.extractor == "dual":  # its pass joins patches across blocks: one pass, over all of them
            log.info("extractor dual on the Dask cluster at %s: the blocks' crossing cells there, the dual "
                     "pass in this worker", scheduler)
        try:
            return run(cluster.shared_executor(scheduler)), extracted[-1]
        except _UNREACHABLE as exc:
            cluster.drop_shared(scheduler)
            log.warning("Dask cluster at %s failed (%s): meshing locally", scheduler, exc)
    return run(), extracted[-1]
