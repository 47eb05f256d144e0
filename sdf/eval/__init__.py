"""Evaluators: what a node tree computes, one module per kind, one small function per node type.

- ``point``: field values at points (N, 3) → (N,), chunked; ``batch``: many like children at once.
- ``gradient``: analytic gradients (and vertex normals).
- ``interval``: sound bounds of the field over boxes; ``prune``: the tree restricted to a box.
- ``bounds``: a box that holds every point where f ≤ pad; ``slope``: Lipschitz bounds.
- ``curves`` and ``kernels``: the skeletal curves' distances and the blending kernels they share.

Each evaluator dispatches on the node's class (``functools.singledispatch``); ``REGISTRIES``
names them so a test can check that every node type has a rule in each, or a named fallback.
"""

from sdf.eval.bounds import bounds
from sdf.eval.gradient import gradient
from sdf.eval.point import evaluate

__all__ = ["bounds", "evaluate", "gradient"]
