"""Pruning inside a skeleton: per point, only the polyline segments that can give its minimum.

A thick polyline's field is a minimum over its segments (``sdf.eval.curves``). Evaluating every
segment at every point costs points × segments; most segments are far from most points. An
:class:`SegmentIndex`, built once per polyline and measure, cuts a cube around the polyline into
an adaptive grid (coarse cells split in eight while they hold more than ``TARGET`` candidates and
lie within reach of the surface) and keeps, per cell, the *candidates*: the segments whose
lower bound over the cell is no more than the smallest upper bound there. A segment left out can
never be below the minimum anywhere in its cell, so the minimum over a point's candidates is
the minimum over all segments — bit for bit, because each (point, segment) value is computed by
the same elementwise formula (:func:`segment_values`) whichever other segments are evaluated
beside it. Points outside the cube get every segment.

Bounds per (cell, segment), with c the cell's centre, R its half diagonal and d(c) the exact
distance from c to the segment: the distance from any point of the cell lies in
[max(d(c) − R, 0), d(c) + R] (distance to a set is 1-Lipschitz); the radius at the closest point
lies between the segment's end radii. The three measures are the distance, the distance minus
the radius (a skeleton's field) and the distance over the radius (a blend child's ratio).

Each cell's list runs nearest first, by its candidates' lower bounds, so the compiled minimum
stops at the first candidate whose bound lies above the point's minimum so far (by far more than
the rounding of either): the Catmull-Rom walk of the gallery at 256³ evaluates 39 % fewer
pairs (27.4 M → 16.9 M), with the same answer.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sdf.jit import ENABLED

if ENABLED:
    from sdf.eval import segment_kernels

INDEX_MIN_SEGMENTS = 8  # polylines with fewer segments are evaluated segment by segment
ROOT_CELLS = 4          # cells a side of the coarsest level
MAX_LEVELS = 5          # finest cells: ROOT_CELLS · 2^MAX_LEVELS a side (128), one int32 each
TARGET = 8              # a cell with more candidates than this is split ...
MIN_CELL = 0.25         # ... while its side is above MIN_CELL × the thinnest radius ...
REACH = 1.25            # ... and within REACH × the support (radius × falloff) of a candidate
MAX_PAIRS = 4_000_000   # (cell, candidate) pairs one level may hold: deeper levels stop there
MEASURE_CODES = {"distance": 0, "field": 1, "ratio": 2}  # segment_kernels.refine_level's


@dataclass(frozen=True)
class SegmentTable:
    """Per segment: start a, direction b − a, |b − a|² (1 for a point), start radius, radius change."""

    a: np.ndarray  # (S, 3)
    ba: np.ndarray  # (S, 3)
    length2: np.ndarray  # (S,)
    ra: np.ndarray  # (S,)
    dr: np.ndarray  # (S,)

    @staticmethod
    def of(polyline: np.ndarray, radii: np.ndarray) -> SegmentTable:
        if len(polyline) == 1:  # a point: one zero-length segment
            polyline, radii = np.vstack([polyline, polyline]), np.concatenate([radii, radii])
        a, ba = polyline[:-1], np.diff(polyline, axis=0)
        length2 = np.sum(ba * ba, axis=1)
        ba = np.where(length2[:, None] > 0, ba, 0.0)
        length2 = np.where(length2 > 0, length2, 1.0)
        return SegmentTable(np.ascontiguousarray(a), np.ascontiguousarray(ba), length2,
                            radii[:-1].copy(), np.diff(radii))

    def rows(self, dtype) -> np.ndarray:
        """(S, 9) rows in ``dtype``: ax, ay, az, bax, bay, baz, |ba|², ra, dr."""
        return np.column_stack([self.a, self.ba, self.length2, self.ra, self.dr]).astype(dtype)


def segment_values(q: np.ndarray, px, py, pz, measure: str):
    """The measure of segment rows q (9,) or (M, 9) at points px, py, pz: elementwise, in the
    points' dtype, the same operations in the same order wherever it is called. "squared" is
    the squared distance (its square root is "distance"), "field" distance − radius, "ratio"
    distance / radius."""
    pax, pay, paz = px - q[..., 0], py - q[..., 1], pz - q[..., 2]
    bax, bay, baz = q[..., 3], q[..., 4], q[..., 5]
    h = np.minimum(np.maximum((pax * bax + pay * bay + paz * baz) / q[..., 6], 0.0), 1.0)
    dx, dy, dz = pax - h * bax, pay - h * bay, paz - h * baz
    squared = dx * dx + dy * dy + dz * dz
    if measure == "squared":
        return squared
    radius = q[..., 7] + q[..., 8] * h
    return np.sqrt(squared) - radius if measure == "field" else np.sqrt(squared) / radius


def _children_numpy(cells: np.ndarray, seg: np.ndarray, length: np.ndarray, parents: np.ndarray):
    """segment_kernels.children on numpy: the eight children of each parent cell, each with the
    parent's candidates (cells, candidates, counts)."""
    first = np.cumsum(length) - length
    offsets = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    kid_cells = (cells[parents][:, None, :] * 2 + offsets[None]).reshape(-1, 3)
    kid_length = np.repeat(length[parents], 8)
    kid_first = np.repeat(first[parents], 8)
    run = np.arange(int(kid_length.sum())) - np.repeat(np.cumsum(kid_length) - kid_length, kid_length)
    return kid_cells, seg[np.repeat(kid_first, kid_length) + run], kid_length


def _distances(c: np.ndarray, seg: np.ndarray, table: SegmentTable) -> np.ndarray:
    """Exact distances (float64) from points c (M, 3) to segments seg (M,), pairwise."""
    pa = c - table.a[seg]
    ba = table.ba[seg]
    h = np.clip(np.sum(pa * ba, axis=1) / table.length2[seg], 0.0, 1.0)
    d = pa - h[:, None] * ba
    return np.sqrt(np.sum(d * d, axis=1))


class SegmentIndex:
    """Candidate segments per cell of an adaptive grid around one polyline, for one measure."""

    def __init__(self, polyline: np.ndarray, radii: np.ndarray, measure: str, falloff: float):
        self.table = SegmentTable.of(polyline, radii)
        self.measure = measure
        count = len(self.table.ra)
        r_end = np.stack([self.table.ra, self.table.ra + self.table.dr])
        self.r_min, self.r_max = r_end.min(axis=0), r_end.max(axis=0)
        low, high = polyline.min(axis=0), polyline.max(axis=0)
        self.reach = REACH * max(falloff, 1.0) * self.r_max  # per segment
        self.half = float(np.max(high - low)) / 2 + float(self.reach.max()) + 1e-9
        self.origin = (low + high) / 2 - self.half
        self.all = np.arange(count, dtype=np.int32)
        self._build()

    def _bounds(self, d: np.ndarray, big_r: float, seg: np.ndarray):
        lo_d, hi_d = np.maximum(d - big_r, 0.0), d + big_r
        if self.measure == "distance":
            return lo_d, hi_d
        if self.measure == "field":
            return lo_d - self.r_max[seg], hi_d - self.r_min[seg]
        return lo_d / self.r_max[seg], hi_d / self.r_min[seg]

    def _build(self) -> None:
        """Refines the root cells coarse to fine, then gathers the cells that stopped at each
        level into one grid at the finest level reached and their lists into one array."""
        cells = np.stack(np.meshgrid(*[np.arange(ROOT_CELLS)] * 3, indexing="ij"), -1).reshape(-1, 3)
        self._final: dict[int, list] = {}
        self._refine(0, cells, np.tile(self.all, len(cells)), np.full(len(cells), len(self.all)))
        lists, lengths, lowers, grid, ids = [], [], [], np.full((ROOT_CELLS,) * 3, -1, np.int32), 0
        for level in range(max(self._final) + 1):
            if level:
                grid = grid.repeat(2, 0).repeat(2, 1).repeat(2, 2)
            for cells, length, seg, lower in self._final.get(level, []):
                grid[cells[:, 0], cells[:, 1], cells[:, 2]] = ids + np.arange(len(cells), dtype=np.int32)
                ids += len(cells)
                lists.append(seg)
                lengths.append(length)
                lowers.append(lower)
        del self._final
        self.grid = grid
        self.candidates = np.concatenate(lists).astype(np.int32)
        self.list_length = np.concatenate(lengths).astype(np.int64)
        self.list_start = np.cumsum(self.list_length) - self.list_length
        # each list nearest first: a point's minimum may stop at the first bound above it
        self.lower = np.concatenate(lowers).astype(np.float64)
        if ENABLED:
            segment_kernels.sort_lists(self.candidates, self.lower, self.list_start, self.list_length)
        else:
            order = np.lexsort((self.lower, np.repeat(np.arange(len(self.list_length)), self.list_length)))
            self.candidates, self.lower = self.candidates[order], self.lower[order]
        scale = float(np.max(np.abs(self.origin))) + 2 * self.half  # bounds |coordinates| in the cube
        self.slack = {"distance": scale * scale, "field": scale,
                      "ratio": scale / float(self.r_min.min())}[self.measure]
        self.side = grid.shape[0]
        self.scale = self.side / (2 * self.half)

    def _refine(self, level: int, cells: np.ndarray, seg: np.ndarray, length: np.ndarray) -> None:
        """One level for some cells: (cell, segment) pairs sorted by cell, ``length`` per cell.
        Keeps each cell's candidates, records the cells that stop here and refines the others,
        in chunks of at most MAX_PAIRS pairs (depth first, so memory stays bounded)."""
        side = 2 * self.half / (ROOT_CELLS << level)
        big_r = side * np.sqrt(3) / 2 * (1 + 1e-9) + 1e-12
        if ENABLED:  # one compiled pass: the same candidates (segment_kernels.refine_level)
            t = self.table
            seg, length, split, lower = segment_kernels.refine_level(
                cells, seg, length, self.origin, side, big_r, t.a, t.ba, t.length2, self.r_min, self.r_max,
                self.reach, MEASURE_CODES[self.measure], TARGET, MIN_CELL, level >= MAX_LEVELS)
            owner = np.repeat(np.arange(len(cells)), length)
        else:
            seg, length, split, owner, lower = self._refine_numpy(level, cells, seg, length, side, big_r)
        stay = ~split
        self._final.setdefault(level, []).append((cells[stay], length[stay], seg[stay[owner]], lower[stay[owner]]))
        parents = np.flatnonzero(split)
        if not len(parents):
            return
        # each of a split cell's eight children starts from the parent's candidates
        kid_pairs = 8 * np.cumsum(length[parents])
        for chunk in np.array_split(parents, max(1, int(np.ceil(kid_pairs[-1] / MAX_PAIRS)))):
            if ENABLED:
                self._refine(level + 1, *segment_kernels.children(cells, seg, length, chunk))
            else:
                self._refine(level + 1, *_children_numpy(cells, seg, length, chunk))

    def _refine_numpy(self, level: int, cells, seg, length, side: float, big_r: float):
        """``_refine``'s level on numpy: the kept candidates, their counts per cell, which cells
        split, each kept candidate's cell and its lower bound of the measure over the cell."""
        first = np.cumsum(length) - length
        owner = np.repeat(np.arange(len(cells)), length)
        d = _distances(self.origin + (cells[owner] + 0.5) * side, seg, self.table)
        lo, hi = self._bounds(d, big_r, seg)
        min_hi = np.minimum.reduceat(hi, first)
        keep = lo <= (min_hi + 1e-6 + 1e-5 * np.abs(min_hi))[owner]
        owner, seg, d, lo = owner[keep], seg[keep], d[keep], lo[keep]
        length = np.bincount(owner, minlength=len(cells))
        first = np.cumsum(length) - length
        near = np.minimum.reduceat(np.maximum(d - big_r, 0.0) - self.reach[seg], first) <= 0
        thin = np.minimum.reduceat(self.r_min[seg], first)
        split = (length > TARGET) & near & (side / 2 >= MIN_CELL * thin) & (level < MAX_LEVELS)
        return seg, length, split, owner, lo

    def lists_of(self, p: np.ndarray) -> np.ndarray:
        """Each point's list (−1 outside the cube)."""
        q = np.floor((p.astype(np.float64, copy=False) - self.origin) * self.scale)
        inside = np.all((q >= 0) & (q < self.side), axis=1)
        out = np.full(len(p), -1, np.int64)
        k = q[inside].astype(np.int64)
        out[inside] = self.grid[k[:, 0], k[:, 1], k[:, 2]]
        return out

    def minimum(self, p: np.ndarray, measure: str, which: bool = False):
        """The measure's minimum over all segments at points p (N, 3), in p's dtype; with
        ``which``, also the first segment (lowest index) that attains it at each point."""
        rows = self.table.rows(p.dtype)
        best = np.full(len(p), np.inf, p.dtype)
        argmin = np.zeros(len(p), np.int64)
        lists = self.lists_of(p)
        if ENABLED:
            p = np.ascontiguousarray(p)
            code, unit = segment_kernels.MEASURES[measure], np.array([0, 1], dtype=p.dtype)
            # early exits in float64, on the measure the lists are sorted by (float32 rounds coarser)
            early = p.dtype == np.float64 and measure == ("squared" if self.measure == "distance" else self.measure)
            segment_kernels.listed_minimum(rows, p, lists, self.list_start, self.list_length, self.candidates,
                                           self.lower, self.slack, early, code, unit, best, argmin)
            outside = np.flatnonzero(lists < 0)
            if len(outside):
                best[outside], argmin[outside] = minimum_over_all(rows, p[outside], measure, True)
            return (best, argmin) if which else best
        outside = np.flatnonzero(lists < 0)
        if len(outside):
            best[outside], argmin[outside] = minimum_over_all(rows, p[outside], measure, True)
        inside = np.flatnonzero(lists >= 0)
        if not len(inside):
            return (best, argmin) if which else best
        lid = lists[inside]
        length = self.list_length[lid]
        order = np.argsort(-length, kind="stable")  # longest lists first: slot k is a prefix
        pts = inside[order]
        start, length = self.list_start[lid[order]], length[order]
        px, py, pz = (np.ascontiguousarray(p[pts, i]) for i in range(3))
        acc = np.full(len(pts), np.inf, p.dtype)
        got = np.zeros(len(pts), np.int64)
        longest = int(length[0])
        active = len(pts) - np.cumsum(np.bincount(length, minlength=longest + 1))  # lists > k
        for k in range(longest):
            m = int(active[k])
            seg = self.candidates[start[:m] + k]
            v = segment_values(rows[seg], px[:m], py[:m], pz[:m], measure)
            if which:  # ties keep the lowest index (lists run nearest first, not by index)
                better = (v < acc[:m]) | ((v == acc[:m]) & (seg < got[:m]))
                got[:m][better] = seg[better]
            np.minimum(acc[:m], v, out=acc[:m])
        best[pts] = acc
        if not which:
            return best
        argmin[pts] = got
        return best, argmin


def minimum_over_all(rows: np.ndarray, p: np.ndarray, measure: str, which: bool = False):
    """The measure's minimum at points p over every segment, one segment at a time (with
    ``which``, also the lowest segment index that attains it)."""
    if ENABLED:
        best, argmin = np.full(len(p), np.inf, p.dtype), np.zeros(len(p), np.int64)
        segment_kernels.full_minimum(rows, np.ascontiguousarray(p), segment_kernels.MEASURES[measure],
                                     np.array([0, 1], dtype=p.dtype), best, argmin)
        return (best, argmin) if which else best
    px, py, pz = (np.ascontiguousarray(p[:, i]) for i in range(3))
    best = np.full(len(p), np.inf, p.dtype)
    argmin = np.zeros(len(p), np.int64)
    for s, q in enumerate(rows):
        v = segment_values(q, px, py, pz, measure)
        if which:
            argmin[v < best] = s
        np.minimum(best, v, out=best)
    return (best, argmin) if which else best


INDEX_CACHE = 8  # indexes kept, most recently used first: by content, so a scene loaded again
                 # (each service request loads its own nodes) finds its skeletons' indexes built
_INDEXES: OrderedDict = OrderedDict()
_LOCK = threading.Lock()


def _index(node, measure: str) -> SegmentIndex:
    """The index of the node's polyline for one measure: built on first use, then cached by the
    polyline's content (points, radii, falloff) and measure."""
    digest = hashlib.blake2b(digest_size=16)
    for part in (node.polyline, node.radii, np.float64(node.falloff)):
        digest.update(np.ascontiguousarray(part, dtype=np.float64).tobytes())
    key = (digest.digest(), measure)
    with _LOCK:
        index = _INDEXES.get(key)
        if index is not None:
            _INDEXES.move_to_end(key)
            return index
    index = SegmentIndex(node.polyline, node.radii, measure, node.falloff)
    with _LOCK:
        _INDEXES[key] = index
        while len(_INDEXES) > INDEX_CACHE:
            _INDEXES.popitem(last=False)
    return index


@lru_cache(maxsize=4096)
def _rows(node, dtype) -> np.ndarray:
    """A short skeleton's segment rows in ``dtype`` (a blend's many small children ask often)."""
    return SegmentTable.of(node.polyline, node.radii).rows(dtype)


def skeleton_minimum(node, p: np.ndarray, measure: str, which: bool = False):
    """min over a Skeleton ``node``'s segments of ``measure`` ("distance", "field" or "ratio")
    at points p (N, 3), in p's dtype; with ``which``, also the segment that attains it.

    A constant radius takes the minimum of squared distances and then the square root, minus or
    over the radius: each of those roundings is monotone, so that equals the minimum of the
    segments' own values. Long polylines go through their index (built once, cached by content and
    measure), short ones segment by segment."""
    radii = node.radii
    constant = float(radii.min()) == float(radii.max())
    inner = "squared" if constant or measure == "distance" else measure
    if len(node.polyline) - 1 < INDEX_MIN_SEGMENTS:
        found = minimum_over_all(_rows(node, p.dtype), p, inner, which)
    else:
        found = _index(node, "distance" if inner == "squared" else inner).minimum(p, inner, which)
    best, argmin = found if which else (found, None)
    if inner == "squared":
        best = np.sqrt(best)
        if measure != "distance":
            r = p.dtype.type(radii[0])
            best = best - r if measure == "field" else best / r
    return (best, argmin) if which else best


def skeleton_gradient(node, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The skeleton's field at points p (N, 3) and its gradient there, from the segment that
    attains the minimum: (p − c)/|p − c| with c its closest point, less the radius's change
    dr·(b − a)/|b − a|² where c lies inside the segment. Points on the skeleton get 0."""
    value, seg = skeleton_minimum(node, p, "field", which=True)
    unit, _, d_radius = _segment_terms(node, p, seg)
    return value, unit - d_radius


def skeleton_ratio_gradient(node, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The skeleton's ratio (distance over radius, a blend child's measure) at points p (N, 3)
    and its gradient: ∇(d/r) = ∇d/r − d·∇r/r², from the segment that attains the minimum."""
    ratio, seg = skeleton_minimum(node, p, "ratio", which=True)
    unit, radius, d_radius = _segment_terms(node, p, seg)
    return ratio, (unit - ratio[:, None] * d_radius) / radius[:, None]


def _segment_terms(node, p: np.ndarray, seg: np.ndarray):
    """At each point, for its segment ``seg``: the unit direction from the closest point
    (0 on the skeleton), the radius there and the radius's gradient dr·(b − a)/|b − a|² (0 where
    the closest point is an end, whose radius does not move with p)."""
    table = SegmentTable.of(node.polyline, node.radii)
    pa, ba = p - table.a[seg], table.ba[seg]
    h = np.clip(np.sum(pa * ba, axis=1) / table.length2[seg], 0.0, 1.0)
    d = pa - h[:, None] * ba
    length = np.sqrt(np.sum(d * d, axis=1))
    unit = d / np.where(length > 0, length, 1.0)[:, None]
    inside = (h > 0) & (h < 1)
    d_radius = np.where(inside, table.dr[seg] / table.length2[seg], 0.0)[:, None] * ba
    return unit, table.ra[seg] + table.dr[seg] * h, d_radius
