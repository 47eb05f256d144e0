"""Cross-check of booleans against manifold3d (the exact booleans themselves: sdf.mesh.exact).

``verify(node, resolution)``: for every sharp boolean node, its children are meshed separately and
combined by manifold3d's exact mesh booleans, then compared with the mesh of the boolean's own
field on the same grid. A field bug in a boolean shows up as a large disagreement; marching cubes'
own error is bounded by the grid step h, which gives the tolerances:

* distance: both meshes lie within one cell diagonal (√3·h) of the true surface, plus one more
  where a feature is thinner than a cell (tangent surfaces, knife edges) and the field mesh
  loses it, so they agree when the two-sided distance between them is at most 3·√3·h — at the
  99th percentile, since coincident faces leave zero-volume slivers in one mesh that the other
  rounds away (the largest distance is reported too);
* volume: marching cubes' error is far below a cell on average, so they agree when the volume
  of the symmetric difference is at most half a cell layer over the surface, h/2 × area.

Smooth booleans and blends are reported as not comparable (their field is not a boolean of the
children's), never skipped silently; so is a boolean whose result is thinner than the grid can
resolve (mean thickness 2·V/area — the thickness of a sheet, 2r/3 for a ball — below h/2, e.g.
the sliver between two nearly coincident surfaces), where the field mesh loses whole parts of it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from sdf import nodes as n
from sdf.errors import pointer
from sdf.eval.bounds import bounds as node_bounds
from sdf.mesh import mesh as field_mesh
from sdf.mesh.exact import BOOLEAN_TYPES, combine, from_manifold, to_manifold
from sdf.mesh.grid import MARGIN_CELLS, parse_bounds


def boolean_nodes(node: n.Node, path: tuple = ()):
    """Every boolean or blend node with its JSON path, depth first.

    The nodes of graded parameters' maps (SPEC §6.2) are skipped deliberately: only their
    values are read, their surfaces are no part of the shape, so there is no mesh to check."""
    if isinstance(node, BOOLEAN_TYPES + (n.Blend,)):
        yield path, node
    if hasattr(node, "children"):
        for i, child in enumerate(node.children):
            yield from boolean_nodes(child, path + ("children", i))
    elif hasattr(node, "child"):
        yield from boolean_nodes(node.child, path + ("child",))


def _surface_samples(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return np.vstack([vertices, vertices[faces].mean(axis=1)]) if len(faces) else vertices


def surface_distance(a: tuple, b: tuple) -> dict:
    """Two-sided distance between two meshes, sampled at vertices and face centroids: the
    largest, the 99th percentile and the mean of nearest-sample distances in both directions."""
    pa, pb = _surface_samples(*a), _surface_samples(*b)
    if len(pa) == 0 or len(pb) == 0:
        value = 0.0 if len(pa) == len(pb) else math.inf
        return {"max": value, "p99": value, "mean": value}
    d_ab, _ = cKDTree(pb).query(pa)
    d_ba, _ = cKDTree(pa).query(pb)
    both = np.concatenate([d_ab, d_ba])
    return {"max": float(both.max()), "p99": float(np.percentile(both, 99)), "mean": float(both.mean())}


def _grid_bounds(node: n.Node, resolution: int, region):
    """The boolean's own bounds with a margin, clipped to the caller's region when given."""
    own = node_bounds(node)
    if own is None:
        return region
    size = max(float(np.max(own[1] - own[0])), 1e-6)
    margin = size * MARGIN_CELLS / max(resolution - 2 * MARGIN_CELLS, 1)
    return own[0] - margin, own[1] + margin


UNRESOLVED_CELLS = 0.5  # results with a mean thickness below this many cells are not comparable


def check_boolean(node: n.Node, resolution: int, bounds, extractor: str = "marching_cubes") -> dict:
    """Field mesh of one sharp boolean against manifold3d's boolean of its children's meshes (all
    three by ``extractor``: 'dual' meshes are closed and manifold too, and closer to the surface)."""
    field = field_mesh(node, resolution, bounds, extractor=extractor)
    parts = [to_manifold(field_mesh(c, resolution, bounds, extractor=extractor)) for c in node.children]
    exact = combine(node, parts)
    exact_mesh = from_manifold(exact)
    field_manifold = to_manifold(field)
    symmetric = (field_manifold - exact).volume() + (exact - field_manifold).volume()
    distance = surface_distance((field.vertices, field.faces), exact_mesh)
    lo, hi = bounds
    step = float(np.max(hi - lo)) / resolution
    area = exact.surface_area()
    tolerance = {"distance": 3 * math.sqrt(3) * step, "volume": 0.5 * step * area}
    exact_volume = exact.volume()
    thickness = 2.0 * exact_volume / max(area, 1e-300)
    resolved = area == 0 or thickness >= UNRESOLVED_CELLS * step  # an empty result compares
    return {
        "comparable": resolved,
        **({} if resolved else {"reason": f"the result is thinner than the grid resolves (mean thickness "
                                          f"2·V/area = {thickness:.3g} < {UNRESOLVED_CELLS}·h = "
                                          f"{UNRESOLVED_CELLS * step:.3g}): raise the resolution"}),
        "field_volume": field.volume,
        "exact_volume": exact_volume,
        "relative_difference": abs(field.volume - exact_volume) / max(abs(exact_volume), 1e-300),
        "symmetric_difference_volume": symmetric,
        "distance": distance,
        "step": step,
        "tolerance": tolerance,
        "agrees": bool(distance["p99"] <= tolerance["distance"] and symmetric <= tolerance["volume"])
        if resolved else None,
    }


def verify(node: n.Node, resolution: int = 96, bounds=None, extractor: str = "marching_cubes") -> dict:
    """Cross-checks every sharp boolean of the scene against manifold3d (see the module doc).

    Each boolean is checked in its own coordinates on a grid over its own bounds (with a
    margin), or over ``bounds`` when it is unbounded, its meshes made by ``extractor``.
    Returns {"booleans": [...], "agrees"}.
    """
    region = parse_bounds(bounds)
    reports = []
    for path, boolean in boolean_nodes(node):
        entry = {"pointer": pointer(path), "type": type(boolean).__name__.lower()}
        if isinstance(boolean, n.Blend) or boolean.smooth > 0:
            kind = "blend" if isinstance(boolean, n.Blend) else f"smooth boolean (smooth={boolean.smooth})"
            entry.update(comparable=False, reason=f"a {kind} is not a boolean of its children's "
                         "solids, so manifold3d cannot reproduce it", agrees=None)
        else:
            box = _grid_bounds(boolean, resolution, region)
            if box is None:
                entry.update(comparable=False, agrees=None,
                             reason="this boolean is unbounded: give explicit bounds to check it")
            else:
                entry.update(check_boolean(boolean, resolution, box, extractor))
        reports.append(entry)
    checked = [r["agrees"] for r in reports if r["comparable"]]
    return {"resolution": resolution, "booleans": reports, "checked": len(checked),
            "agrees": all(checked)}
