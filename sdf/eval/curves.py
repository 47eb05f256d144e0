"""Skeleton curves sampled into the dense polylines that the evaluators use.

Bézier curves use every control point (degree n − 1); Catmull-Rom curves pass through every point
(uniform parametrisation, ends extended by reflection). Radii follow the same parameter: Bézier
blending for Bézier curves (so they stay within the given radii), linear per span otherwise.
"""

import numpy as np

SAMPLES_PER_SPAN = 48


def _bezier(control: np.ndarray, t: np.ndarray) -> np.ndarray:
    """De Casteljau evaluation of a Bézier curve of any degree at parameters t (T,)."""
    pts = np.repeat(control[None, ...], len(t), axis=0)  # (T, n, d)
    tt = t[:, None, None]
    while pts.shape[1] > 1:
        pts = (1.0 - tt) * pts[:, :-1] + tt * pts[:, 1:]
    return pts[:, 0]


def _catmull_rom(points: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ext = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    t = np.linspace(0.0, 1.0, SAMPLES_PER_SPAN, endpoint=False)[:, None]
    t2, t3 = t * t, t * t * t
    out, out_r = [], []
    for i in range(len(points) - 1):
        p0, p1, p2, p3 = ext[i : i + 4]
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
    if shape == "bezier" and len(pts) > 2:
        t = np.linspace(0.0, 1.0, SAMPLES_PER_SPAN * (len(pts) - 1) + 1)
        line = _bezier(pts, t)
        line_r = _bezier(radii[:, None], t)[:, 0]
        return line, line_r
    if shape == "catmull_rom" and len(pts) > 2:
        return _catmull_rom(pts, radii)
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


def _segment_measures(polyline: np.ndarray, radii: np.ndarray, points: np.ndarray):
    """Yields, per segment, the distance from each point (N, 3) and the radius at its closest point."""
    dtype = points.dtype
    line = polyline.astype(dtype, copy=False)
    rad = radii.astype(dtype, copy=False)
    if len(line) == 1:
        yield np.sqrt(np.sum((points - line[0]) ** 2, axis=1)), rad[0]
        return
    for a, b, ra, rb in zip(line[:-1], line[1:], rad[:-1], rad[1:]):
        ba = b - a
        length2 = float(ba @ ba)
        pa = points - a
        if length2 > 0:
            h = np.clip((pa @ ba) / dtype.type(length2), 0.0, 1.0)
        else:
            h = np.zeros(len(points), dtype)
        d = pa - h[:, None] * ba
        yield np.sqrt(np.einsum("ij,ij->i", d, d)), ra + (rb - ra) * h


def skeleton_distance(polyline: np.ndarray, radii: np.ndarray, points: np.ndarray) -> np.ndarray:
    """min over segments of (distance − radius at the closest point): the thick skeleton's field.

    The minimum is over the whole polyline, so a thick polyline has no bulge at its joints; with
    varying radii every segment keeps its own thickness (a thin segment never eats a thick one)
    and the field stays continuous, with slope at most 1 + the radius slope.
    """
    best = np.full(len(points), np.inf, points.dtype)
    for distance, radius in _segment_measures(polyline, radii, points):
        best = np.minimum(best, distance - radius)
    return best


def skeleton_ratio(polyline: np.ndarray, radii: np.ndarray, points: np.ndarray) -> np.ndarray:
    """min over segments of distance / radius: 1 exactly on the thick skeleton's surface.

    {ratio ≤ 1} is the same solid as {skeleton_distance ≤ 0}; kernels of a blend take this ratio.
    """
    best = np.full(len(points), np.inf, points.dtype)
    for distance, radius in _segment_measures(polyline, radii, points):
        best = np.minimum(best, distance / radius)
    return best


def closest_distance(polyline: np.ndarray, radii: np.ndarray, points: np.ndarray):
    """Distance from each point (N, 3) to the whole polyline, and the radius at the closest point.

    For bounds over boxes: min over segments of (d − r) lies in [d − max r, d − min r].
    """
    best_d = np.full(len(points), np.inf, points.dtype)
    best_r = np.empty(len(points), points.dtype)
    for distance, radius in _segment_measures(polyline, radii, points):
        closer = distance < best_d
        best_d = np.where(closer, distance, best_d)
        best_r = np.where(closer, radius, best_r)
    return best_d, best_r
