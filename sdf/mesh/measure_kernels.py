"""A mesh's per-face measures in one compiled pass (sdf.jit), as ``Mesh._face_measures``'
numpy reference computes them: the same operations in the same order, float64."""

from __future__ import annotations

import math

from sdf.jit import kernel


@kernel
def face_measures(vertices, faces, areas, triples):
    """areas[f] = |(b − a) × (c − a)| / 2 and triples[f] = a · (b × c) of face f = (a, b, c)."""
    for f in range(faces.shape[0]):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = vertices[i, 0], vertices[i, 1], vertices[i, 2]
        bx, by, bz = vertices[j, 0], vertices[j, 1], vertices[j, 2]
        cx, cy, cz = vertices[k, 0], vertices[k, 1], vertices[k, 2]
        ux, uy, uz = bx - ax, by - ay, bz - az
        vx, vy, vz = cx - ax, cy - ay, cz - az
        nx = uy * vz - uz * vy  # np.cross's order: a1·b2 − a2·b1, a2·b0 − a0·b2, a0·b1 − a1·b0
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        areas[f] = 0.5 * math.sqrt((nx * nx + ny * ny) + nz * nz)
        tx = by * cz - bz * cy
        ty = bz * cx - bx * cz
        tz = bx * cy - by * cx
        triples[f] = ax * tx + ay * ty + az * tz
