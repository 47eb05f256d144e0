"""Per-region tree pruning ("tape shortening"): drop children that cannot affect a box.

Inside a box, a child of a (smooth) minimum whose range lies k or more above the smallest upper
bound adds exactly 0 to the n-ary smooth minimum, and a blend child whose potential is exactly
0 over the box adds exactly 0 to the sum; removing them (keeping the order of the rest) leaves
the field values bit-identical, which is what lets the sparse mesher equal the dense one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sdf import nodes as n
from sdf.interval import boolean_ranges, potential_interval

MARGIN = 1e-9  # absolute slack on comparisons, far above rounding, far below any grid step


def _keep_mask(node: n.Node, center: np.ndarray, half: np.ndarray) -> np.ndarray | None:
    """(children, boxes) mask of the children that may affect each box, or None."""
    if isinstance(node, n.Blend):
        ranges = [potential_interval(c, center, half, node) for c in node.children]
        return np.array([(lo != 0) | (hi != 0) for lo, hi in ranges])
    if isinstance(node, (n.Union, n.Intersection, n.Difference)):
        lo, hi = boolean_ranges(node, center, half)
        return lo <= hi.min(axis=0) + node.smooth + MARGIN
    return None


def _subset(node: n.Node, keep: tuple[bool, ...]) -> n.Node:
    """The node restricted to the kept children, in their original order."""
    kept = tuple(c for c, k in zip(node.children, keep) if k)
    if isinstance(node, n.Blend):
        return dataclasses.replace(node, children=kept)
    if isinstance(node, n.Difference):
        first, rest = keep[0], kept[1:] if keep[0] else kept
        if first:
            return dataclasses.replace(node, children=kept) if rest else node.children[0]
        negated = tuple(n.Complement(child=c) for c in rest)  # max(−b, …) without the first
        return negated[0] if len(negated) == 1 else n.Intersection(children=negated, smooth=node.smooth)
    return kept[0] if len(kept) == 1 else dataclasses.replace(node, children=kept)


def prune(node: n.Node, center: np.ndarray, half: np.ndarray) -> list[tuple[n.Node, np.ndarray]]:
    """Groups the boxes by the simplified node valid inside each: [(node, box indices), ...]."""
    everything = np.arange(len(center))
    mask = _keep_mask(node, center, half)
    if mask is None or len(center) == 0:
        return [(node, everything)]
    if isinstance(node, n.Blend):
        mask[:, ~mask.any(axis=0)] = True  # a blend with nothing in reach: keep it as it is
    patterns, inverse = np.unique(mask.T, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    groups = []
    for g, pattern in enumerate(patterns):
        keep = tuple(bool(k) for k in pattern)
        variant = node if all(keep) else _subset(node, keep)
        groups.append((variant, np.flatnonzero(inverse == g)))
    return groups


def primitive_count(node: n.Node) -> int:
    """Leaves of the tree: the primitives one evaluation of this node costs."""
    children = node.children_nodes()
    return 1 if not children else sum(primitive_count(c) for c in children)
