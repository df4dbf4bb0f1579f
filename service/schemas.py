"""Request and response models of the v1 API (DESIGN.md section 4).

The SDK (:mod:`service.client`) and the CLI use the same models, so a request
the CLI accepts is one the API accepts, and vice versa.

Numbers are bounded (finite, magnitude at most ``MAX_MAGNITUDE``) so that no
accepted input can overflow the kinematics into infinities or NaN, which JSON
cannot carry back.
"""
from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

import kinematics
from octree_store.analysis import DEFAULT_DEPTH, MAX_DEPTH, MIN_DEPTH, analysis_key

__all__ = [
    "ClassifyRequest", "ClassifyResponse", "FigureInfo", "FigureList", "FigureParameter", "PlanEvent", "PlanRequest", "PlanResponse", "ForwardRequest", "ForwardResponse", "ForwardResult",
    "Geometry", "Health", "InverseRequest", "InverseResponse", "InverseResult", "Manipulator",
    "ErrorItem", "InvalidBody", "ManipulatorCreate", "Message", "NotReadyBody", "PoseInfo", "Readiness",
    "Solution", "Status",
    "SEED_GEOMETRY",
]

MAX_MAGNITUDE = 1e6
"""Largest absolute coordinate, length or angle accepted."""

Coordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]
Length = Annotated[float, Field(allow_inf_nan=False, gt=0, le=MAX_MAGNITUDE)]
Point = tuple[Coordinate, Coordinate]
Pose = tuple[Coordinate, Coordinate, Coordinate]
JointVector = tuple[Length, Length, Length]


def _broadcast_limit(value):
    # A common limit stands for the same limit on each leg.  Broadcasting
    # before validation (instead of a Union) keeps error locations plain.
    return [value] * 3 if isinstance(value, (int, float)) and not isinstance(value, bool) else value


_LENGTH_SCHEMA = {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_MAGNITUDE}
Limits = Annotated[
    tuple[Length, Length, Length],
    BeforeValidator(_broadcast_limit),
    WithJsonSchema({"anyOf": [_LENGTH_SCHEMA, {"type": "array", "items": _LENGTH_SCHEMA,
                                               "minItems": 3, "maxItems": 3}]}),
]
Status = Literal["queued", "running", "ready", "failed"]

SEED_GEOMETRY: dict[str, Any] = {
    "base": [[0.0, 0.0], [15.91, 0.0], [0.0, 10.0]],
    "platform_sides": [17.04, 16.54, 20.84],
    "rho_min": 10.0,
    "rho_max": 32.0,
}
"""The seed example of Wenger & Chablat as an API Geometry."""

_EXAMPLE_POSE = [10.0, 12.0, 0.5]
_EXAMPLE_JOINTS = [20.0, 22.0, 18.0]
_GEOMETRY_FIELDS = re.compile(r"\b(platform_sides|platform|base|rho_min|rho_max)\b")
_ID = re.compile(r"^[0-9a-f]{64}$")


def _field_error(field: str, message: str, value: Any, kind: str = "geometry") -> ValidationError:
    # Raised inside a validator, a ValidationError keeps its own locations,
    # nested under the model's: the client sees e.g. body.geometry.base.
    return ValidationError.from_exception_data("Geometry", [InitErrorDetails(
        type=PydanticCustomError(kind, message), loc=(field,), input=value)])


class Geometry(BaseModel):
    """A planar 3-RPR: base points, platform points or side lengths, leg limits."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [SEED_GEOMETRY]})

    base: tuple[Point, Point, Point] = Field(description="Base points A1, A2, A3.")
    platform: tuple[Point, Point, Point] | None = Field(
        None, description="Platform points p1, p2, p3 in the platform frame; or give platform_sides.")
    platform_sides: tuple[Length, Length, Length] | None = Field(
        None, description="|B1B2|, |B2B3|, |B3B1|: B1 at the origin, B2 on +x, B3 at y > 0.")
    rho_min: Limits = Field(description="Lower leg limit, common or per leg.")
    rho_max: Limits = Field(description="Upper leg limit, common or per leg.")
    _geometry: kinematics.Geometry = PrivateAttr()

    @model_validator(mode="after")
    def _check(self):
        if (self.platform is None) == (self.platform_sides is None):
            raise _field_error("platform", "give exactly one of platform and platform_sides", self.platform)
        try:
            self._geometry = kinematics.Geometry.from_dict(self.model_dump(exclude_none=True))
        except ValueError as error:
            # kinematics names the offending field in its message; point the
            # error location at it.
            message = str(error)
            match = _GEOMETRY_FIELDS.search(message)
            field = match.group(1) if match else "base"
            raise _field_error(field, message, getattr(self, field)) from None
        return self

    def to_kinematics(self) -> kinematics.Geometry:
        """The validated :class:`kinematics.Geometry`."""
        return self._geometry

    @classmethod
    def from_kinematics(cls, geometry: kinematics.Geometry) -> Geometry:
        return cls.model_validate(geometry.to_dict())


class InverseRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"geometry": SEED_GEOMETRY, "poses": [_EXAMPLE_POSE]}]})

    geometry: Geometry
    poses: list[Pose] = Field(min_length=1, description="Poses [x, y, phi].")


class InverseResult(BaseModel):
    joints: tuple[float, float, float] = Field(description="[rho1, rho2, rho3] = IK(pose).")
    within_limits: bool = Field(description="Every leg within [rho_min, rho_max].")
    det_a: float = Field(description="det A at the pose (0 at a parallel singularity).")


class InverseResponse(BaseModel):
    results: list[InverseResult]


class ForwardRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"geometry": SEED_GEOMETRY, "joints": [_EXAMPLE_JOINTS]}]})

    geometry: Geometry
    joints: list[JointVector] = Field(min_length=1, description="Joint vectors [rho1, rho2, rho3].")


class Solution(BaseModel):
    pose: tuple[float, float, float] = Field(description="[x, y, phi], phi in [-pi, pi).")
    det_a: float


class ForwardResult(BaseModel):
    solutions: list[Solution] = Field(description="Every real assembly mode, sorted by phi.")


class ForwardResponse(BaseModel):
    results: list[ForwardResult]


class ManipulatorCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"geometry": SEED_GEOMETRY, "depth": 7, "name": "my-design"}]})

    geometry: Geometry
    depth: int | None = Field(None, ge=MIN_DEPTH, le=MAX_DEPTH,
                              description="Octree depth; the server's default when omitted.")
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$",
                             description="A unique name, usable wherever an id is.")

    @model_validator(mode="after")
    def _name_is_not_an_id(self):
        if self.name is not None and _ID.match(self.name):
            raise _field_error("name", "a name must not look like an id (64 hex digits)", self.name,
                               kind="name")
        return self


class Manipulator(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": analysis_key(kinematics.WENGER_CHABLAT, DEFAULT_DEPTH), "name": kinematics.SEED_NAME,
        "geometry": SEED_GEOMETRY, "depth": DEFAULT_DEPTH,
        "status": "running", "progress": 0.4, "error": None, "summary": None}]})

    id: str = Field(description="Content hash of (geometry, depth, algorithm version).")
    name: str | None
    geometry: Geometry
    depth: int
    status: Status
    progress: float = Field(ge=0, le=1)
    error: str | None
    summary: dict[str, Any] | None = Field(description="The analysis Summary once ready, else null.")


class ClassifyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"poses": [_EXAMPLE_POSE]}]})

    poses: list[Pose] = Field(min_length=1, description="Poses [x, y, phi].")


class PoseInfo(BaseModel):
    pose: tuple[float, float, float]
    in_workspace: bool
    joints: tuple[float, float, float]
    det_a: float
    component: int | None = Field(description="Workspace component.")
    aspect: int | None
    basic_region: int | None
    uniqueness_domains: list[int]
    on_boundary: bool = Field(description="On a surface between regions at this resolution.")


class ClassifyResponse(BaseModel):
    results: list[PoseInfo]


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"start": [-8.73, 12.18, -0.99], "goal": [-14.9, 1.58, 0.25]}]})

    start: Pose = Field(description="Start pose [x, y, phi].")
    goal: Pose = Field(description="Goal pose [x, y, phi].")
    max_step: Length | None = Field(
        default=None, description="Largest distance between consecutive path points in the metric "
                                  "sqrt(dx² + dy² + (L·dphi)²); by default half the finest leaf edge.")


class PlanEvent(BaseModel):
    index: int = Field(description="Index of the path point where the crossing happens.")
    kind: Literal["characteristic_surface", "singularity"]
    pose: tuple[float, float, float]


class PlanResponse(BaseModel):
    case: int = Field(ge=0, le=3, description="The paper's case: 0 no path, 1 different aspects, "
                                              "2 same aspect but different uniqueness domains, 3 same domain.")
    reason: str
    start: PoseInfo
    goal: PoseInfo
    connected: bool
    workspace_path: list[tuple[float, float, float]]
    joint_path: list[tuple[float, float, float]]
    events: list[PlanEvent]
    verified: bool = Field(description="FK continuation along the joint path from the start arrives at the goal.")
    max_step: float
    singularity: dict[str, Any] | None = Field(
        default=None, description="Case 1: where det A changes sign, and the condition for crossing it.")


class FigureParameter(BaseModel):
    name: str
    description: str


class FigureInfo(BaseModel):
    name: str
    description: str
    path: str = Field(description="Where to GET the PNG (query parameters optional).")
    width: int = Field(description="Width of the PNG, in pixels.")
    height: int = Field(description="Height of the PNG, in pixels.")
    parameters: list[FigureParameter] = Field(description="Query parameters the figure takes.")


class FigureList(BaseModel):
    figures: list[FigureInfo]


class NotReadyBody(BaseModel):
    """The 409 answer to a query on an analysis that is not ready."""

    detail: str
    id: str
    status: Status
    progress: float
    error: str | None


class Message(BaseModel):
    detail: str


class ErrorItem(BaseModel):
    loc: list[str | int] = Field(description="Where the error is, e.g. [\"body\", \"geometry\", \"base\"].")
    msg: str
    type: str


class InvalidBody(BaseModel):
    """The 422 (and 413) answer: one entry per error."""

    detail: list[ErrorItem]


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    status: Literal["ready", "unavailable"]
    database: str = Field(description="'ok', or why the database cannot be reached.")
    jobs: dict[str, int] = Field(description="Number of jobs by status.")
