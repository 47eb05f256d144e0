"""Colour evaluation: ``colors(node, points)`` → the surface colour at each point (SPEC §6.3).

A node's own ``color`` overrides its subtree; a leaf without one (or one above) is ``DEFAULT``.
A sharp boolean takes the colour of the child whose value it returns (a cut wall is the
cutter's), a smooth one mixes the two children its smooth minimum takes with the minimum's own
weight, a blend mixes by the children's potentials, a morph by t; the other operators pass the
colour of the child at the point where they sample it. Colours are mixed in linear light.

It is meant for a mesh's final vertices, not for the grid: a subtree without any colour is one
constant and costs nothing, and the points are grouped into tiles over which the tree is pruned
as the sparse mesher prunes it (``sdf.eval.prune``), so a wide union evaluates only the children
that can win in each tile. A dropped child never wins, and its weight in a smooth minimum or a
blend is exactly 0, so pruning does not change a colour.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache, singledispatch

import numpy as np

from sdf import nodes as n
from sdf.eval.point import (
    CHUNK,
    boolean_rows,
    child_values,
    field,
    potential,
    repeat_points,
    transform_points,
    warp_points,
)

DEFAULT_HEX = "#d9a441"
DEFAULT = tuple(int(DEFAULT_HEX[i : i + 2], 16) / 255.0 for i in (1, 3, 5))  # sRGB, 0..1
TILES = 10  # tiles along the longest side of the points' box, for pruning
TILE_MIN_POINTS = 4096  # fewer points than this are coloured by the whole tree


def srgb_to_linear(c) -> np.ndarray:
    """sRGB in 0..1 → linear light (IEC 61966-2-1)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """Linear light in 0..1 → sRGB (the inverse of :func:`srgb_to_linear`), clipped to 0..1.

    Rows (N, 3) that repeat the row before them (a mesh's vertices in one node's colour follow
    each other) are converted once per run: the power is the costly part, and the result is
    the same, row for row."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    if c.ndim == 2 and c.shape[1] == 3 and len(c) > 1:
        differs = c[1:] != c[:-1]
        heads = np.flatnonzero(np.r_[True, differs[:, 0] | differs[:, 1] | differs[:, 2]])
        if len(heads) <= len(c) // 2:
            return np.repeat(_to_srgb(c[heads]), np.diff(np.r_[heads, len(c)]), axis=0)
    return _to_srgb(c)


def _to_srgb(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def shape_children(node: n.Node) -> tuple[n.Node, ...]:
    """The children that make the surface (not the nodes of graded parameters)."""
    if hasattr(node, "children"):
        return tuple(node.children)
    return (node.child,) if hasattr(node, "child") else ()


@lru_cache(maxsize=4096)
def has_color(node: n.Node) -> bool:
    """Whether the node or any node of its shape has its own ``color``."""
    return node.color is not None or any(has_color(c) for c in shape_children(node))


def colors(node: n.Node, points, chunk: int = CHUNK, threads: int = 1) -> np.ndarray | None:
    """The sRGB colour (N, 3) in 0..1 of the surface of ``node`` at ``points`` (N, 3), or None
    when no node of the tree has a colour. With ``threads`` > 1 the pieces of points (at most
    ``chunk`` each) are coloured side by side: a point's colour depends on that point alone.

    >>> from sdf.nodes import Box, Sphere
    >>> red = Sphere(radius=1.0, color=(1.0, 0.0, 0.0))
    >>> blue = Box(size=(1.0, 1.0, 1.0), color=(0.0, 0.0, 1.0))
    >>> colors(red - blue, [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]).round(3).tolist()
    [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    >>> colors(Sphere(radius=1.0), [[1.0, 0.0, 0.0]]) is None
    True
    """
    if not has_color(node):
        return None
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if node.color is not None:  # the root's colour is every point's: one conversion, not N
        return np.repeat(linear_to_srgb(_linear_color(tuple(node.color))[None, :]), len(pts), axis=0)
    out = np.empty((len(pts), 3))
    pieces = []
    for tree, index in _pruned(node, pts):
        step = min(chunk, max(TILE_MIN_POINTS, -(-len(index) // threads)))  # every thread a share
        pieces += [(tree, index[start : start + step]) for start in range(0, len(index), step)]

    def paint(piece):
        tree, part = piece
        out[part] = linear(tree, pts[part])

    if threads > 1 and len(pieces) > 1:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(paint, pieces))
    else:
        for piece in pieces:
            paint(piece)
    return linear_to_srgb(out)


def _pruned(node: n.Node, pts: np.ndarray):
    """[(tree, point indices)]: the tree pruned for each tile of points (sdf.eval.prune)."""
    from sdf.eval.prune import assess, flatten, prune

    everything = [(node, np.arange(len(pts)))]
    root = flatten(node)
    if len(pts) < TILE_MIN_POINTS or not isinstance(root, (n.Union, n.Intersection, n.Difference, n.Blend)):
        return everything
    # per column: a strided reduction along axis 0 of (N, 3) is ~8x slower
    lo = np.array([pts[:, k].min() for k in range(3)])
    hi = np.array([pts[:, k].max() for k in range(3)])
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return everything
    size = max(float((hi - lo).max()), 1e-12) / TILES
    cell = np.minimum(((pts - lo) / size).astype(np.int16), TILES - 1)  # TILES³ < 2¹⁵
    tile_id = (cell[:, 0] * TILES + cell[:, 1]) * TILES + cell[:, 2]
    order = np.argsort(tile_id, kind="stable")  # a radix sort for 16-bit integers
    counts = np.bincount(tile_id, minlength=TILES**3)
    tiles = np.flatnonzero(counts)
    starts = np.concatenate([[0], np.cumsum(counts)])
    ijk = np.stack([tiles // (TILES * TILES), tiles // TILES % TILES, tiles % TILES], axis=1)
    half = np.full((len(tiles), 3), size * 0.5 * (1 + 1e-9))
    mask = assess(root, lo + (ijk + 0.5) * size, half)[2]
    return [(tree, np.concatenate([order[starts[t] : starts[t + 1]] for t in tiles[boxes]]))
            for tree, boxes in prune(root, mask)]


@lru_cache(maxsize=4096)
def _linear_color(color: tuple[float, float, float]) -> np.ndarray:
    """One node's colour in linear light (computed once per colour)."""
    out = srgb_to_linear(color)
    out.flags.writeable = False
    return out


def _constant(color, count: int) -> np.ndarray:
    return np.broadcast_to(_linear_color(tuple(color)), (count, 3))


def linear(node: n.Node, p: np.ndarray) -> np.ndarray:
    """Linear-light colour (N, 3) of ``node``'s surface at ``p`` (one chunk)."""
    if node.color is not None:
        return _constant(node.color, len(p))
    if not has_color(node):
        return _constant(DEFAULT, len(p))
    return _rule(node, p)


@singledispatch
def _rule(node: n.Node, p: np.ndarray) -> np.ndarray:
    """The colour of a node without a colour of its own over a coloured subtree."""
    return _constant(DEFAULT, len(p))  # a leaf: has_color is its own colour, handled by linear()


def _palette(children) -> tuple[np.ndarray, list[bool]]:
    """(C, 3) linear colours of the children that are one colour throughout (zeros for the rest),
    and which those are."""
    rows = [_flat_colour(c) for c in children]
    return np.array([(0.0, 0.0, 0.0) if r is None else r for r in rows]), [r is not None for r in rows]


@lru_cache(maxsize=65536)
def _flat_colour(node: n.Node) -> tuple[float, float, float] | None:
    """The node's linear colour if it is one colour throughout (its own, or the default over a
    subtree without any), else None."""
    if node.color is None and has_color(node):
        return None
    return tuple(_linear_color(DEFAULT if node.color is None else node.color).tolist())


def min_pair(rows: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows a (smooth) minimum over ``rows`` (C, N) takes at each point: the smallest, the
    second smallest and the second's weight (0 for a sharp minimum).

    ``point.reduce_min``'s smooth minimum m − k/4·h² of the two smallest values m ≤ m₂,
    h = max(k − (m₂ − m), 0)/k, is the same value as mix(m₂, m, 1 − h/2) − k·(h/2)(1 − h/2): the
    second smallest takes h/2, the smallest 1 − h/2 (equal values: half each).
    """
    first = np.argmin(rows, axis=0)
    if k <= 0 or len(rows) == 1:
        return first, first, np.zeros(rows.shape[1])
    columns = np.arange(rows.shape[1])
    masked = rows.copy()
    masked[first, columns] = np.inf
    second = np.argmin(masked, axis=0)
    h = np.maximum(k - (masked[second, columns] - rows[first, columns]), 0.0) / k
    return first, second, 0.5 * h


@_rule.register
def _boolean(node: n.Union | n.Intersection | n.Difference, p):
    first, second, w = min_pair(boolean_rows(node, child_values(node, p)), node.smooth)
    palette, flat = _palette(node.children)
    # Only the two children taken, whatever the others: a pruned child list gives the same colours.
    out = (1.0 - w)[:, None] * palette[first] + w[:, None] * palette[second]
    for i, child in enumerate(node.children):
        if flat[i]:
            continue
        taken = ((np.flatnonzero(first == i), 1.0 - w), (np.flatnonzero((second == i) & (w > 0)), w))
        for where, weight in taken:
            if where.size:
                out[where] += weight[where, None] * linear(child, p[where])
    return out


@_rule.register
def _blend(node: n.Blend, p):
    potentials = [potential(c, p, node) for c in node.children]
    total = np.zeros(len(p))
    for value in potentials:  # summed in order, as the field sums them: pruning adds only zeros
        total += value
    far = ~(total > 0)  # no potential reaches here (away from the surface): an equal mix
    total[far] = len(potentials)
    palette, flat = _palette(node.children)
    out = np.zeros((len(p), 3))
    for child, value, colour, one in zip(node.children, potentials, palette, flat):
        weight = np.where(far, 1.0, value) / total
        if one:
            out += weight[:, None] * colour
        elif (where := np.flatnonzero(weight)).size:
            out[where] += weight[where, None] * linear(child, p[where])
    return out


@_rule.register
def _morph(node: n.Morph, p):
    a, b = node.children
    return (1.0 - node.t) * linear(a, p) + node.t * linear(b, p)


@_rule.register
def _passed(node: n.Complement | n.Shell | n.Offset | n.Redistance, p):
    return linear(node.child, p)


@_rule.register
def _transform(node: n.Transform, p):
    return linear(node.child, transform_points(node, p))


@_rule.register
def _warp(node: n.Twist | n.Bend | n.Taper | n.Mirror, p):
    return linear(node.child, warp_points(node, p))


@_rule.register
def _repeat(node: n.Repeat, p):
    copies = list(repeat_points(node, p))
    if len(copies) == 1:
        return linear(node.child, copies[0])
    nearest = np.argmin([field(node.child, q) for q in copies], axis=0)  # the copy the union takes
    out = np.empty((len(p), 3))
    for i, q in enumerate(copies):
        where = np.flatnonzero(nearest == i)
        if len(where):
            out[where] = linear(node.child, q[where])
    return out
