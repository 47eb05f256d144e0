"""Large meshes on the Dask cluster of ``SDF_DASK_SCHEDULER``; everything else stays local.

The route decides (``scheduler_for``: only at ``SDF_DASK_MIN_RESOLUTION`` and above, since a small
mesh is faster on the worker's own threads than shipped to a cluster) and passes the address to
the worker process, which meshes with ``mesh_field``. A cluster that cannot be reached, or that
goes away mid-mesh, is logged and the mesh is made locally: the same mesh, only slower.
"""

from __future__ import annotations

import logging
from concurrent.futures import CancelledError

import sdf
from sdf.mesh import cluster

log = logging.getLogger("service.cluster")
_UNREACHABLE = (ConnectionError, OSError, TimeoutError, CancelledError)


def scheduler_for(settings, resolution: int) -> str | None:
    """The scheduler address a mesh of ``resolution`` should use, or None for local meshing."""
    if settings.dask_scheduler and resolution >= settings.dask_min_resolution:
        return settings.dask_scheduler
    return None


def mesh_field(node, resolution: int, bounds, progress=None, scheduler: str | None = None) -> sdf.Mesh:
    """``sdf.mesh`` with its blocks on the cluster at ``scheduler`` (when given and reachable)."""
    if scheduler:
        try:
            executor = cluster.shared_executor(scheduler)
            return sdf.mesh(node, resolution=resolution, bounds=bounds, progress=progress, executor=executor)
        except _UNREACHABLE as exc:
            cluster.drop_shared(scheduler)
            log.warning("Dask cluster at %s failed (%s): meshing locally", scheduler, exc)
    return sdf.mesh(node, resolution=resolution, bounds=bounds, progress=progress)
