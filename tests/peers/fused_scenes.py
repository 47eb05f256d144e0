"""The benchmark scenes written by hand as one fused numpy function each: fogleman/sdf at its best.

A user who optimises fogleman/sdf by hand hands ``generate`` one function of the points instead
of a tree of its operators: whole-array numpy expressions, the booleans as
``np.maximum``/``np.minimum``, the smooth union as the n-ary quadratic smooth minimum of the two
smallest values (ours, so the shape is ours too), kept as a running pass over the children (a
first version with (N, C) arrays and ``np.partition`` was slower than fogleman's own operators). Each builder reads its numbers from the
scene's JSON and refuses a scene of another structure. numpy only: tests import it to check
that each function gives our field.
"""

from __future__ import annotations

import math

import numpy as np

GYROID_GRADIENT = 1.529  # as in sdf/nodes/lattices.py (mean |∇g| over g = 0 at period 2π)


def _smooth_min(columns, k: float) -> np.ndarray:
    """The children's values, one (N,) array at a time → m − k/4·h², h = max(k − (m₂ − m), 0)/k
    over the two smallest m ≤ m₂ (a running pass: no (N, C) array, no sort)."""
    m = second = None
    for d in columns:
        if m is None:
            m, second = d, np.full_like(d, np.inf)
            continue
        second = np.minimum(second, np.maximum(m, d))
        m = np.minimum(m, d)
    if k <= 0:
        return m
    h = np.maximum(k - (second - m), 0.0) / k
    return m - (k * 0.25) * (h * h)


def _sphere(scene: dict):
    assert scene["type"] == "sphere"
    c, r = np.array(scene.get("center", (0, 0, 0)), float), float(scene["radius"])

    def f(p):
        q = p - c
        return np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2]) - r

    return f


def _csg(scene: dict):
    """S2: (box ∩ sphere) − (three axis-aligned cylinders through the centre)."""
    (inter, cyls) = scene["children"]
    box, sphere = inter["children"]
    half = np.array(box["size"], float) / 2
    radius = float(sphere["radius"])
    r, h = float(cyls["children"][0]["radius"]), float(cyls["children"][0]["height"]) / 2
    assert scene["type"] == "difference" and inter["type"] == "intersection" and len(cyls["children"]) == 3

    def f(p):
        a = np.abs(p)
        x2, y2, z2 = p[:, 0] ** 2, p[:, 1] ** 2, p[:, 2] ** 2
        q = a - half
        outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=1))
        d_box = outside + np.minimum(q.max(axis=1), 0.0)
        d = np.maximum(d_box, np.sqrt(x2 + y2 + z2) - radius)
        for radial, along in ((x2 + y2, a[:, 2]), (x2 + z2, a[:, 1]), (y2 + z2, a[:, 0])):
            u, v = np.sqrt(radial) - r, along - h
            cyl = np.sqrt(np.maximum(u, 0.0) ** 2 + np.maximum(v, 0.0) ** 2) + np.minimum(np.maximum(u, v), 0.0)
            d = np.maximum(d, -cyl)
        return d

    return f


def _blobs(scene: dict):
    """S3: a smooth union of spheres, one pass per sphere into a running two smallest."""
    assert scene["type"] == "union" and all(c["type"] == "sphere" for c in scene["children"])
    c = np.array([s.get("center", (0, 0, 0)) for s in scene["children"]], float)
    r = np.array([s["radius"] for s in scene["children"]], float)
    k = float(scene.get("smooth", 0.0))

    def f(p):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        return _smooth_min((np.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) - ri
                            for (cx, cy, cz), ri in zip(c, r)), k)

    return f


def _gyroid(scene: dict):
    """S4: a gyroid sheet inside a sphere."""
    lattice, sphere = scene["children"]
    assert scene["type"] == "intersection" and lattice["type"] == "gyroid"
    w = 2.0 * math.pi / float(lattice["period"])
    thickness, offset = float(lattice.get("thickness", 0.0)), float(lattice.get("offset", 0.0))
    ball = _sphere(sphere)

    def f(p):
        x, y, z = w * p[:, 0], w * p[:, 1], w * p[:, 2]
        sx, cx, sy, cy, sz, cz = np.sin(x), np.cos(x), np.sin(y), np.cos(y), np.sin(z), np.cos(z)
        g = ((sx * cy + sy * cz + sz * cx) - offset) / (GYROID_GRADIENT * w)
        sheet = np.abs(g) - thickness * 0.5 if thickness > 0 else g
        return np.maximum(sheet, ball(p))

    return f


def _capsules(scene: dict):
    """S5: a smooth union of capsules, one pass per capsule into a running two smallest."""
    assert scene["type"] == "union" and all(c["type"] == "capsule" for c in scene["children"])
    a = np.array([c["a"] for c in scene["children"]], float)
    ba = np.array([c["b"] for c in scene["children"]], float) - a
    inv = 1.0 / np.maximum(np.sum(ba * ba, axis=1), 1e-300)
    r = np.array([c["radius"] for c in scene["children"]], float)
    k = float(scene.get("smooth", 0.0))

    def one(p, a, ba, inv, r):
        px, py, pz = p[:, 0] - a[0], p[:, 1] - a[1], p[:, 2] - a[2]
        h = np.clip((px * ba[0] + py * ba[1] + pz * ba[2]) * inv, 0.0, 1.0)
        dx, dy, dz = px - h * ba[0], py - h * ba[1], pz - h * ba[2]
        return np.sqrt(dx * dx + dy * dy + dz * dz) - r

    def f(p):
        return _smooth_min((one(p, *row) for row in zip(a, ba, inv, r)), k)

    return f


FUSED = {"S1": _sphere, "S2": _csg, "S3": _blobs, "S4": _gyroid, "S5": _capsules}


def fused(name: str, scene: dict):
    """The fused field (a function of (N, 3) points → (N,)) of the benchmark scene ``name``."""
    key = name.split("_")[0]
    if key not in FUSED:
        raise ValueError(f"no hand-fused function for scene {name!r} (have {', '.join(FUSED)})")
    return FUSED[key](scene)
