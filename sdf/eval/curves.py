"""Skeleton curves sampled into the polylines that the evaluators use.

Bézier curves use every control point (degree n − 1); Catmull-Rom curves pass through every point
(uniform parametrisation, ends extended by reflection). Radii follow the same parameter: Bézier
blending for Bézier curves (so they stay within the given radii), linear per span otherwise.

Sampling is uniform in the parameter over each span (Catmull-Rom) or each of the n − 1 equal
parameter pieces (Bézier), as few samples as keep the chord error within ``CURVE_TOLERANCE`` ×
the thinnest radius over that span or piece: a chord of a C² curve over a parameter step Δt strays
at most Δt²/8 · max|c''| from the curve, and max|c''| is bounded by the second differences of the
control points (a Bézier curve's second derivative lies in the hull of n(n − 1)·Δ²Pᵢ, and each
of its n − 1 parameter pieces in the hull of those points subdivided to the piece; a
Catmull-Rom span's is linear in t, so largest at an end). The same bound on the radius's second
derivative is added, so the sampled polyline lies within that tolerance of the curve (Hausdorff)
and its field within it of the exact curve's (plus the radius slope times it): an error of
0.32 % of the local thickness — at the service's largest default resolution (256 cells over a
scene 2 wide), about 1 % of a cell for a radius of 0.025, below marching cubes' own error on a
tube that thin (about h²/8r: 4 % of a cell). It was 0.08 % until this release, for twice the
segments: every point's closest-segment search costs in proportion (a Catmull-Rom walk of 120
points, 3,413 → 1,736 segments, 256³ 0.91 → 0.58 s). The count is capped at
``SAMPLES_PER_SPAN`` per span (what every curve used before); only then may the error exceed
the tolerance.
"""

import math

import numpy as np

SAMPLES_PER_SPAN = 48  # the most samples per control span
CURVE_TOLERANCE = 3.2e-3  # chord error allowed, as a fraction of the local (thinnest) radius


def _steps(second_derivative: float, tolerance: float, cap: int) -> int:
    """Uniform steps over a unit parameter range so that Δt²/8 · |c''| ≤ tolerance (at most cap)."""
    if second_derivative <= 0:
        return 1
    return max(1, min(cap, math.ceil(math.sqrt(second_derivative / (8.0 * tolerance)))))


def _bezier(control: np.ndarray, t: np.ndarray) -> np.ndarray:
    """De Casteljau evaluation of a Bézier curve of any degree at parameters t (T,)."""
    pts = np.repeat(control[None, ...], len(t), axis=0)  # (T, n, d)
    tt = t[:, None, None]
    while pts.shape[1] > 1:
        pts = (1.0 - tt) * pts[:, :-1] + tt * pts[:, 1:]
    return pts[:, 0]


def _split(control: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """De Casteljau: the control points of the Bézier curve's parts over [0, t] and [t, 1]."""
    left, right, pts = [control[0]], [control[-1]], control
    while len(pts) > 1:
        pts = (1.0 - t) * pts[:-1] + t * pts[1:]
        left.append(pts[0])
        right.append(pts[-1])
    return np.array(left), np.array(right[::-1])


def _bezier_parameters(points: np.ndarray, radii: np.ndarray, tolerance: float) -> np.ndarray:
    """Sample parameters of a Bézier curve: each of its n − 1 equal parameter pieces gets the
    uniform steps its own bound on |c''| + |r''| asks for (the hull of the second derivative's
    control points restricted to the piece, by subdivision), at most SAMPLES_PER_SPAN."""
    degree = len(points) - 1
    second = degree * (degree - 1) * np.diff(np.column_stack([points, radii]), 2, axis=0)
    ts = []
    for j in range(degree):
        a, b = j / degree, (j + 1) / degree
        piece, thinnest = (_split(_split(c, a)[1], (b - a) / (1.0 - a))[0] for c in (second, radii))
        bound = float(np.linalg.norm(piece[:, :3], axis=1).max()) + float(np.abs(piece[:, 3]).max())
        steps = _steps(bound / degree**2, tolerance * float(thinnest.min()), SAMPLES_PER_SPAN)
        ts.append(np.linspace(a, b, steps, endpoint=False))
    return np.concatenate(ts + [np.array([1.0])])


def _catmull_rom(points: np.ndarray, radii: np.ndarray, tolerance: float):
    ext = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    out, out_r = [], []
    for i in range(len(points) - 1):
        p0, p1, p2, p3 = ext[i : i + 4]
        a, b = 2 * p0 - 5 * p1 + 4 * p2 - p3, -p0 + 3 * p1 - 3 * p2 + p3  # c''(t) = a + 3b·t
        bound = max(float(np.linalg.norm(a)), float(np.linalg.norm(a + 3 * b)))
        local = tolerance * min(radii[i], radii[i + 1])
        t = np.linspace(0.0, 1.0, _steps(bound, local, SAMPLES_PER_SPAN), endpoint=False)[:, None]
        t2, t3 = t * t, t * t * t
        out.append(
            0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2
                   + (-p0 + 3 * p1 - 3 * p2 + p3) * t3)
        )
        out_r.append(radii[i] + (radii[i + 1] - radii[i]) * t[:, 0])
    out.append(points[-1:])
    out_r.append(radii[-1:])
    return np.vstack(out), np.concatenate(out_r)


def sample_skeleton(shape: str, points, radius) -> tuple[np.ndarray, np.ndarray]:
    """The evaluated polyline (P, 3) and the radius at each of its points (P,)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(pts),)).copy()
    tolerance = CURVE_TOLERANCE  # × the thinnest radius of each piece or span
    if shape == "bezier" and len(pts) > 2:
        t = _bezier_parameters(pts, radii, tolerance)
        line = _bezier(pts, t)
        line_r = _bezier(radii[:, None], t)[:, 0]
        return line, line_r
    if shape == "catmull_rom" and len(pts) > 2:
        return _catmull_rom(pts, radii, tolerance)
    return pts, radii


def radius_slope(polyline: np.ndarray, radii: np.ndarray) -> float:
    """Largest |dr/ds| along the polyline: how fast the radius changes per unit length."""
    if len(polyline) < 2:
        return 0.0
    lengths = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    dr = np.abs(np.diff(radii))
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(lengths > 0, dr / np.maximum(lengths, 1e-300), 0.0)
    return float(slope.max())
