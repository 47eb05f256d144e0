"""A tree flattened into a tape: its field and gradient in one compiled pass (sdf.eval.tape_kernels).

A CSG tree evaluated by numpy makes a call per node and per temporary on every chunk: at 256³
the benchmark's CSG part spent most of its sampling and nearly all of its normals in those small
calls. ``tape_for(node, dtype)`` lists the nodes children first, each with its constants made by
the same numpy operations as its reference evaluator, and the kernels run that list over a block
of points at a time. The values and gradients are the references' to the last bit, so a tape may stand in for
them anywhere (the dense grid, the sparse leaves, the normals, dual's Hermite data) and sparse
still equals dense.

Lattices (``EXTERNAL``) that sit in the tree's own frame (under no transform or mirror) are the
tape's inputs: their own evaluators (the grid's axis tables, numpy's trigonometry) compute their
values, gradients or box bounds for a chunk of points first, and the tape does the rest of the
tree around them (S4's gyroid cut by a sphere). A lattice whose thickness alone follows a map
the tape has instructions for (a sphere, a CSG tree) is, in float64 tapes, the instruction
GRADED_SHEET over two slots: its uniform network (an input) and the map (instructions), its
float64 ``Graded.at`` arithmetic and the graded rules' sheet, gradient and bounds. Trees with
any other node outside ``SUPPORTED`` (blends, skeletons, warps that bend space, other graded
parameters, meshes) keep the numpy evaluators: ``tape_for`` returns None.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from sdf import nodes as n
from sdf.eval import tape_kernels as tk
from sdf.eval.batch import _row, homogeneous
from sdf.nodes.graded import OVER_SLACK, is_graded
from sdf.nodes.warps import AXIS_INDEX

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
PRIMITIVES = {n.Sphere: tk.SPHERE, n.Capsule: tk.CAPSULE, n.Box: tk.BOX, n.Cylinder: tk.CYLINDER,
              n.Torus: tk.TORUS, n.Plane: tk.PLANE}
BOOLEAN_KINDS = {n.Union: tk.UNION, n.Intersection: tk.INTERSECTION, n.Difference: tk.DIFFERENCE}
SUPPORTED = frozenset((*PRIMITIVES, *BOOLEAN_KINDS, n.Transform, n.Mirror, n.Complement, n.Offset, n.Shell,
                       n.Morph))
EXTERNAL = frozenset((n.Gyroid, n.SchwarzP, n.Diamond))  # inputs, at the tree's own frame only
EXTERNAL_CHUNK = 1 << 16  # points per pass where a tape has inputs: bounded memory for them
FUSED_UNION_MIN = 3  # a root union of this many spheres (or capsules) keeps its own fused kernel


def _memo_by_node(fn):
    """``fn(node, *rest)`` remembered for as long as ``node`` lives (weakly: a service's scenes,
    mesh nodes with their big arrays among them, must not outlive their requests in a cache)."""
    memo: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def cached(node, *rest):
        answers = memo.get(node)
        if answers is None:
            answers = memo.setdefault(node, {})
        if rest not in answers:
            answers[rest] = fn(node, *rest)
        return answers[rest]

    cached.__wrapped__ = fn
    cached.__doc__ = fn.__doc__
    return cached


@dataclass(frozen=True)
class Tape:
    """A tree's instructions (``ops``, children lists ``kids``), constants in one dtype
    (``params``; sphere and capsule rows in ``rows``), the slot of the root's value, the
    numbers of value slots and point frames the kernels need, and the leaves whose values come
    in from their own evaluators (``externals``, EXTERNAL instruction e reads row e)."""

    ops: np.ndarray
    kids: np.ndarray
    params: np.ndarray
    rows: np.ndarray
    root: int
    slots: int
    frames: int
    externals: tuple = ()

    def _parts(self, count: int):
        """Slices of the points, each one kernel call (one whole call where there are no inputs)."""
        step = EXTERNAL_CHUNK if self.externals else max(count, 1)
        return [slice(start, min(start + step, count)) for start in range(0, max(count, 1), step)]

    def values(self, points: np.ndarray) -> np.ndarray:
        """The field at ``points`` (N, 3) of the tape's dtype."""
        from sdf.eval.point import field

        p = np.ascontiguousarray(points, dtype=self.params.dtype)
        out = np.empty(len(p), dtype=p.dtype)
        block = min(tk.BLOCK, max(len(p), 1))
        V, F = np.empty((self.slots, block), p.dtype), np.empty((self.frames, 3, block), p.dtype)
        for part in self._parts(len(p)):
            X = np.empty((len(self.externals), part.stop - part.start), p.dtype)
            for e, leaf in enumerate(self.externals):
                X[e] = field(leaf, p[part])
            tk.values(self.ops, self.kids, self.params, self.rows, self.root, p[part], X, V, F, out[part])
        return out

    def ranges(self, center: np.ndarray, half: np.ndarray, margin: float):
        """``sdf.eval.prune.assess`` over boxes: (low, high, mask), mask None unless the root is
        a boolean (a float64 tape)."""
        center = np.ascontiguousarray(center, dtype=np.float64)
        half = np.ascontiguousarray(half, dtype=np.float64)
        m = len(center)
        block = min(tk.BLOCK, max(m, 1))
        boolean = self.ops[-1, 0] == tk.BOOLEAN
        low, high = np.empty(m), np.empty(m)
        mask = np.empty((self.ops[-1, 3] if boolean else 0, m), dtype=bool)
        XLO, XHI = np.empty((len(self.externals), m)), np.empty((len(self.externals), m))
        if self.externals:
            from sdf.eval.interval import interval

            for e, leaf in enumerate(self.externals):
                XLO[e], XHI[e] = interval(leaf, center, half)
        tk.ranges(self.ops, self.kids, self.params, self.rows, self.root, center, half, XLO, XHI,
                  np.empty((self.slots, block)), np.empty((self.slots, block)), np.empty((self.frames, 7, block)),
                  float(margin), low, high, mask)
        return low, high, (mask if boolean else None)

    def gradients(self, points: np.ndarray, unit: bool = False,
                  eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """The field and its gradient (unit normals with ``unit``) at ``points``; a float64 tape.
        ``eps``: the step of central differences where an input's evaluator needs them."""
        from sdf.eval.gradient import leaf_value_gradient

        p = np.ascontiguousarray(points, dtype=np.float64)
        values, out = np.empty(len(p)), np.empty((len(p), 3))
        block = min(tk.BLOCK, max(len(p), 1))
        V, G, F = np.empty((self.slots, block)), np.empty((self.slots, 3, block)), np.empty((self.frames, 3, block))
        for part in self._parts(len(p)):
            count = part.stop - part.start
            X, XG = np.empty((len(self.externals), count)), np.empty((len(self.externals), count, 3))
            for e, leaf in enumerate(self.externals):
                X[e], XG[e] = leaf_value_gradient(leaf, p[part], eps)
            tk.gradients(self.ops, self.kids, self.params, self.rows, self.root, p[part], X, XG, V, G, F, unit,
                         values[part], out[part])
        return values, out


@_memo_by_node  # pruned trees are new roots over the same subtrees
def supported(node: n.Node, moved: bool = False) -> bool:
    """Whether every node of the tree has an instruction (exactly these types: a subclass may
    register evaluators of its own), or is an input at the tree's own frame (``moved``: under a
    transform or a mirror)."""
    if type(node) in EXTERNAL:
        return not moved
    if type(node) not in SUPPORTED:
        return False
    if isinstance(node, n.Offset) and is_graded(node.distance):
        return False
    if isinstance(node, n.Shell) and is_graded(node.thickness):
        return False
    inner = moved or type(node) in (n.Transform, n.Mirror)
    return all(supported(c, inner) for c in node.children_nodes())


def graded_sheet(node: n.Node, dtype) -> bool:
    """Whether the tape in ``dtype`` runs this lattice as GRADED_SHEET: float64 (its map's
    arithmetic is float64, as ``Graded.at``'s), the thickness alone graded, and a map the tape
    has instructions for at the lattice's frame (a mesh or a blend map keeps the lattice an
    input, its own evaluators)."""
    return (type(node) in EXTERNAL and np.dtype(dtype) == np.float64 and node.thickness_graded
            and supported(node.thickness.field))


@_memo_by_node
def tape_for(node: n.Node, dtype) -> Tape | None:
    """The tree's tape in ``dtype`` (float32 or float64), or None where a node has no
    instruction, where the root is an input itself or where the root is a union that
    ``sdf.eval.batch`` fuses already."""
    if (type(node) in EXTERNAL and not graded_sheet(node, dtype)) or not supported(node):
        return None
    if isinstance(node, n.Union) and len(node.children) >= FUSED_UNION_MIN and homogeneous(node.children):
        return None
    builder = _Builder(np.dtype(dtype))
    root = builder.emit(node, 0)
    return builder.tape(root)


@_memo_by_node
def _node_constants(node: n.Node, dtype: np.dtype) -> np.ndarray:
    """A primitive's or a transform's constants in ``dtype``, made as its reference evaluator
    makes them (cached: pruned trees share their leaves and transforms)."""
    vec, scalar = (lambda v: np.asarray(v, dtype=dtype)), dtype.type
    if isinstance(node, n.Box):  # as sdf.eval.point._box passes them to its kernel
        parts = (vec(node.center), vec(node.size) * 0.5 - node.rounding, scalar(node.rounding))
    elif isinstance(node, n.Cylinder):
        parts = (vec(node.center), scalar(node.radius), scalar(node.height * 0.5))
    elif isinstance(node, n.Torus):
        parts = (vec(node.center), scalar(node.major_radius), scalar(node.minor_radius))
    elif isinstance(node, n.Plane):
        parts = (vec(node.normal), scalar(node.offset))
    else:  # Transform: t, R, s, min(s) for values; min(s)/s for gradients; M = S⁻¹ Rᵀ for boxes
        box_map = np.asarray(node.rotation).T / np.asarray(node.scale)[:, None]
        parts = (vec(node.translate), vec(node.rotation), vec(node.scale), scalar(min(node.scale)),
                 min(node.scale) / np.asarray(node.scale), box_map)
    return np.concatenate([np.asarray(v, dtype=dtype).reshape(-1) for v in parts])


class _Builder:
    """Emits a tree's instructions children first; each node's value gets a slot of its own."""

    def __init__(self, dtype: np.dtype):
        self.dtype = dtype
        self.ops: list[tuple[int, ...]] = []
        self.kids: list[int] = []
        self.params: list[np.ndarray] = [np.array([0.0, 1.0, np.inf, -1.0], dtype=dtype)]
        self.size = 4
        self.rows: list[tuple[float, ...]] = []
        self.slots = 0
        self.frames = 1
        self.externals: list[n.Node] = []

    def tape(self, root: int) -> Tape:
        rows = np.array(self.rows or [(0.0,) * 8], dtype=np.float64).astype(self.dtype)
        return Tape(np.array(self.ops, dtype=np.int64).reshape(-1, 6), np.array(self.kids or [0], dtype=np.int64),
                    np.concatenate(self.params), np.ascontiguousarray(rows), root, self.slots, self.frames,
                    tuple(self.externals))

    def _constants(self, *values) -> int:
        """Appends Python numbers, each rounded to the dtype (as numpy rounds a Python operand);
        their offset."""
        return self._block(np.array(values, dtype=self.dtype))

    def _block(self, block: np.ndarray) -> int:
        """Appends a block of constants in the dtype; its offset."""
        offset = self.size
        self.params.append(block)
        self.size += len(block)
        return offset

    def _slot(self) -> int:
        self.slots += 1
        return self.slots - 1

    def _frame(self) -> int:
        self.frames += 1
        return self.frames - 1

    def emit(self, node: n.Node, frame: int) -> int:
        """The instructions of ``node`` evaluated at ``frame``; the slot of its value."""
        kind = type(node)
        if kind in PRIMITIVES:
            return self._primitive(node, frame)
        if kind in EXTERNAL and graded_sheet(node, self.dtype):  # the sheet of an input network
            m = node.thickness
            network = self.emit(node.network, frame)
            level = self.emit(m.field, frame)
            o = self._constants(m.a, m.b - m.a, m.u, m.v - m.u, m.v, (m.v - m.u) / (m.b - m.a),
                                OVER_SLACK * max(abs(m.u), abs(m.v)))
            return self._op(tk.GRADED_SHEET, network, level, 0, o)
        if kind in EXTERNAL:  # frame 0 (supported): its values are the points' own
            self.externals.append(node)
            return self._op(tk.EXTERNAL, len(self.externals) - 1, 0, 0, 0)
        if kind in BOOLEAN_KINDS:
            slots = [self.emit(c, frame) for c in node.children]
            start = len(self.kids)
            self.kids += slots
            k = node.smooth
            o = self._constants(k, k * 0.25, 1.0 if k > 0 else 0.0)
            return self._op(tk.BOOLEAN, start, len(slots), BOOLEAN_KINDS[kind], o)
        if kind is n.Transform:
            return self._transform(node, frame)
        if kind is n.Mirror:
            axes = sum(1 << AXIS_INDEX[a] for a in node.axes)
            inner = self._frame()
            self.ops.append((tk.ENTER_MIRROR, inner, frame, 0, axes, 0))
            child = self.emit(node.child, inner)
            return self._op(tk.LEAVE_MIRROR, child, frame, axes, 0)
        if kind is n.Complement:
            return self._op(tk.COMPLEMENT, self.emit(node.child, frame), 0, 0, 0)
        if kind is n.Offset:
            return self._op(tk.OFFSET, self.emit(node.child, frame), 0, 0, self._constants(node.distance))
        if kind is n.Shell:
            return self._op(tk.SHELL, self.emit(node.child, frame), 0, 0,
                            self._constants(node.thickness * 0.5))
        a, b = (self.emit(c, frame) for c in node.children)  # Morph
        o = self._constants(1.0 - node.t, node.t)
        return self._op(tk.MORPH, a, b, 0, o)

    def _op(self, op: int, a: int, b: int, c: int, o: int) -> int:
        slot = self._slot()
        self.ops.append((op, slot, a, b, c, o))
        return slot

    def _primitive(self, node: n.Node, frame: int) -> int:
        op = PRIMITIVES[type(node)]
        if op in (tk.SPHERE, tk.CAPSULE):
            row = _row(node)
            self.rows.append(tuple(row) + (0.0,) * (8 - len(row)))
            return self._op(op, frame, len(self.rows) - 1, 0, 0)
        o = self._block(_node_constants(node, self.dtype))
        return self._op(op, frame, 0, 0, o)

    def _transform(self, node: n.Transform, frame: int) -> int:
        """Enter: q = S⁻¹ Rᵀ (p − t) in a frame of its own; leave: min(s)·f, R·(g·min(s)/s)."""
        flags = (tk.ROTATED if node.rotation != IDENTITY else 0) | (tk.SCALED if node.scale != (1.0, 1.0, 1.0) else 0)
        o = self._block(_node_constants(node, self.dtype))
        inner = self._frame()
        self.ops.append((tk.ENTER_TRANSFORM, inner, frame, 0, flags, o))
        child = self.emit(node.child, inner)
        return self._op(tk.LEAVE_TRANSFORM, child, 0, flags, o)
