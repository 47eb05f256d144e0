"""The scene models: one pydantic model per node type, discriminated on ``type``.

Each model is the one declaration of its node type in the JSON language: its keys, their
defaults and limits (the JSON schema of ``/v1/nodes`` and the OpenAPI document come from here),
and, as class variables, the node dataclass it builds, its catalogue category and description,
and a minimal example.
"""

from __future__ import annotations

import base64
import binascii
import re
import threading
from typing import Annotated, ClassVar, Literal, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Strict,
    Tag,
    TypeAdapter,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from sdf import nodes as n

# A JSON number: integers are accepted, strings and booleans not; at most MAX_MAGNITUDE in size
# (NodeModel._in_range checks every number of a node).
MAX_MAGNITUDE = 1e150
Number = Annotated[float, Strict()]
Count = Annotated[int, Strict(), Field(ge=1)]
Vec3 = tuple[Number, Number, Number]
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
PositiveVec3 = tuple[Positive, Positive, Positive]
ORIGIN = (0.0, 0.0, 0.0)


def _parse_color(value):
    if isinstance(value, str):
        if not re.fullmatch(r"#[0-9a-fA-F]{6}", value):
            raise ValueError(f"color must be '#rrggbb' or [r, g, b] in 0..1, got {value!r}")
        return tuple(int(value[i : i + 2], 16) / 255.0 for i in (1, 3, 5))
    return value


def _scalar_to_vec3(value):
    return (value, value, value) if isinstance(value, (int, float)) and not isinstance(value, bool) else value


_Unit = Annotated[Number, Field(ge=0, le=1)]
_Rgb = tuple[_Unit, _Unit, _Unit]
HEX_COLOR = r"^#[0-9a-fA-F]{6}$"
# Validated as [r, g, b]; the JSON schema shows what is accepted: '#rrggbb' too.
Color = Annotated[_Rgb, BeforeValidator(_parse_color, json_schema_input_type=Union[
    Annotated[str, Field(pattern=HEX_COLOR)], _Rgb])]


class NodeModel(BaseModel):
    """Keys every node may carry."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)
    # What each node type declares besides its keys (class variables: not keys, not in the schema).
    node: ClassVar[type[n.Node]]  # the dataclass that build_node makes from it
    category: ClassVar[str]  # its group in the /v1/nodes catalogue
    description: ClassVar[str]  # one line for the catalogue
    minimal: ClassVar[dict]  # a small scene that shows it (under a bounding parent if it is unbounded)
    name: str | None = Field(None, description="a label echoed in reports")
    color: Color | None = Field(None, description="[r, g, b] in 0..1, or '#rrggbb'")

    @field_validator("*", mode="after")
    @classmethod
    def _in_range(cls, value):
        """Numbers up to ±MAX_MAGNITUDE, so that squares of coordinates stay finite (a centre of
        1e200 made the field inf everywhere). A check after validation: ge/le on ``Number``
        itself would replace the fields' own ge/le and spoil their JSON schema."""
        stack = [value]
        while stack:
            item = stack.pop()
            if isinstance(item, (int, float)) and not isinstance(item, bool) and abs(item) > MAX_MAGNITUDE:
                raise ValueError(f"{item:g} is out of range: numbers are limited to ±{MAX_MAGNITUDE:g}, "
                                 "so that squares of coordinates stay finite")
            if isinstance(item, (tuple, list)):
                stack.extend(item)
        return value


# Pieces of the minimal examples.
_SPHERE = {"type": "sphere", "radius": 1}
_BOX = {"type": "box", "size": [1.5, 1.5, 1.5]}
_BOUNDED = {"type": "sphere", "radius": 1.5}


def _bounded(node: dict, bound: dict) -> dict:
    """An unbounded node's minimal example: the node intersected with a bounded one."""
    return {"type": "intersection", "children": [node, bound]}


# --- primitives -------------------------------------------------------------------------------


class Sphere(NodeModel):
    node = n.Sphere
    category = "primitive"
    description = "exact sphere"
    minimal = _SPHERE

    type: Literal["sphere"]
    radius: Positive
    center: Vec3 = ORIGIN


class Ellipsoid(NodeModel):
    node = n.Ellipsoid
    category = "primitive"
    description = "ellipsoid (a bounded-slope approximation of distance)"
    minimal = {"type": "ellipsoid", "radii": [1.5, 1, 0.5]}

    type: Literal["ellipsoid"]
    radii: PositiveVec3
    center: Vec3 = ORIGIN


class Box(NodeModel):
    node = n.Box
    category = "primitive"
    description = "box with full edge lengths `size`, optionally rounded"
    minimal = {"type": "box", "size": [2, 1, 0.5], "rounding": 0.1}

    type: Literal["box"]
    size: PositiveVec3 = Field(description="full edge lengths [sx, sy, sz]")
    center: Vec3 = ORIGIN
    rounding: NonNegative = Field(0.0, description="edge radius, at most half the smallest edge")

    @model_validator(mode="after")
    def _rounding_fits(self):
        if self.rounding > min(self.size) / 2:
            raise ValueError(f"rounding {self.rounding} is more than half the smallest edge "
                             f"({min(self.size) / 2}); use at most that")
        return self


class Cylinder(NodeModel):
    node = n.Cylinder
    category = "primitive"
    description = "capped cylinder along z"
    minimal = {"type": "cylinder", "radius": 0.5, "height": 2}

    type: Literal["cylinder"]
    radius: Positive
    height: Positive
    center: Vec3 = ORIGIN


class Cone(NodeModel):
    node = n.Cone
    category = "primitive"
    description = "capped cone along z, base at z = center − height/2"
    minimal = {"type": "cone", "radius": 0.7, "height": 1.5}

    type: Literal["cone"]
    radius: Positive = Field(description="base radius; the base is at z = center − height/2")
    height: Positive
    center: Vec3 = ORIGIN


class Capsule(NodeModel):
    node = n.Capsule
    category = "primitive"
    description = "segment a–b swept by a sphere"
    minimal = {"type": "capsule", "a": [-1, 0, 0], "b": [1, 0, 0], "radius": 0.4}

    type: Literal["capsule"]
    a: Vec3
    b: Vec3
    radius: Positive


class Torus(NodeModel):
    node = n.Torus
    category = "primitive"
    description = "torus in the xy-plane"
    minimal = {"type": "torus", "major_radius": 1, "minor_radius": 0.3}

    type: Literal["torus"]
    major_radius: Positive
    minor_radius: Positive
    center: Vec3 = ORIGIN


MESH_FORMATS = ("stl", "obj", "ply", "off", "glb")  # sdf.io.readers.FORMATS
_TETRAHEDRON = {"vertices": [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]],
                "faces": [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]}
Index = Annotated[int, Strict(), Field(ge=0)]


_RESOLVED = threading.local()  # a mesh source's checked triangles, from its key's validator to the
                               # model's own (a mesh node has no children: nothing runs between)


def _sources(info: ValidationInfo):
    """The Sources of this validation (``sdf.scene.build.Sources``; the defaults without one)."""
    sources = info.context.get("sources") if isinstance(info.context, dict) else None
    if sources is None:
        from sdf.scene.build import Sources  # build imports this module: import at call time

        sources = Sources()
    return sources


def _accept(info: ValidationInfo, vertices, faces):
    """Checks a source's triangles (SceneError kinds mesh_invalid, too_many_triangles) and hands
    them to the model's own validator through the validation context."""
    from sdf.io.readers import check_triangles

    sources = _sources(info)
    try:
        vertices, faces = check_triangles(vertices, faces)
    except ValueError as exc:
        raise PydanticCustomError("mesh_invalid", "{reason}", {"reason": str(exc)}) from None
    if len(faces) > sources.max_triangles:
        raise PydanticCustomError("too_many_triangles", "the mesh has {count} triangles, more than the "
                                  "limit of {limit}", {"count": len(faces), "limit": sources.max_triangles})
    _RESOLVED.triangles = (vertices, faces)


def _read_file(info: ValidationInfo, data: bytes, fmt: str):
    from sdf.io.readers import read_mesh

    try:
        vertices, faces = read_mesh(data, fmt)
    except ValueError as exc:
        raise PydanticCustomError("mesh_invalid", "{reason}", {"reason": str(exc)}) from None
    _accept(info, vertices, faces)


class Mesh(NodeModel):
    node = n.TriangleMesh
    category = "primitive"
    description = ("triangle mesh: signed distance to its triangles, inside where the winding "
                   "number is above 1/2")
    minimal = {"type": "mesh", **_TETRAHEDRON}

    type: Literal["mesh"]
    asset: str | None = Field(None, pattern=r"^sha256:[0-9a-f]{64}$",
                              description="an id from POST /v1/assets: 'sha256:<64 hex>'")
    vertices: list[Vec3] | None = Field(None, min_length=1, description="[[x, y, z], …] (with faces)")
    faces: list[tuple[Index, Index, Index]] | None = Field(
        None, min_length=1, description="[[i, j, k], …], 0-based indices into vertices, "
        "counter-clockwise seen from outside")
    format: Literal[MESH_FORMATS] | None = Field(None, description="the format of data")
    data: str | None = Field(None, description="base64 of a mesh file (with format)")
    path: str | None = Field(None, description="a mesh file, its format from the extension (the "
                             "library only: the service refuses it)")
    _triangles: tuple | None = PrivateAttr(None)  # (vertices, faces), resolved and checked

    @field_validator("asset")
    @classmethod
    def _asset(cls, asset, info: ValidationInfo):
        if asset is None:  # an explicit null is the key left out (as the schema allows)
            return asset
        sources = _sources(info)
        if asset not in sources.assets:
            raise PydanticCustomError("unknown_asset", "unknown asset {asset}: upload the mesh first "
                                      "with POST /v1/assets and use the id it returns", {"asset": asset})
        _accept(info, *sources.assets[asset])
        return asset

    @field_validator("faces")
    @classmethod
    def _faces(cls, faces, info: ValidationInfo):
        vertices = info.data.get("vertices")
        if vertices is not None and faces is not None:  # without vertices: reported by _one_source (or vertices' own error)
            _accept(info, vertices, faces)
        return faces

    @field_validator("data")
    @classmethod
    def _data(cls, data, info: ValidationInfo):
        fmt = info.data.get("format")
        if fmt is None or data is None:
            return data  # reported by _one_source (or format's own error)
        try:
            raw = base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError):
            raise PydanticCustomError("mesh_invalid", "data is not valid base64") from None
        _read_file(info, raw, fmt)
        return data

    @field_validator("path")
    @classmethod
    def _path(cls, path, info: ValidationInfo):
        if path is None:
            return path
        sources = _sources(info)
        if not sources.allow_paths:
            raise PydanticCustomError("path_not_allowed", "a mesh path is read only by the library; "
                                      "upload the file with POST /v1/assets and give its asset id")
        fmt = path.rsplit(".", 1)[-1].lower() if "." in path else ""
        if fmt not in MESH_FORMATS:
            raise PydanticCustomError("mesh_invalid", "the path's extension must name the format, one "
                                      "of {formats}", {"formats": ", ".join(MESH_FORMATS)})
        try:
            with open(path, "rb") as file:
                raw = file.read()
        except OSError as exc:
            raise PydanticCustomError("mesh_invalid", "cannot read mesh file {path}: {reason}",
                                      {"path": path, "reason": exc.strerror or str(exc)}) from None
        _read_file(info, raw, fmt)
        return path

    @model_validator(mode="after")
    def _one_source(self):
        triangles, _RESOLVED.triangles = getattr(_RESOLVED, "triangles", None), None
        given = [name for name, present in (("asset", self.asset is not None),
                 ("vertices and faces", self.vertices is not None or self.faces is not None),
                 ("data and format", self.data is not None or self.format is not None),
                 ("path", self.path is not None)) if present]
        if len(given) != 1:
            raise ValueError("a mesh needs exactly one source: asset, vertices and faces, data and "
                             f"format, or path (got {' and '.join(given) if given else 'none'})")
        if (self.vertices is None) != (self.faces is None):
            raise ValueError("vertices and faces go together: give both")
        if (self.data is None) != (self.format is None):
            raise ValueError("data and format go together: give both")
        if triangles is None:
            raise ValueError("the mesh's source was not resolved")  # only after a source's own error
        self._triangles = triangles
        return self


class Plane(NodeModel):
    node = n.Plane
    category = "primitive"
    description = "half-space dot(n̂, p) < offset (unbounded)"
    minimal = _bounded({"type": "plane", "normal": [0, 0, 1], "offset": 0.2}, _SPHERE)

    type: Literal["plane"]
    normal: Vec3 = Field(description="need not be unit; inside is dot(n̂, p) < offset")
    offset: Number = 0.0

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v):
        if not any(v):
            raise ValueError("normal must not be the zero vector")
        return v


Exponent = Annotated[Number, Field(ge=0.05, le=4)]


class Superellipsoid(NodeModel):
    node = n.Superellipsoid
    category = "primitive"
    description = "Barr superellipsoid; e1 north-south, e2 east-west"
    minimal = {"type": "superellipsoid", "radii": [1, 1, 1], "exponents": [0.3, 0.3]}

    type: Literal["superellipsoid"]
    radii: PositiveVec3
    exponents: tuple[Exponent, Exponent] = Field(description="[e1 north-south, e2 east-west]")
    center: Vec3 = ORIGIN


# --- field-driven parameters (SPEC §6.2) ----------------------------------------------------


class FieldMap(BaseModel):
    """A parameter that follows another node's field: u + (v − u)·clamp((f(p) − a)/(b − a), 0, 1)
    at p, with f the field of ``field``, [a, b] = ``from`` and [u, v] = ``to``. Subclasses state
    the limits of ``to``: those of the plain number."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)
    field: SceneNode = Field(description="the node whose field value drives the parameter")
    from_: tuple[Number, Number] = Field(alias="from", description="[a, b]: field values mapped to u and "
                                         "v (a ≠ b); the map is clamped outside them")
    to: tuple[Number, Number] = Field(description="[u, v]: the parameter where f = a and where f = b")

    @field_validator("from_")
    @classmethod
    def _distinct(cls, v):
        if v[0] == v[1]:
            raise ValueError(f"from needs two different field values [a, b], got [{v[0]}, {v[1]}]")
        return v


class PositiveFieldMap(FieldMap):
    """A field map whose values are positive (a lattice's period, a shell's thickness)."""

    to: tuple[Positive, Positive] = Field(description="[u, v]: the parameter where f = a and where "
                                          "f = b; both > 0")


class NonNegativeFieldMap(FieldMap):
    """A field map whose values are ≥ 0 (a lattice's thickness)."""

    to: tuple[NonNegative, NonNegative] = Field(description="[u, v]: the parameter where f = a and "
                                                "where f = b; both ≥ 0")


def _graded(number, field_map: type[FieldMap]):
    """A number, or a field map of it, told apart by the input's own form (an error names one)."""
    return Annotated[
        Union[Annotated[number, Tag("number")], Annotated[field_map, Tag("map")]],
        Discriminator(lambda v: "map" if isinstance(v, (dict, BaseModel)) else "number"),
    ]


GradedNumber = _graded(Number, FieldMap)
GradedPositive = _graded(Positive, PositiveFieldMap)
GradedNonNegative = _graded(NonNegative, NonNegativeFieldMap)
_GRADED = " (a number, or a map of another node's field: {field, from, to})"


class _Lattice(NodeModel):
    category = "lattice"

    period: GradedPositive = Field(description="length of one cell" + _GRADED)
    thickness: GradedNonNegative = Field(0.0, description="0: the network g < offset; > 0: a sheet"
                                         + _GRADED)
    offset: GradedNumber = Field(0.0, description="level of g that is the surface" + _GRADED)


class Gyroid(_Lattice):
    node = n.Gyroid
    description = "triply periodic gyroid network or sheet (unbounded)"
    minimal = _bounded({"type": "gyroid", "period": 1, "thickness": 0.1}, _BOUNDED)

    type: Literal["gyroid"]


class SchwarzP(_Lattice):
    node = n.SchwarzP
    description = "triply periodic Schwarz P network or sheet (unbounded)"
    minimal = _bounded({"type": "schwarz_p", "period": 1}, _BOUNDED)

    type: Literal["schwarz_p"]


class Diamond(_Lattice):
    node = n.Diamond
    description = "triply periodic diamond network or sheet (unbounded)"
    minimal = _bounded({"type": "diamond", "period": 1, "thickness": 0.1}, _BOUNDED)

    type: Literal["diamond"]


# --- skeletons and blends ---------------------------------------------------------------------

MAX_BEZIER_POINTS = 64  # one Bézier curve of degree n − 1 costs O(n²) a sample: longer curves are
# catmull_rom (or several skeletons); 4096 control points would need gigabytes just to be sampled
POINT_COUNTS = {"point": (1, 1), "segment": (2, 2), "polyline": (2, None),
                "bezier": (2, MAX_BEZIER_POINTS), "catmull_rom": (2, None)}
Kernel = Literal["wyvill", "blinn", "metaball", "soft_object"]
# A number or a list, told apart by the input's own form so an error names one form, not both.
Radius = Annotated[
    Union[Annotated[Positive, Tag("number")], Annotated[list[Positive], Tag("list")]],
    Discriminator(lambda v: "list" if isinstance(v, (list, tuple)) else "number"),
]


class Skeleton(NodeModel):
    node = n.Skeleton
    category = "skeletal"
    description = "surface at distance `radius` from a point, segment or curve; a blob inside a blend"
    minimal = {"type": "skeleton", "shape": "catmull_rom", "points": [[-1, 0, 0], [0, 0.5, 0], [1, 0, 0]],
               "radius": [0.2, 0.35, 0.2]}

    type: Literal["skeleton"]
    shape: Literal["point", "segment", "polyline", "bezier", "catmull_rom"]
    points: list[Vec3] = Field(min_length=1, max_length=4096)
    radius: Radius = Field(description="one value, or one per point")
    kernel: Kernel = "wyvill"
    falloff: Number = Field(2.0, gt=1, le=16, description="kernel support as a multiple of radius")
    weight: Number = Field(1.0, description="potential weight in a blend; negative carves")

    @field_validator("points")
    @classmethod
    def _point_count(cls, points, info):
        shape = info.data.get("shape")
        if shape is None:
            return points  # the shape itself is invalid and reported
        low, high = POINT_COUNTS[shape]
        if len(points) < low or (high is not None and len(points) > high):
            want = (f"exactly {low}" if low == high else f"at least {low}" if high is None
                    else f"{low} to {high}")
            raise ValueError(f"shape {shape!r} needs {want} point(s), got {len(points)}")
        return points

    @field_validator("radius")
    @classmethod
    def _radius_count(cls, radius, info):
        points = info.data.get("points")
        if isinstance(radius, list) and points is not None and len(radius) != len(points):
            raise ValueError(f"radius has {len(radius)} values but there are {len(points)} points; "
                             "give one radius, or one per point")
        return radius


class Blend(NodeModel):
    node = n.Blend
    category = "skeletal"
    description = "BlobTree sum of the children's potentials; the surface is F = iso"
    minimal = {"type": "blend", "children": [
        {"type": "skeleton", "shape": "point", "points": [[-0.5, 0, 0]], "radius": 0.5},
        {"type": "skeleton", "shape": "point", "points": [[0.5, 0, 0]], "radius": 0.5}]}

    type: Literal["blend"]
    children: list[SceneNode] = Field(min_length=1)
    iso: Number = Field(0.5, gt=0, description="level of the summed potential that is the surface")
    kernel: Kernel = Field("wyvill", description="kernel for children that are not skeletons")
    reach: Positive = Field(0.25, description="how far a non-skeleton child's potential reaches")


# --- operators --------------------------------------------------------------------------------


class Union_(NodeModel):
    node = n.Union
    category = "boolean"
    description = "union of the children (smooth > 0 blends them)"
    minimal = {"type": "union", "smooth": 0.2, "children": [_SPHERE, {**_BOX, "center": [1, 0, 0]}]}

    type: Literal["union"]
    children: list[SceneNode] = Field(min_length=2)
    smooth: NonNegative = 0.0


class Intersection(NodeModel):
    node = n.Intersection
    category = "boolean"
    description = "intersection of the children"
    minimal = {"type": "intersection", "children": [_SPHERE, _BOX]}

    type: Literal["intersection"]
    children: list[SceneNode] = Field(min_length=2)
    smooth: NonNegative = 0.0


class Difference(NodeModel):
    node = n.Difference
    category = "boolean"
    description = "the first child minus all the rest"
    minimal = {"type": "difference", "children": [_BOX, _SPHERE]}

    type: Literal["difference"]
    children: list[SceneNode] = Field(min_length=2, description="the first minus all the rest")
    smooth: NonNegative = 0.0


class Complement(NodeModel):
    node = n.Complement
    category = "boolean"
    description = "inside and outside swapped (unbounded)"
    minimal = _bounded({"type": "complement", "child": _SPHERE}, {"type": "box", "size": [3, 3, 3]})

    type: Literal["complement"]
    child: SceneNode


class Morph(NodeModel):
    node = n.Morph
    category = "boolean"
    description = "(1 − t)·f_a + t·f_b"
    minimal = {"type": "morph", "t": 0.5, "children": [_SPHERE, _BOX]}

    type: Literal["morph"]
    children: list[SceneNode] = Field(min_length=2, max_length=2)
    t: Number = Field(0.5, ge=0, le=1)


class Shell(NodeModel):
    node = n.Shell
    category = "modifier"
    description = "hollow wall of `thickness` centred on the surface"
    minimal = {"type": "shell", "thickness": 0.1, "child": _SPHERE}

    type: Literal["shell"]
    child: SceneNode
    thickness: GradedPositive = Field(description="wall width, centred on the surface" + _GRADED)


class Offset(NodeModel):
    node = n.Offset
    category = "modifier"
    description = "grow (+) or shrink (−)"
    minimal = {"type": "offset", "distance": 0.2, "child": _BOX}

    type: Literal["offset"]
    child: SceneNode
    distance: GradedNumber = Field(description="positive grows, negative shrinks" + _GRADED)


class Redistance(NodeModel):
    node = n.Redistance
    category = "modifier"
    description = "the Euclidean distance to the child's surface, from the child's mesh at `resolution`"
    minimal = {"type": "redistance", "resolution": 48, "child": {"type": "blend", "children": [
        {"type": "skeleton", "shape": "point", "points": [[-0.4, 0, 0]], "radius": 0.5},
        {"type": "skeleton", "shape": "point", "points": [[0.4, 0, 0]], "radius": 0.5}]}}

    type: Literal["redistance"]
    child: SceneNode
    resolution: Annotated[int, Strict(), Field(ge=8, le=1024)] = Field(
        128, description="cells along the longest side of the child's bounds for its mesh: the "
        "distance is exact to that mesh, within about a cell of the child's surface")


class Rotation(BaseModel):
    """Either ``axis`` and ``angle`` (degrees), or ``euler`` [x, y, z] in degrees (x, then y, then z)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)
    axis: Vec3 | None = None
    angle: Number | None = None
    euler: Vec3 | None = None

    @model_validator(mode="after")
    def _one_form(self):
        axis_form = self.axis is not None or self.angle is not None
        if axis_form == (self.euler is not None):
            raise ValueError('give either {"axis": [x, y, z], "angle": degrees} or {"euler": [x, y, z]}')
        if axis_form and (self.axis is None or self.angle is None):
            raise ValueError("axis and angle go together: give both")
        if self.axis is not None and not any(self.axis):
            raise ValueError("axis must not be the zero vector")
        return self


class Transform(NodeModel):
    node = n.Transform
    category = "transform"
    description = "translate, rotate (axis-angle or euler, degrees) and scale the child"
    minimal = {"type": "transform", "translate": [0, 0, 1], "rotate": {"axis": [0, 0, 1], "angle": 45},
               "scale": [1, 2, 1], "child": _BOX}

    type: Literal["transform"]
    child: SceneNode
    translate: Vec3 = ORIGIN
    rotate: Rotation | None = None
    scale: Annotated[PositiveVec3, BeforeValidator(_scalar_to_vec3, json_schema_input_type=Union[
        Positive, PositiveVec3])] = Field((1.0, 1.0, 1.0), description="[sx, sy, sz], or one number for all three")


class Twist(NodeModel):
    node = n.Twist
    category = "transform"
    description = "twist about z, degrees per unit length"
    minimal = {"type": "twist", "rate": 45, "child": {"type": "box", "size": [1, 1, 3]}}

    type: Literal["twist"]
    child: SceneNode
    rate: Number = Field(description="degrees per unit length along z")


class Bend(NodeModel):
    node = n.Bend
    category = "transform"
    description = "bend in the xz-plane along x"
    minimal = {"type": "bend", "rate": 20, "child": {"type": "box", "size": [3, 0.5, 0.5]}}

    type: Literal["bend"]
    child: SceneNode
    rate: Number = Field(description="degrees per unit length along x, bending in the xz-plane")


class Taper(NodeModel):
    node = n.Taper
    category = "transform"
    description = "scale change per unit length along z"
    minimal = {"type": "taper", "rate": 0.2, "child": {"type": "cylinder", "radius": 0.5, "height": 2}}

    type: Literal["taper"]
    child: SceneNode
    rate: Number = Field(description="scale change per unit length along z")


class Mirror(NodeModel):
    node = n.Mirror
    category = "transform"
    description = "reflect the positive side onto the negative"
    minimal = {"type": "mirror", "axes": ["x"],
               "child": {"type": "sphere", "radius": 0.5, "center": [1, 0, 0]}}

    type: Literal["mirror"]
    child: SceneNode
    axes: list[Literal["x", "y", "z"]] = Field(min_length=1, max_length=3)

    @field_validator("axes")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError(f"axes must not repeat, got {v}")
        return v


class Repeat(NodeModel):
    node = n.Repeat
    category = "transform"
    description = "copies spaced by `spacing`, `count` per axis (infinite without it)"
    minimal = {"type": "repeat", "spacing": [1, 1, 1], "count": [3, 1, 1],
               "child": {"type": "sphere", "radius": 0.4}}

    type: Literal["repeat"]
    child: SceneNode
    spacing: PositiveVec3
    count: tuple[Count, Count, Count] | None = None


MODELS: dict[str, type[NodeModel]] = {
    m.model_fields["type"].annotation.__args__[0]: m
    for m in (Sphere, Ellipsoid, Box, Cylinder, Cone, Capsule, Torus, Plane, Superellipsoid,
              Gyroid, SchwarzP, Diamond, Skeleton, Blend, Union_, Intersection, Difference,
              Complement, Morph, Shell, Offset, Redistance, Transform, Twist, Bend, Taper, Mirror, Repeat,
              Mesh)
}
SceneNode = Annotated[Union[tuple(MODELS.values())], Field(discriminator="type")]
for _model in (*MODELS.values(), FieldMap, PositiveFieldMap, NonNegativeFieldMap):
    _model.model_rebuild()
SCENE_ADAPTER = TypeAdapter(SceneNode)
NODE_TYPES = tuple(MODELS)
