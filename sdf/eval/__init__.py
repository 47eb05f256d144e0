"""Evaluators: what a node tree computes, one module per kind, one small function per node type.

- ``point``: field values at points (N, 3) → (N,), chunked; ``batch``: many like children at once.
- ``gradient``: analytic gradients (and vertex normals).
- ``interval``: sound bounds of the field over boxes; ``prune``: the tree restricted to a box.
- ``bounds``: a box that holds every point where f ≤ pad; ``slope``: Lipschitz bounds.
- ``curves``, ``segments`` and ``kernels``: the skeletal curves' samples, their segments' distances
  (pruned per point by a segment index) and the blending kernels they share.
- ``color``: the surface colour at points (SPEC §6.3), for a mesh's vertices.

Each evaluator dispatches on the node's class (``functools.singledispatch``; ``batch`` keeps a
dict, ``prune`` tests with isinstance); ``REGISTRIES`` names them so a test can check that every
node type has a rule in each, or a named fallback. ``redistance``'s rules need the mesher, so
they live in ``sdf.mesh.redistance`` and are registered when ``sdf.mesh`` is imported.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

from sdf import nodes as n
from sdf.eval import triangles as _triangles  # noqa: F401  (registers TriangleMesh's rules)
from sdf.eval.batch import BATCH_EVALUATORS
from sdf.eval.bounds import bounds
from sdf.eval.color import _rule as _color_rule
from sdf.eval.gradient import _vg, gradient
from sdf.eval.interval import _interval
from sdf.eval.point import evaluate, field
from sdf.eval.slope import lipschitz


class Registry(NamedTuple):
    """Where one evaluator keeps its per-type rules, and the types it leaves to a fallback.

    ``rules`` is a ``functools.singledispatch`` function (a rule is a registration other than
    the one for ``object``), a dict keyed by node class, or a tuple of the classes an
    ``isinstance`` chain handles. ``leaves`` are the classes deliberately without a rule: they go
    to ``fallback``, for ``reason``.
    """

    rules: Callable | Mapping[type, Callable] | tuple[type, ...]
    fallback: str = ""
    leaves: tuple[type[n.Node], ...] = ()
    reason: str = ""

    def has_rule(self, cls: type) -> bool:
        """Whether ``cls`` (or a base of it) has its own rule here."""
        if isinstance(self.rules, tuple):
            return issubclass(cls, self.rules)
        if isinstance(self.rules, Mapping):
            return cls in self.rules
        return self.rules.dispatch(cls) is not self.rules.dispatch(object)


# The node types in three groups, for the registries that leave whole groups to a fallback.
_LEAVES = (n.Sphere, n.Ellipsoid, n.Box, n.Cylinder, n.Cone, n.Capsule, n.Torus, n.Plane,
           n.Superellipsoid, n.Gyroid, n.SchwarzP, n.Diamond, n.Skeleton, n.TriangleMesh)  # no children
_NARY = (n.Blend, n.Union, n.Intersection, n.Difference)  # any number of children
_FIXED = (n.Complement, n.Morph, n.Shell, n.Offset, n.Transform, n.Twist, n.Bend, n.Taper, n.Mirror,
          n.Repeat, n.Redistance)  # one child (morph: exactly two)

REGISTRIES: dict[str, Registry] = {
    "point": Registry(field),  # every type: there is no fallback (it raises TypeError)
    "interval": Registry(_interval),
    "bounds": Registry(bounds),
    "slope": Registry(lipschitz),
    "gradient": Registry(
        _vg, fallback="central differences of the node's field (gradient.central_difference)",
        leaves=(n.Cone, n.Ellipsoid, n.Superellipsoid, n.Twist, n.Bend, n.Taper, n.Repeat),
        reason="no analytic rule written: cone and ellipsoids are differenced "
               "(six field evaluations a point); twist, bend, taper and repeat would need the chain "
               "rule through the warp"),
    "batch": Registry(
        BATCH_EVALUATORS, fallback="one child at a time by point.field (batch.batched_values)",
        leaves=tuple(c for c in (*_LEAVES, *_NARY, *_FIXED) if c not in BATCH_EVALUATORS),
        reason="only types that come in the hundreds under one boolean (spheres, capsules) repay "
               "stacking their parameters into (C, N) arrays"),
    "color": Registry(
        _color_rule, fallback="the leaf's own colour, else the default #d9a441 (color.linear)",
        leaves=_LEAVES,
        reason="a node without children has no colours to choose or mix: its colour is its own "
               "or the one above it"),
    "prune": Registry(
        _NARY,  # the classes that prune.assess tests for with isinstance
        fallback="interval() of the whole node, with no mask (prune.assess)",
        leaves=(*_LEAVES, *_FIXED),
        reason="only n-ary nodes have children that can be dropped inside a box"),
}

__all__ = ["REGISTRIES", "Registry", "bounds", "evaluate", "gradient"]
