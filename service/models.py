"""Request and response envelopes. The scene inside them is validated by ``sdf`` itself.

``scene`` is typed as a plain JSON object here and documented as ``SceneNode`` (the union of
every node type), because the service validates it with ``sdf.scene.validate`` after checking
node count and depth: that gives pointers into the scene and keeps deep trees a clean 413.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
    WithJsonSchema,
    field_validator,
    model_validator,
)

import sdf
from sdf.io.gltf_compress import COMPRESSIONS

FORMATS = tuple(sdf.EXPORTERS)
Format = Literal[FORMATS]  # type: ignore[valid-type]
DEFAULT_RESOLUTION = 128
Vec3 = tuple[float, float, float]
# Request fields take JSON's own types only (no "64" for 64, no 64.5 for an integer, no "yes" for true),
# so that the OpenAPI schema accepts exactly what the server accepts.
Int = Annotated[int, Strict()]
Number = Annotated[float, Strict()]  # integers are numbers too
Bool = Annotated[bool, Strict()]
Point = tuple[Number, Number, Number]
SCENE_MARK = "x-sdf-scene"  # service.openapi replaces this placeholder with a $ref to SceneNode
SCENE_REF = {"type": "object", SCENE_MARK: True}
Scene = Annotated[dict[str, Any], WithJsonSchema(SCENE_REF)]


class _Envelope(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class Bounds(_Envelope):
    """An axis-aligned box to mesh; ``max`` must exceed ``min`` on every axis."""

    min: Point
    max: Point

    @model_validator(mode="after")
    def _ordered(self):
        if any(hi <= lo for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"bounds max {list(self.max)} must exceed min {list(self.min)} on every axis")
        if any(abs(hi - lo) == float("inf") for lo, hi in zip(self.min, self.max)):  # ±1e308: max − min overflows
            raise ValueError("bounds are too large: max - min must be a finite number on every axis; use sizes "
                             "up to about 1e300")
        return self


Extractor = Annotated[Literal["marching_cubes", "dual"], Field(
    description="'marching_cubes' (default, fastest) rounds sharp edges and corners by up to half a cell; 'dual' "
    "places vertices from the edge crossings and the field's normals there, so the edges and corners of boxes, "
    "cylinders and sharp booleans stay sharp (SPEC §6.4): still closed, manifold and outward, and no two "
    "triangles intersect; it takes many times longer and gives about twice the triangles")]
Simplify = Annotated[Number, Field(
    ge=0, description="with extractor 'dual' only: a tolerance in cells (default 0, none); where the surface "
    "moves by less than it, edges are collapsed, so flat faces take few triangles and sharp edges stay (0.1 "
    "keeps about a tenth of marching cubes' triangles on a CSG part)", examples=[0.1])]


class _Extracted(_Envelope):
    """The check of the requests that take ``extractor`` then ``simplify`` (/v1/mesh, /v1/jobs,
    /v1/render): one rule, one message, wherever the two fields are."""

    @field_validator("simplify", check_fields=False)
    @classmethod
    def _simplify_needs_dual(cls, simplify: float, info: ValidationInfo) -> float:
        if simplify and info.data.get("extractor") != "dual":
            raise ValueError(f"simplify {simplify} needs extractor 'dual'")
        return simplify


class MeshRequest(_Extracted):
    """A scene to polygonize, and how."""

    scene: Scene
    resolution: Int | None = Field(
        None, ge=2, description="cells along the longest side of the bounds; default 128, at most the "
        "server's SDF_MAX_RESOLUTION (413 past it)", examples=[64])
    bounds: Bounds | None = Field(
        None, description="the box to mesh; by default the scene's own bounds plus a margin of a few "
        "cells. An unbounded scene (plane, lattice, infinite repeat…) needs it")
    format: Format = Field("glb", description="glb, gltf, obj, stl (binary), ply (binary), off or 3mf (3D "
                           "printing, millimetres); all but stl carry vertex colours when a node has a color")
    booleans: Literal["field", "exact"] = Field(
        "field", description="'field' (default): booleans are min/max of the children's fields, so "
        "marching cubes rounds their sharp edges; 'exact': sharp booleans (smooth 0) are built by "
        "manifold3d from their children's meshes, so intersection curves stay crisp (smooth booleans "
        "and everything else stay in the field); the mesh is still closed and manifold")
    extractor: Extractor = "marching_cubes"
    simplify: Simplify = 0
    decimate: Number | None = Field(
        None, gt=0, le=1, description="fraction of triangles to keep, in (0, 1]; the decimated mesh "
        "is still closed and manifold, of the same genus and components, and its volume is restored to "
        "the undecimated mesh's", examples=[0.1])
    smooth: Int | None = Field(
        None, ge=0, description="iterations of Taubin smoothing (volume-preserving; done before "
        "decimating); at most the server's SDF_MAX_SMOOTH_ITERATIONS (413 past it)", examples=[10])
    compression: Literal[COMPRESSIONS] = Field(  # type: ignore[valid-type]
        "none", description="glb and gltf only (SPEC §6.5): 'none' (default); 'quantize' "
        "(KHR_mesh_quantization: 14-bit positions, 8-bit normals); 'meshopt' (EXT_meshopt_compression "
        "over quantized attributes: about 8x smaller than 'none', decoded by three.js's MeshoptDecoder); "
        "'draco' (KHR_draco_mesh_compression: smallest, slowest to decode). Positions stay within "
        "1/16,384 of the bounding box's size; extensionsRequired names the extension")

    @field_validator("compression")
    @classmethod
    def _gltf_only(cls, compression: str, info: ValidationInfo) -> str:
        fmt = info.data.get("format")
        if compression != "none" and fmt not in ("glb", "gltf"):
            raise ValueError(f"compression {compression!r} is for glb and gltf, not {fmt}")
        return compression


class EvaluateRequest(_Envelope):
    """Points at which to sample the scene's field."""

    scene: Scene
    points: Annotated[list[Any], WithJsonSchema(
        {"type": "array", "items": {"type": "array", "items": {"type": "number"},
                                    "minItems": 3, "maxItems": 3},
         "description": "[[x, y, z], …]; at most the server's SDF_MAX_POINTS (413 past it)"})]
    gradient: Bool = Field(False, description="also return the field gradient at each point")
    color: Bool = Field(False, description="also return the surface colour at each point (SPEC §6.3): "
                        "[r, g, b] in 0..1, sRGB; #d9a441 where no node has a colour")


class ValidateRequest(_Envelope):
    """A scene to check without meshing it."""

    scene: Scene


DEFAULT_VERIFY_RESOLUTION = 96


class VerifyRequest(_Envelope):
    """A scene whose booleans to cross-check against manifold3d."""

    scene: Scene
    resolution: Int | None = Field(
        None, ge=2, description="cells along the longest side of each boolean's own bounds; default 96, "
        "at most the server's SDF_MAX_RESOLUTION (413 past it)", examples=[64])
    bounds: Bounds | None = Field(
        None, description="the box to check booleans in that are unbounded (a plane, a lattice…); "
        "bounded booleans are checked over their own bounds")
    extractor: Extractor = Field("marching_cubes", description="the extractor of both meshes compared, the "
                                 "boolean's field and each child's: as for /v1/mesh")


HexColor = Annotated[str, Field(pattern=r"^#[0-9a-fA-F]{6}$")]
Unit = Annotated[Number, Field(ge=0, le=1)]
Color = HexColor | tuple[Unit, Unit, Unit]


class RenderRequest(_Extracted):
    """A scene to mesh and picture from a camera: a PNG preview rendered on the server."""

    scene: Scene
    resolution: Int | None = Field(
        None, ge=2, description="as for /v1/mesh: cells along the longest side of the bounds; default 128, "
        "at most the server's SDF_MAX_RESOLUTION (413 past it)", examples=[96])
    bounds: Bounds | None = Field(None, description="as for /v1/mesh")
    booleans: Literal["field", "exact"] = Field("field", description="as for /v1/mesh")
    extractor: Extractor = "marching_cubes"
    simplify: Simplify = 0
    width: Int = Field(640, ge=16, description="picture width in pixels; at most SDF_MAX_IMAGE_SIZE (413)")
    height: Int = Field(480, ge=16, description="picture height in pixels; at most SDF_MAX_IMAGE_SIZE (413)")
    azimuth: Number = Field(30, ge=-360, le=360, description="camera angle about the z axis, degrees: 0 "
                           "looks from -y (the front), 90 from +x")
    elevation: Number = Field(20, ge=-90, le=90, description="camera angle above the xy-plane, degrees")
    zoom: Number = Field(1, gt=0, le=100, description="1 fits the mesh's bounding sphere; 2 is twice as close")
    color: Color | None = Field(None, description="one surface colour for the whole mesh, '#rrggbb' or "
                                "[r, g, b] in 0..1; by default the scene's own colours (SPEC §6.3)")
    background: Color = Field("#ffffff", description="background colour, '#rrggbb' or [r, g, b] in 0..1")
    edges: Bool = Field(False, description="draw the triangle edges too (method 'mesh' only)")
    method: Literal["mesh", "trace"] = Field(
        "mesh", description="'mesh' (default): mesh the scene at `resolution`, then draw the mesh; 'trace': "
        "sphere-trace the field itself, no mesh (SPEC §6.5): steps bounded by the field's slope bound so "
        "thin parts are not stepped over, screen tiles the interval evaluator proves empty skipped; same "
        "camera and colours. `resolution`, `booleans`, `extractor`, `simplify` and `edges` do not apply to it")

    def view(self) -> dict:
        """The camera and look, as ``sdf.render.render`` takes them (colour None: the mesh's own)."""
        return {"width": self.width, "height": self.height, "azimuth": self.azimuth,
                "elevation": self.elevation, "zoom": self.zoom, "color": self.color,
                "background": self.background, "edges": self.edges}


# --- responses --------------------------------------------------------------------------------


class ErrorItem(BaseModel):
    pointer: str = Field(description="JSON Pointer into the request body, e.g. /scene/children/1/radius")
    message: str = Field(description="what is wrong and what is allowed")
    kind: str = Field("", description="machine-readable error kind")


class ProblemBody(BaseModel):
    """RFC 9457 problem details."""

    model_config = ConfigDict(extra="allow", title="Problem")
    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[ErrorItem] | None = Field(None, description="validation errors, each with a pointer")
    limit: str | None = Field(None, description="for 413: the limit that was exceeded")
    limit_value: float | None = Field(None, description="for 413: the limit's value on this server")
    setting: str | None = Field(None, description="for 413: the environment variable that sets it")


class BoundsOut(BaseModel):
    min: Vec3
    max: Vec3


class ValidateResponse(BaseModel):
    valid: bool
    node_count: int
    depth: int = Field(description="nesting depth; the root alone has depth 1")
    bounds: BoundsOut | None = Field(description="conservative bounds, or null when unbounded")
    warnings: list[str]


class EvaluateResponse(BaseModel):
    values: list[float | None] = Field(description="f at each point (< 0 inside); null if not finite")
    gradients: list[Vec3] | None = Field(None, description="∇f at each point, when asked")
    colors: list[Vec3] | None = Field(None, description="sRGB [r, g, b] in 0..1 at each point, when asked")


class VerifyDistance(BaseModel):
    max: float | None = Field(description="largest nearest-sample distance (null: one mesh is empty)")
    p99: float | None = Field(description="99th percentile of the nearest-sample distances")
    mean: float | None = Field(description="mean nearest-sample distance")


class VerifyTolerance(BaseModel):
    distance: float = Field(description="2·√3·step: twice the cell diagonal; compared with distance.p99")
    volume: float = Field(description="step/2 × surface area of the manifold3d boolean; compared with "
                          "symmetric_difference_volume")


class VerifyBoolean(BaseModel):
    """The cross-check of one boolean node (or why it cannot be cross-checked)."""

    pointer: str = Field(description="JSON Pointer to the boolean in the request, e.g. /scene/children/0")
    type: str = Field(description="union, intersection, difference or blend")
    comparable: bool = Field(description="false for smooth booleans, blends, unbounded booleans and "
                             "results thinner than the grid resolves")
    agrees: bool | None = Field(description="the field mesh and manifold3d's boolean agree within the "
                                "tolerance; null when not comparable")
    reason: str | None = Field(None, description="why the node is not comparable")
    field_volume: float | None = Field(None, description="volume of the mesh of the boolean's own field")
    exact_volume: float | None = Field(None, description="volume of manifold3d's boolean of the "
                                       "children's meshes")
    relative_difference: float | None = Field(None, description="|field − exact| / |exact| volume "
                                              "(null when not a finite number)")
    symmetric_difference_volume: float | None = Field(None, description="volume of the symmetric "
                                                      "difference of the two solids")
    distance: VerifyDistance | None = Field(None, description="two-sided distance between the two "
                                            "surfaces, sampled at vertices and face centroids")
    step: float | None = Field(None, description="the grid step h of the check")
    tolerance: VerifyTolerance | None = None


class VerifyResponse(BaseModel):
    resolution: int
    booleans: list[VerifyBoolean] = Field(description="every boolean and blend node, depth first")
    checked: int = Field(description="how many booleans were comparable and checked")
    agrees: bool = Field(description="every checked boolean agrees (true when none was checked)")


class JobCreated(BaseModel):
    id: str
    status: Literal["queued", "running", "done", "failed"]
    location: str


class JobStatus(BaseModel):
    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled"] = Field(
        description="cancelled: by DELETE /v1/jobs/{id} (its result answers 409)")
    progress: float = Field(ge=0, le=1)
    format: str
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    expires_at: float | None = Field(None, description="when a finished job and its result are dropped")
    vertices: int | None = None
    triangles: int | None = None
    result: str | None = Field(None, description="URL of the result, once done")
    error: ProblemBody | None = Field(None, description="why the job failed")


class AssetInfo(BaseModel):
    """An uploaded mesh (``POST /v1/assets``): name it in a scene as ``{"type": "mesh", "asset": id}``."""

    id: str = Field(description="sha256:<hex of the file's bytes>: the same file always has the same id",
                    pattern=r"^sha256:[0-9a-f]{64}$")
    format: str = Field(description="the file's format, from its media type (stl, obj, ply, off, glb)")
    bytes: int = Field(description="size of the uploaded file")
    vertices: int
    triangles: int
    bounds: BoundsOut = Field(description="axis-aligned box of the vertices, scene coordinates (Z-up)")
    closed: bool = Field(description="watertight and consistently oriented: every directed edge once, "
                         "and its reverse once")
    volume: float | None = Field(description="enclosed volume (divergence theorem, positive when the "
                                 "triangles face outward); null unless closed")


class NodeKey(BaseModel):
    name: str
    required: bool
    default: Any = None
    description: str | None = None


class NodeEntry(BaseModel):
    type: str
    category: str
    description: str
    keys: list[NodeKey]
    schema_: dict = Field(alias="schema")
    example: dict
    used_in: list[str] = Field(description="the files of openapi/examples that use this type")


class NodeCatalogue(BaseModel):
    count: int
    nodes: list[NodeEntry]
    defs: dict = Field(alias="$defs", description="schemas that the node schemas refer to")


class Health(BaseModel):
    status: str


class Ready(BaseModel):
    status: str
    workers: int
    busy: int
    queued: int
    queue_limit: int
    cache: str
    jobs: str
