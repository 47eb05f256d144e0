"""From a request envelope to a plan of work: the scene validated under the server's limits, its
canonical form (defaults filled), and the content address that ETags and the cache use.

All of this runs before any worker is asked for anything, so a bad request never waits in the
queue and never costs a worker.
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import sdf
from sdf.mesh import MeshSettings
from sdf.mesh.budget import blocks_peak_bytes, sparse_peak_bound, sparse_peak_bytes
from sdf.mesh.grid import UNBOUNDED
from sdf.scene import Sources, asset_ids, check_size, validate
from sdf.scene.build import build_node
from service.assets import ID as ASSET_ID
from service.assets import AssetStore
from service.body import BODY_BYTES, off_loop
from service.cluster import scheduler_for
from service.models import (
    DEFAULT_RESOLUTION,
    DEFAULT_VERIFY_RESOLUTION,
    MeshRequest,
    VerifyRequest,
)
from service.problems import Problem, invalid, over_limit, scene_problem
from service.settings import Settings, worker_memory

CACHE_VERSION = 1  # bump when the service changes what a request produces


@dataclass(frozen=True)
class Scene:
    node: sdf.Node  # the immutable node tree, ready to send to a worker
    canonical: dict  # the validated scene with every default filled in
    node_count: int
    depth: int


@dataclass(frozen=True)
class MeshPlan:
    scene: Scene
    settings: MeshSettings  # resolution, bounds (None: the scene's own), booleans, decimate, smooth
    format: str
    key: str  # content address of the request: the ETag and the cache key
    compression: str = "none"  # glb/gltf geometry compression (sdf.io.gltf_compress)


@lru_cache(maxsize=1)
def engine_fingerprint() -> str:
    """A hash of the sdf package's source: results cached by another engine version never match."""
    digest = hashlib.sha256(str(CACHE_VERSION).encode())
    root = Path(sdf.__file__).parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def limits(settings: Settings) -> dict:
    return {"max_nodes": settings.max_nodes, "max_depth": settings.max_depth,
            "max_asset_triangles": settings.max_asset_triangles}


def _service_messages(exc: sdf.SceneError, settings: Settings) -> sdf.SceneError:
    """The library's mesh-source errors, said the way a client of this service can act on them."""
    said = {"unknown_asset": "there is no such asset on this server: it was never uploaded, or it "
                             f"expired (assets are kept SDF_ASSET_TTL_S = {settings.asset_ttl_s} s from "
                             "their latest upload); upload the file with POST /v1/assets first and use "
                             "the id it answers",
            "path_not_allowed": "the service never reads its own files: upload the file with POST "
                                "/v1/assets and name its id as `asset`, or send `vertices` and `faces`, "
                                "or `data` (base64) with `format`"}
    errors = [{**e, "message": said[e.get("kind")]} if e.get("kind") in said else e for e in exc.errors]
    return sdf.SceneError(errors) if errors != exc.errors else exc


def _check_redistance(raw, settings: Settings) -> None:
    """413 for a ``redistance`` whose own resolution is past SDF_MAX_RESOLUTION: it meshes its
    child at that resolution, as costly as a mesh request of it (an iterative walk)."""
    limit, stack = settings.max_resolution, [(raw, "/scene")]
    while stack:
        value, at = stack.pop()
        if isinstance(value, dict):
            wanted = value.get("resolution")
            if (value.get("type") == "redistance" and isinstance(wanted, int)
                    and not isinstance(wanted, bool) and wanted > limit):
                raise over_limit("max_resolution", limit,
                                 f"redistance resolution {wanted} is over the limit of {limit} cells; "
                                 "ask for less, or use a server with a higher SDF_MAX_RESOLUTION",
                                 errors=[{"pointer": f"{at}/resolution", "message": f"at most {limit}",
                                          "kind": "limit"}])
            stack.extend((v, f"{at}/{k}") for k, v in value.items() if isinstance(v, (dict, list)))
        elif isinstance(value, list):
            stack.extend((v, f"{at}/{i}") for i, v in enumerate(value) if isinstance(v, (dict, list)))


def _check_scene(raw: dict, settings: Settings, counted: tuple[int, int], sources: Sources) -> Scene:
    _check_redistance(raw, settings)
    try:
        model = validate(raw, settings.max_nodes, settings.max_depth, sources=sources)  # reads mesh sources
        node = build_node(model, sources=sources)
    except sdf.SceneError as exc:
        raise scene_problem(_service_messages(exc, settings), limits=limits(settings)) from None
    except (ValueError, ArithmeticError) as exc:
        raise invalid([{"pointer": "/scene", "message": f"the scene cannot be built: {exc}",
                        "kind": "value_error"}]) from None
    return Scene(node=node, canonical=model.model_dump(mode="json"), node_count=counted[0],
                 depth=counted[1])


def _sources(settings: Settings, assets: dict) -> Sources:
    """What mesh nodes may draw on here: the fetched assets, never a file of the server's own."""
    return Sources(assets=assets, allow_paths=False, max_triangles=settings.max_asset_triangles)


async def _fetch_assets(named: set[str], store: AssetStore | None) -> dict:
    """The arrays of every asset id in ``named`` that ``store`` holds (unknown ones are left out:
    building the scene then reports each at its pointer); 503 when the store does not answer."""
    wanted = {i for i in named if ASSET_ID.fullmatch(i)}
    if not wanted or store is None:
        return {}
    try:
        return await store.arrays(wanted)
    except Exception as exc:  # noqa: BLE001 - Redis gone
        raise Problem(503, f"the asset store does not answer ({type(exc).__name__}); retry shortly",
                      "store-unavailable", headers={"Retry-After": "2"}) from None


async def check_scene(raw: dict, settings: Settings, assets: AssetStore | None = None) -> Scene:
    """Validates ``raw`` under the limits: 413 past node count, depth or triangles, 422 with
    pointers. The assets it names are fetched from ``assets`` (the app's store)."""
    try:  # walks of the whole body, on a thread like everything after them (SPEC §6.7: the loop never stalls)
        counted, named = await _for_body(
            lambda: (check_size(raw, settings.max_nodes, settings.max_depth), asset_ids(raw)))
    except sdf.SceneError as exc:
        raise scene_problem(exc, limits=limits(settings)) from None
    sources = _sources(settings, await _fetch_assets(named, assets))
    return await _for_body(_check_scene, raw, settings, counted, sources)


INLINE_SCENE_BYTES = 16 * 1024  # scenes of smaller bodies are checked on the loop (a few ms at most)


async def _for_body(function, *args):
    """``function(*args)`` on a thread, or on the loop for a small request body (three thread hops
    took a cached mesh request from 1,517 to 411 answers/s)."""
    return await off_loop(function, *args, size=BODY_BYTES.get(), inline_bytes=INLINE_SCENE_BYTES)


def resolution_for(requested: int | None, settings: Settings, default: int = DEFAULT_RESOLUTION) -> int:
    if requested is None:
        return min(default, settings.max_resolution)
    if requested > settings.max_resolution:
        raise over_limit("max_resolution", settings.max_resolution,
                         f"resolution {requested} is over the limit of {settings.max_resolution} cells; "
                         "ask for less, or use a server with a higher SDF_MAX_RESOLUTION",
                         errors=[{"pointer": "/resolution", "message": f"at most {settings.max_resolution}",
                                  "kind": "limit"}])
    return requested


def scene_bounds(node: sdf.Node):
    """``sdf.bounds``, with arithmetic failures on extreme numbers as a 422 at /scene."""
    try:
        return sdf.bounds(node)
    except (ValueError, ArithmeticError) as exc:
        raise invalid([{"pointer": "/scene", "kind": "out_of_range", "message":
                        f"the scene's numbers are out of range to work with ({type(exc).__name__}: {exc}); "
                        "use sizes between about 1e-9 and 1e9"}]) from None


def _check_bounds(scene: Scene, given) -> None:
    if given is not None:
        return
    own = scene_bounds(scene.node)
    if own is None:
        raise invalid([{"pointer": "/bounds", "kind": "unbounded", "message": UNBOUNDED}])
    _check_extent(own)


def _check_extent(own) -> None:
    """422 at /scene when the scene's own bounds are not finite or too large to grid."""
    lo, hi = own
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or float(np.max(hi - lo)) > 1e150:
        raise invalid([{"pointer": "/scene", "kind": "out_of_range", "message":
                        "the scene's bounds are too large to mesh (numbers out of range); use smaller "
                        "sizes or give explicit bounds"}])


_WITHIN_MEMORY: OrderedDict[tuple[str, int], None] = OrderedDict()  # requests estimated to fit
WITHIN_MEMORY_KEPT = 4096


async def _check_memory_once(key: str, node: sdf.Node, resolution: int, bounds, settings: Settings,
                             extractor: str = "marching_cubes") -> None:
    """``check_memory``, once per request content and ceiling: a request asked again (a cache hit,
    an ETag check) costs no second estimate. Within the quick bound it is answered here; a closer
    estimate samples the field, so it runs on a thread whatever the body's size."""
    seen = (key, worker_memory(settings))
    if seen in _WITHIN_MEMORY:
        _WITHIN_MEMORY.move_to_end(seen)
        return
    if sparse_peak_bound(node, resolution, extractor=extractor) > worker_memory(settings):
        await off_loop(check_memory, node, resolution, bounds, settings, extractor, size=None, inline_bytes=0)
    _WITHIN_MEMORY[seen] = None
    while len(_WITHIN_MEMORY) > WITHIN_MEMORY_KEPT:
        _WITHIN_MEMORY.popitem(last=False)


def check_memory(node: sdf.Node, resolution: int, bounds, settings: Settings,
                 extractor: str = "marching_cubes") -> None:
    """413 naming SDF_WORKER_MEMORY_BYTES when the mesher's estimated peak by ``extractor`` would
    pass a worker's ceiling (``sdf.mesh.budget``); the ceiling itself (RLIMIT_DATA) catches what
    this misses. Cheapest first: the quick bound, the blocks' arrays (a grid), then the surface
    (the field sampled on a coarse grid)."""
    limit = worker_memory(settings)
    if sparse_peak_bound(node, resolution, extractor=extractor) <= limit:  # no grid needed to know
        return
    need = blocks_peak_bytes(node, resolution, bounds)
    if need <= limit:
        need = sparse_peak_bytes(node, resolution, bounds, extractor=extractor)
    if need > limit:
        raise over_limit("worker_memory_bytes", limit,
                         f"meshing this scene at resolution {resolution} would need about {need / 2**30:.1f} GiB, "
                         f"more than a worker's memory ceiling of {limit / 2**30:.1f} GiB "
                         "(SDF_WORKER_MEMORY_BYTES): ask for a lower resolution, or fewer children under one "
                         "boolean (the mesher bounds every child over every block)", estimate_bytes=need)


def content_key(op: str, **parts) -> str:
    """SHA-256 of the canonical JSON of a request (sorted keys), with the engine's fingerprint."""
    text = json.dumps({"op": op, "engine": engine_fingerprint(), **parts}, sort_keys=True,
                      separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _check_smooth(smooth: int | None, settings: Settings) -> None:
    if smooth is not None and smooth > settings.max_smooth_iterations:
        limit = settings.max_smooth_iterations
        raise over_limit("max_smooth_iterations", limit,
                         f"smooth {smooth} is over the limit of {limit} iterations; ask for fewer, or use a "
                         "server with a higher SDF_MAX_SMOOTH_ITERATIONS",
                         errors=[{"pointer": "/smooth", "message": f"at most {limit}", "kind": "limit"}])


async def plan_mesh(request: MeshRequest, settings: Settings, assets: AssetStore | None = None) -> MeshPlan:
    """Everything a worker needs to mesh, checked; 413/422 problems otherwise."""
    resolution = resolution_for(request.resolution, settings)
    _check_smooth(request.smooth, settings)
    scene = await check_scene(request.scene, settings, assets)
    bounds = None if request.bounds is None else (request.bounds.min, request.bounds.max)
    _check_bounds(scene, bounds)  # given bounds are finite and ordered already (service.models.Bounds)
    key = content_key("mesh", scene=scene.canonical, resolution=resolution,
                      bounds=None if bounds is None else [list(bounds[0]), list(bounds[1])],
                      format=request.format, booleans=request.booleans,
                      decimate=request.decimate or 1.0, smooth=request.smooth or 0,
                      **({"extractor": request.extractor} if request.extractor != "marching_cubes" else {}),
                      **({"simplify": request.simplify} if request.simplify else {}),
                      **({"compression": request.compression} if request.compression != "none" else {}))
    if scheduler_for(settings, resolution) is None or request.extractor == "dual":  # in a worker of ours
        await _check_memory_once(key, scene.node, resolution, bounds, settings, request.extractor)
    meshing = MeshSettings(resolution=resolution, bounds=bounds, booleans=request.booleans,
                           decimate=request.decimate, smooth=request.smooth, extractor=request.extractor,
                           simplify=request.simplify)
    return MeshPlan(scene=scene, settings=meshing, format=request.format, key=key,
                    compression=request.compression)


@dataclass(frozen=True)
class VerifyPlan:
    scene: Scene
    resolution: int
    bounds: tuple[tuple[float, ...], tuple[float, ...]] | None  # for unbounded booleans only
    key: str  # content address of the request: the cache key
    extractor: str = "marching_cubes"  # of both meshes compared


async def plan_verify(request: VerifyRequest, settings: Settings, assets: AssetStore | None = None) -> VerifyPlan:
    """Everything a worker needs to cross-check the booleans, checked; 413/422 problems otherwise.

    An unbounded scene without bounds is not an error here: its unbounded booleans are reported
    as not comparable (bounded booleans inside it are checked over their own bounds)."""
    resolution = resolution_for(request.resolution, settings, DEFAULT_VERIFY_RESOLUTION)
    scene = await check_scene(request.scene, settings, assets)
    own = scene_bounds(scene.node)
    if own is not None:  # the booleans are checked over their own bounds: those must be griddable
        _check_extent(own)
    bounds = None if request.bounds is None else (request.bounds.min, request.bounds.max)
    key = content_key("verify", scene=scene.canonical, resolution=resolution,
                      bounds=None if bounds is None else [list(bounds[0]), list(bounds[1])],
                      **({"extractor": request.extractor} if request.extractor != "marching_cubes" else {}))
    return VerifyPlan(scene=scene, resolution=resolution, bounds=bounds, key=key, extractor=request.extractor)
