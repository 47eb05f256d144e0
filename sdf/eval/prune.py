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
from sdf.eval import blend_kernels
from sdf.eval.batch import union_assess
from sdf.eval.interval import boolean_ranges, interval, min_interval, potential_interval
from sdf.eval.tape import tape_for
from sdf.jit import ENABLED as JIT

TAPE = JIT  # trees on a tape (sdf.eval.tape) are bounded by its compiled interval pass

MARGIN = 1e-6  # absolute slack on comparisons: above float32 rounding of fields of size ~10,
               # far below any smoothing radius or grid step that matters


def assess(node: n.Node, center: np.ndarray, half: np.ndarray):
    """Field bounds over each box and, for n-ary nodes, the (children, boxes) mask of the
    children that may affect each box (None for other nodes) — from one set of child ranges."""
    tape = tape_for(node, np.dtype(np.float64)) if TAPE else None
    if tape is not None:
        return tape.ranges(center, half, MARGIN)
    if isinstance(node, n.Blend):
        if JIT and blend_kernels.fusible(node):  # short skeletons only: one compiled pass
            return blend_kernels.assess(node, center, half)
        ranges = [potential_interval(c, center, half, node) for c in node.children]
        total_lo = np.sum([lo for lo, _ in ranges], axis=0)
        total_hi = np.sum([hi for _, hi in ranges], axis=0)
        mask = np.array([(lo != 0) | (hi != 0) for lo, hi in ranges])
        return (node.iso - total_hi) * node.scale, (node.iso - total_lo) * node.scale, mask
    if isinstance(node, n.Union):
        fused = union_assess(node.children, center, half, node.smooth, MARGIN)  # spheres or capsules
        if fused is not None:
            return fused
    if isinstance(node, (n.Union, n.Intersection, n.Difference)):
        lo, hi = boolean_ranges(node, center, half)
        low, high = min_interval(lo, hi, node.smooth)
        mask = lo <= hi.min(axis=0) + node.smooth + MARGIN
        return (low, high, mask) if isinstance(node, n.Union) else (-high, -low, mask)
    low, high = interval(node, center, half)
    return low, high, None


def _subset(node: n.Node, keep: tuple[bool, ...]) -> n.Node:
    """The node restricted to the kept children, in their original order, with its colour (a
    node's colour overrides its subtree's, so the child that replaces it takes it: SPEC §6.3)."""
    out = _subset_shape(node, keep)
    if node.color is None or out.color == node.color:
        return out
    return dataclasses.replace(out, color=node.color)


def _subset_shape(node: n.Node, keep: tuple[bool, ...]) -> n.Node:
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


def restrict(node: n.Node, keep: np.ndarray) -> n.Node:
    """The n-ary ``node`` restricted to the children that ``keep`` (a bool per child) marks."""
    return node if keep.all() else _subset(node, tuple(bool(k) for k in keep))


def prune_masks(node: n.Node, mask: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Groups boxes by the children kept inside each: [(keep, box indices), ...].

    ``mask`` is the (children, boxes) mask from :func:`assess`.
    """
    if isinstance(node, n.Blend):
        mask[:, ~mask.any(axis=0)] = True  # a blend with nothing in reach: keep it as it is
    packed = np.ascontiguousarray(np.packbits(mask, axis=0).T)  # one row of bytes per box
    _, first, inverse = np.unique(packed.view(f"V{packed.shape[1]}").ravel(), return_index=True,
                                  return_inverse=True)
    inverse = inverse.reshape(-1)
    return [(mask[:, box].copy(), np.flatnonzero(inverse == g)) for g, box in enumerate(first)]


def prune(node: n.Node, mask: np.ndarray) -> list[tuple[n.Node, np.ndarray]]:
    """Groups boxes by the simplified node valid inside each: [(node, box indices), ...]."""
    return [(restrict(node, keep), boxes) for keep, boxes in prune_masks(node, mask)]


def _mergeable(parent: n.Node, index: int, child: n.Node) -> bool:
    """Can ``child`` (at ``index``) be spliced into the sharp boolean ``parent``?"""
    if not isinstance(child, (n.Union, n.Intersection, n.Difference)) or child.smooth > 0:
        return False
    if isinstance(parent, n.Union):
        return isinstance(child, n.Union)
    if isinstance(parent, n.Intersection):
        return isinstance(child, n.Intersection)
    # a − (b ∪ c) = a − b − c; (a − b) − c = a − b − c
    return isinstance(child, n.Union) if index > 0 else isinstance(child, n.Difference)


def _coloured_children(node: n.Node) -> tuple[n.Node, ...]:
    """The children of a boolean that is spliced into its parent, each with the boolean's colour
    when it has one (its colour overrides theirs, SPEC §6.3)."""
    if node.color is None:
        return node.children
    return tuple(c if c.color == node.color else dataclasses.replace(c, color=node.color)
                 for c in node.children)


def flatten(node: n.Node) -> n.Node:
    """Merges nested sharp booleans into one n-ary node, so root pruning reaches their children.

    min(a, min(b, c)) = min(a, b, c) and max(a, −min(b, c)) = max(a, −b, −c) exactly in floating
    point (min and max round nothing), so the flattened tree gives bit-identical values.
    """
    if not isinstance(node, (n.Union, n.Intersection, n.Difference)) or node.smooth > 0:
        return node
    merged: list[n.Node] = []
    for i, child in enumerate(flatten(c) for c in node.children):
        merged.extend(_coloured_children(child) if _mergeable(node, i, child) else (child,))
    return dataclasses.replace(node, children=tuple(merged))


def primitive_count(node: n.Node) -> int:
    """Leaves of the tree: the primitives one evaluation of this node costs."""
    children = node.children_nodes()
    return 1 if not children else sum(primitive_count(c) for c in children)
