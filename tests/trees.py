"""Hypothesis strategies for random scenes (JSON dicts), shared by the property tests.

``bounded_trees()`` draws trees whose root is bounded: unbounded nodes (planes, lattices,
complements, infinite repeats) only appear where an intersection or a difference bounds them.
Sizes stay within a few units so that sampled boxes are small and the tests fast.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

# SDF_TEST_EXAMPLES=10 runs every property test with 10× its examples (a deeper local search).
EXAMPLES_SCALE = float(os.environ.get("SDF_TEST_EXAMPLES", "1"))


def property_settings(examples: int) -> settings:
    """Settings for one property test: ``examples`` draws (scaled), no deadline."""
    return settings(max_examples=max(1, int(examples * EXAMPLES_SCALE)), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                           HealthCheck.data_too_large])

coord = st.floats(-1.0, 1.0).map(lambda x: round(x, 4))
size = st.floats(0.15, 1.0).map(lambda x: round(x, 4))
vec = st.tuples(coord, coord, coord).map(list)
sizes = st.tuples(size, size, size).map(list)
kernel = st.sampled_from(["wyvill", "blinn", "metaball", "soft_object"])
rotation = st.one_of(
    st.builds(lambda axis, angle: {"axis": axis, "angle": angle},
              vec.filter(lambda v: sum(x * x for x in v) > 0.01), st.floats(-180, 180)),
    st.builds(lambda e: {"euler": e}, st.tuples(*[st.floats(-180, 180)] * 3).map(list)),
)


@st.composite
def box(draw):
    s = draw(sizes)
    return {"type": "box", "size": s, "center": draw(vec),
            "rounding": draw(st.floats(0, 0.5)) * min(s) / 2}


@st.composite
def torus(draw):
    major = draw(size)
    return {"type": "torus", "major_radius": major, "minor_radius": draw(st.floats(0.05, 0.9)) * major,
            "center": draw(vec)}


@st.composite
def skeleton(draw, kernels=kernel):
    shape = draw(st.sampled_from(["point", "segment", "polyline", "bezier", "catmull_rom"]))
    count = {"point": 1, "segment": 2}.get(shape) or draw(st.integers(2, 5))
    points = draw(st.lists(vec, min_size=count, max_size=count))
    radius = draw(st.one_of(size.map(lambda r: r * 0.5),
                            st.lists(size.map(lambda r: r * 0.5), min_size=count, max_size=count)))
    return {"type": "skeleton", "shape": shape, "points": points, "radius": radius,
            "kernel": draw(kernels), "falloff": draw(st.floats(1.5, 3.0)),
            "weight": draw(st.sampled_from([1.0, 1.0, 0.7, -0.5]))}


def superellipsoid(max_exponent: float = 2.0):
    return st.builds(lambda r, e, c: {"type": "superellipsoid", "radii": r, "exponents": e, "center": c},
                     sizes, st.tuples(st.floats(0.2, max_exponent), st.floats(0.2, max_exponent)).map(list),
                     vec)


EXACT = {
    "sphere": st.builds(lambda r, c: {"type": "sphere", "radius": r, "center": c}, size, vec),
    "box": box(),
    "cylinder": st.builds(lambda r, h, c: {"type": "cylinder", "radius": r, "height": 2 * h, "center": c},
                          size, size, vec),
    "cone": st.builds(lambda r, h, c: {"type": "cone", "radius": r, "height": 2 * h, "center": c},
                      size, size, vec),
    "capsule": st.builds(lambda a, b, r: {"type": "capsule", "a": a, "b": b, "radius": r * 0.5},
                         vec, vec, size),
    "torus": torus(),
}
exact_primitives = st.one_of(*EXACT.values())
bounded_primitives = st.one_of(
    exact_primitives,
    st.builds(lambda r, c: {"type": "ellipsoid", "radii": r, "center": c}, sizes, vec),
    superellipsoid(4.0),
    skeleton(),
)
lattice = st.builds(lambda kind, period, thickness, offset: {
    "type": kind, "period": period, "thickness": thickness, "offset": offset},
    st.sampled_from(["gyroid", "schwarz_p", "diamond"]), st.floats(0.3, 1.5),
    st.sampled_from([0.0, 0.0, 0.05, 0.2]), st.floats(-0.5, 0.5))
plane = st.builds(lambda n, o: {"type": "plane", "normal": n, "offset": o},
                  vec.filter(lambda v: sum(x * x for x in v) > 0.01), coord)
# Children that fit their repeat cell and are symmetric about their own origin, so the nearest
# copy is the closest one (the field is then the exact union of the copies).
centred = st.one_of(
    st.builds(lambda r: {"type": "sphere", "radius": r * 0.45}, size),
    st.builds(lambda s: {"type": "box", "size": [x * 0.9 for x in s]}, sizes),
    st.builds(lambda r, h: {"type": "cylinder", "radius": r * 0.45, "height": h * 0.9}, size, size),
)


def unbounded(bounded):
    """Nodes that need an intersection (or a difference) to be bounded."""
    return st.one_of(
        lattice, plane,
        bounded.map(lambda c: {"type": "complement", "child": c}),
        st.builds(lambda c, s: {"type": "repeat", "child": c, "spacing": [2.0 * s] * 3}, centred, size),
    )


def _extend(children, warps: bool = True, any_repeat: bool = True):
    """Operators over ``children``. ``warps``: include twist, bend and taper; ``any_repeat``: repeat
    any child (else only children centred in their cell)."""
    two = st.lists(children, min_size=2, max_size=3)
    smooth = st.sampled_from([0.0, 0.0, 0.1, 0.3])
    one = children
    options = [
        st.builds(lambda c, k: {"type": "union", "children": c, "smooth": k}, two, smooth),
        st.builds(lambda c, k: {"type": "intersection", "children": c, "smooth": k}, two, smooth),
        st.builds(lambda a, u, k: {"type": "intersection", "children": [a, u], "smooth": k},
                  one, unbounded(one), smooth),
        st.builds(lambda a, b, k: {"type": "difference", "children": [a, b], "smooth": k},
                  one, st.one_of(one, unbounded(one)), smooth),
        st.builds(lambda a, b, t: {"type": "morph", "children": [a, b], "t": t}, one, one,
                  st.floats(0, 1)),
        st.builds(lambda c, t: {"type": "shell", "child": c, "thickness": t}, one, st.floats(0.02, 0.3)),
        st.builds(lambda c, d: {"type": "offset", "child": c, "distance": d}, one, st.floats(-0.1, 0.3)),
        st.builds(lambda c, t, r, s: {"type": "transform", "child": c, "translate": t,
                                      **({"rotate": r} if r else {}), "scale": s},
                  one, vec, st.one_of(st.none(), rotation),
                  st.one_of(size.map(lambda x: 0.5 + x), sizes.map(lambda v: [0.4 + x for x in v]))),
        st.builds(lambda c, a: {"type": "mirror", "child": c, "axes": a}, one,
                  st.lists(st.sampled_from("xyz"), min_size=1, max_size=3, unique=True)),
        st.builds(lambda c, s, n: {"type": "repeat", "child": c, "spacing": [2.0 * x for x in s],
                                   "count": n}, centred, sizes,
                  st.tuples(*[st.integers(1, 3)] * 3).map(list)),
        st.builds(lambda c, iso, k, reach: {"type": "blend", "children": c, "iso": iso, "kernel": k,
                                            "reach": reach},
                  st.lists(st.one_of(skeleton(), skeleton(), one), min_size=1, max_size=3),
                  st.floats(0.2, 0.8), kernel, st.floats(0.1, 0.5)),
    ]
    if warps:
        options += [
            st.builds(lambda c, r: {"type": "twist", "child": c, "rate": r}, one, st.floats(-120, 120)),
            st.builds(lambda c, r: {"type": "bend", "child": c, "rate": r}, one, st.floats(-60, 60)),
            st.builds(lambda c, r: {"type": "taper", "child": c, "rate": r}, one, st.floats(-0.6, 0.6)),
        ]
    if any_repeat:
        options.append(st.builds(lambda c, s, n: {"type": "repeat", "child": c, "spacing": s, "count": n},
                                 one, sizes, st.tuples(*[st.integers(1, 3)] * 3).map(list)))
    return st.one_of(*options)


def bounded_trees(max_leaves: int = 5, leaves=bounded_primitives, warps: bool = True,
                  any_repeat: bool = True):
    """Random bounded scenes of up to ``max_leaves`` primitives (see ``_extend`` for the flags)."""
    return st.recursive(leaves, lambda c: _extend(c, warps, any_repeat), max_leaves=max_leaves)


@st.composite
def long_skeleton(draw, kernels=kernel):
    """A skeleton of many segments (curves sampled into tens to hundreds), so that its segment
    index (sdf.eval.segments) is what evaluates it; radius constant or varying."""
    shape = draw(st.sampled_from(["polyline", "bezier", "catmull_rom"]))
    count = draw(st.integers(3, 7)) if shape == "bezier" else draw(st.integers(9, 24))
    points = draw(st.lists(vec, min_size=count, max_size=count))
    radius = draw(st.one_of(st.floats(0.05, 0.3).map(lambda r: round(r, 4)),
                            st.lists(st.floats(0.05, 0.3).map(lambda r: round(r, 4)),
                                     min_size=count, max_size=count)))
    return {"type": "skeleton", "shape": shape, "points": points, "radius": radius,
            "kernel": draw(kernels), "falloff": draw(st.floats(1.5, 3.0)),
            "weight": draw(st.sampled_from([1.0, 1.0, 0.7, -0.5]))}


# Skeletons and blends of every kind: short and long skeletons of every shape and kernel, blends
# of them (with other primitives), under booleans and warps.
skeletal_leaves = st.one_of(long_skeleton(), long_skeleton(), skeleton())
skeletal_blends = st.builds(
    lambda c, iso, k, reach: {"type": "blend", "children": c, "iso": iso, "kernel": k, "reach": reach},
    st.lists(st.one_of(long_skeleton(), skeleton(), skeleton(), exact_primitives), min_size=1, max_size=6),
    st.floats(0.2, 0.8), kernel, st.floats(0.1, 0.5))


def skeletal_trees(max_leaves: int = 3):
    """Random bounded scenes whose leaves are skeletons and blends of skeletons."""
    return st.recursive(st.one_of(skeletal_leaves, skeletal_blends), lambda c: _extend(c, warps=False),
                        max_leaves=max_leaves)


# Pydantic-free garbage: the JSON-ish values a client could send.
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=12)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=10), inner, max_size=4)),
    max_leaves=20,
)
