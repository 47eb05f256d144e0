"""Pictures of the field itself, no mesh: sphere tracing (``trace(node, ...) -> PNG bytes``).

Each pixel's ray starts where it enters the scene's box and steps by f(p) / L, where L is the
field's slope bound (``sdf.eval.slope.lipschitz``): the surface is at least f/L away, so no step
crosses it and thin parts are never stepped over. A ray stops when f falls below a quarter of
its pixel's footprint (a hit) or it leaves the box. Before marching, the picture is cut into
16-pixel tiles and the interval evaluator bounds the field over the box each tile's rays sweep:
a tile whose lower bound is above 0 is background without one step, and the others march the
tree pruned to their box (``sdf.eval.prune``, as Keeter's MPR restricts its tape per tile).

The camera is ``sdf.io.render``'s (same azimuth, elevation, zoom, field of view, framing of the
surface's bounding box), so a traced picture and a mesh picture of one scene line up; shading is
a headlight's Lambert term plus a Blinn specular (0.3, power 20, as the mesh renderer asks of VTK).
"""

from __future__ import annotations

import math

import numpy as np

from sdf import nodes as n
from sdf.eval.bounds import bounds as node_bounds
from sdf.eval.gradient import gradient
from sdf.eval.point import evaluate
from sdf.eval.prune import assess, flatten, primitive_count, prune, prune_masks, restrict
from sdf.eval.slope import lipschitz
from sdf.io.render import DEFAULT_BACKGROUND, DEFAULT_COLOR, VIEW_ANGLE, _direction, _png, _up

__all__ = ["MAX_STEPS", "TILE", "surface_box", "trace", "trace_image"]

MAX_STEPS = 512  # per ray; a ray that runs out (grazing the surface) counts as a hit if it is close
TILE = 16  # pixels per side of a pruning tile
DEPTH = 16  # slabs each tile's depth range is cut into, each pruned on its own ...
FEW_PRIMITIVES = 8  # ... when the tree has more primitives than this (else one slab: fewer calls)
MERGE_CHILDREN = 24  # a slab's pruned groups merge while their trees keep at most this many children
HIT = 0.25  # of a pixel's footprint at the ray's distance: a ray this close has hit
BOX_SAMPLES = 64  # samples per side of the grid that finds the surface's bounding box


def _rgb(color) -> np.ndarray:
    if isinstance(color, str):
        return np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], float) / 255
    return np.asarray(color, float)


def _block_values(node: n.Node, grid: np.ndarray, block: int = 8) -> np.ndarray:
    """The field on ``grid`` (S, S, S, 3), block by block: a block the interval evaluator proves
    all outside (or all inside) gets that bound, whose sign is the field's, and the others are
    evaluated with the tree pruned to their block."""
    shape = grid.shape[:3]
    values = np.empty(shape)
    corners = [(i, j, k) for i in range(0, shape[0], block) for j in range(0, shape[1], block)
               for k in range(0, shape[2], block)]
    slices = [tuple(slice(c, c + block) for c in corner) for corner in corners]
    lows = np.array([grid[s][0, 0, 0] for s in slices])
    highs = np.array([grid[s][-1, -1, -1] for s in slices])
    low, high, mask = assess(node, (lows + highs) / 2, (highs - lows) / 2 * (1 + 1e-9))
    groups = [(node, np.arange(len(slices)))] if mask is None else prune(node, mask)
    for tree, boxes in groups:
        todo = []
        for b in boxes:
            if low[b] > 0 or high[b] < 0:
                values[slices[b]] = low[b] if low[b] > 0 else high[b]
            else:
                todo.append(b)
        if todo:
            points = np.concatenate([grid[slices[b]].reshape(-1, 3) for b in todo])
            out, start = evaluate(tree, points), 0
            for b in todo:
                size = values[slices[b]].size
                values[slices[b]] = out[start:start + size].reshape(values[slices[b]].shape)
                start += size
    return values


def surface_box(node: n.Node, lo, hi, samples: int = BOX_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of the surface inside the box (lo, hi), from a grid of ``samples`` a side.

    Where the field changes sign between two neighbouring samples the crossing is placed by
    linear interpolation, as marching cubes places a vertex; the crossings' box frames the
    camera as the mesh's own bounding box frames the mesh renderer's. (lo, hi) when the grid
    finds no surface.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    axes = [np.linspace(lo[k], hi[k], samples) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = _block_values(node, grid)
    found = []
    for k in range(3):
        a = np.moveaxis(values, k, 0)
        pa = np.moveaxis(grid, k, 0)
        change = (a[:-1] <= 0) != (a[1:] <= 0)
        if not change.any():
            continue
        f0, f1 = a[:-1][change], a[1:][change]
        w = np.clip(f0 / np.where(f0 == f1, 1.0, f0 - f1), 0, 1)[:, None]
        found.append(pa[:-1][change] * (1 - w) + pa[1:][change] * w)
    if not found:
        return lo, hi
    crossings = np.concatenate(found)
    return crossings.min(axis=0), crossings.max(axis=0)


def _camera(frame_lo, frame_hi, width, height, azimuth, elevation, zoom):
    """Eye, per-pixel unit ray directions (H*W, 3) and the pixel angle, as render.py frames."""
    centre = (frame_lo + frame_hi) / 2
    radius = max(float(np.linalg.norm(frame_hi - frame_lo)) / 2, 1e-9)
    direction = _direction(azimuth, elevation)
    fit = math.sin(math.radians(VIEW_ANGLE) / 2) * min(1.0, width / height)
    eye = centre + direction * radius / fit / zoom
    forward = -direction
    right = np.cross(forward, _up(direction))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = math.tan(math.radians(VIEW_ANGLE) / 2)  # VTK's view angle is vertical
    xs = (2 * (np.arange(width) + 0.5) / width - 1) * half * width / height
    ys = (1 - 2 * (np.arange(height) + 0.5) / height) * half
    rays = forward + xs[None, :, None] * right + ys[:, None, None] * up
    rays = rays.reshape(-1, 3)
    rays /= np.linalg.norm(rays, axis=1)[:, None]
    return eye, rays, 2 * half / height


def _slab(eye, rays, lo, hi):
    """Where each ray enters and leaves the box (t_near > t_far: it misses)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / rays
        a, b = (lo - eye) * inverse, (hi - eye) * inverse
    a, b = np.nan_to_num(a, nan=-np.inf), np.nan_to_num(b, nan=np.inf)
    near = np.maximum(np.minimum(a, b).max(axis=1), 0.0)
    far = np.maximum(a, b).min(axis=1)
    return near, far


def _march(node, eye, rays, t, stop, pixel, slope, max_steps, steps):
    """Sphere-trace rays from ``t`` until each hits (returned mask) or passes ``stop``; ``steps``
    counts each ray's steps (in place) so that no ray takes more than ``max_steps`` in all."""
    hit = np.zeros(len(t), bool)
    active = np.flatnonzero((t <= stop) & (steps < max_steps))
    while len(active):
        p = eye + rays[active] * t[active, None]
        f = evaluate(node, p)
        close = f < HIT * pixel * t[active]
        hit[active[close]] = True
        t[active] += np.maximum(f, 0.0) / slope
        steps[active] += 1
        out_of_steps = steps[active] >= max_steps
        if out_of_steps.any():  # grazing rays: hits when within a few footprints
            hit[active[out_of_steps & (f < 4 * HIT * pixel * t[active])]] = True
        active = active[~close & ~out_of_steps & (t[active] <= stop[active])]
    return t, hit


def _tiles(width: int, height: int, tile: int, live: np.ndarray) -> list[np.ndarray]:
    """The live pixels of each screen tile (tiles with none left out)."""
    index = np.arange(width * height).reshape(height, width)
    out = []
    for y in range(0, height, tile):
        for x in range(0, width, tile):
            pixels = index[y:y + tile, x:x + tile].ravel()
            pixels = pixels[live[pixels]]
            if len(pixels):
                out.append(pixels)
    return out


def _merged(groups: list, most: int = MERGE_CHILDREN) -> list:
    """Groups of boxes merged while the union of their kept children stays within ``most``:
    a tree with more children than a box needs gives the same values there (pruning only drops
    children that cannot change them), and each group costs one evaluation call per step."""
    groups = sorted(groups, key=lambda g: int(np.argmax(g[0])))  # neighbours in the tree together
    out = []
    for keep, boxes in groups:
        if out:
            union = out[-1][0] | keep
            if union.sum() <= max(most, out[-1][0].sum(), keep.sum()):
                out[-1] = (union, np.concatenate([out[-1][1], boxes]))
                continue
        out.append((keep.copy(), boxes))
    return out


def _sweep(node, eye, rays, near, far, pixel, slope, max_steps, tiles, depth):
    """March every tile through ``depth`` slabs of its depth range, near to far. The interval
    evaluator bounds the field over the box that each tile's rays sweep in each slab (one call for
    all of them): rays skip a box that holds no surface, and march the tree pruned to it elsewhere."""
    t, hit, steps = near.copy(), np.zeros(len(rays), bool), np.zeros(len(rays), np.int64)
    count = len(tiles)
    starts = np.array([near[p].min() for p in tiles])
    spans = np.array([far[p].max() for p in tiles]) - starts
    d_lo = np.array([rays[p].min(axis=0) for p in tiles])[None]  # each tile's ray directions' box
    d_hi = np.array([rays[p].max(axis=0) for p in tiles])[None]
    slab = np.arange(depth)[:, None]
    t0 = (starts + spans * slab / depth)[..., None]  # (depth, tiles, 1)
    t1 = (starts + spans * (slab + 1) / depth)[..., None]
    # eye + d·t over d in [d_lo, d_hi], t in [t0, t1]: bilinear, so its extremes are at the corners
    corners = np.stack(np.broadcast_arrays(d_lo * t0, d_lo * t1, d_hi * t0, d_hi * t1))
    lows, highs = eye + corners.min(axis=0), eye + corners.max(axis=0)
    low, _, mask = assess(node, ((lows + highs) / 2).reshape(-1, 3), ((highs - lows) / 2).reshape(-1, 3))
    per_slab = [[] for _ in range(depth)]  # box index = slab * tiles + tile; prune's are sorted
    if mask is None:
        for k in range(depth):
            per_slab[k].append((node, np.arange(k * count, (k + 1) * count)))
    else:
        slabs = [[] for _ in range(depth)]
        for keep, boxes in prune_masks(node, mask):
            for k, part in enumerate(np.split(boxes, np.searchsorted(boxes, np.arange(1, depth) * count))):
                if len(part):
                    slabs[k].append((keep, part))
        for k, groups in enumerate(slabs):
            per_slab[k] = [(restrict(node, keep), boxes) for keep, boxes in _merged(groups)]
    ends = t1[..., 0]
    for k in range(depth):
        for tree, boxes in per_slab[k]:
            empty = low[boxes] > 0
            for b in boxes[empty] - k * count:  # no surface in this slab: its rays jump to its end
                pixels = tiles[b]
                t[pixels] = np.maximum(t[pixels], np.minimum(ends[k, b], far[pixels]))
            chosen = boxes[~empty] - k * count
            if len(chosen) == 0:
                continue
            pixels = np.concatenate([tiles[b] for b in chosen])
            stop = np.minimum(np.repeat(ends[k, chosen], [len(tiles[b]) for b in chosen]), far[pixels])
            live = ~hit[pixels]
            pixels, stop = pixels[live], stop[live]
            sub_steps = steps[pixels]
            t[pixels], got = _march(tree, eye, rays[pixels], t[pixels], stop, pixel, slope, max_steps, sub_steps)
            steps[pixels] = sub_steps
            hit[pixels] |= got
    return t, hit


def trace_image(node: n.Node, bounds=None, *, width: int = 640, height: int = 480, azimuth: float = 30.0,
                elevation: float = 20.0, zoom: float = 1.0, color=None, background=DEFAULT_BACKGROUND,
                frame=None, max_steps: int = MAX_STEPS, tile: int = TILE, depth: int | None = None) -> np.ndarray:
    """The (H, W, 3) uint8 picture; ``bounds`` (lo, hi) where rays march (default the node's
    own), ``frame`` (lo, hi) the box the camera fits (default :func:`surface_box`), ``tile``
    and ``depth`` the pruning boxes (pixels a side, slabs; default by the tree's size)."""
    if width < 1 or height < 1:
        raise ValueError(f"width and height must be at least 1 pixel, got {width}×{height}")
    if not zoom > 0:
        raise ValueError(f"zoom must be positive, got {zoom}")
    slope = lipschitz(node)
    if not math.isfinite(slope):
        raise ValueError("the scene has no slope bound (a superellipsoid with an exponent over 2, or a "
                         "warp of one): sphere tracing cannot bound its steps; use method 'mesh'")
    if bounds is None:
        bounds = node_bounds(node)
        if bounds is None:
            raise ValueError("the scene is unbounded: give bounds to trace it")
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    frame_lo, frame_hi = (np.asarray(b, float) for b in (frame or surface_box(node, lo, hi)))
    eye, rays, pixel = _camera(frame_lo, frame_hi, width, height, azimuth, elevation, zoom)
    near, far = _slab(eye, rays, lo, hi)
    tiles = _tiles(width, height, tile, near <= far)
    if depth is None:  # slabs pay off where pruning has many children to drop, not on a few
        depth = DEPTH if primitive_count(flatten(node)) > FEW_PRIMITIVES else 1
    t, hit = (_sweep(node, eye, rays, near, far, pixel, slope, max_steps, tiles, depth) if tiles
              else (near, np.zeros(len(rays), bool)))
    image = np.broadcast_to(_rgb(background), (len(rays), 3)).copy()
    if hit.any():
        points = eye + rays[hit] * t[hit, None]
        normal = gradient(node, points)
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-12)[:, None]
        view = -rays[hit]
        lambert = np.clip(np.einsum("ij,ij->i", normal, view), 0, 1)
        specular = 0.3 * lambert ** 20  # headlight: the half vector is the view direction
        if color is not None:
            base = np.broadcast_to(_rgb(color), points.shape)
        else:
            from sdf.eval.color import colors

            base = colors(node, points)
            base = np.broadcast_to(_rgb(DEFAULT_COLOR), points.shape) if base is None else base
        image[hit] = np.clip(base * (0.15 + 0.85 * lambert[:, None]) + specular[:, None], 0, 1)
    return np.rint(image.reshape(height, width, 3) * 255).astype(np.uint8)


def trace(node: n.Node, bounds=None, **view) -> bytes:
    """The sphere-traced picture as PNG bytes (options as :func:`trace_image`).

    >>> import sdf
    >>> png = trace(sdf.load({"type": "sphere", "radius": 1}), width=64, height=48)
    >>> png[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
    True
    """
    return _png(trace_image(node, bounds, **view))
