"""Request and response models of the v1 API (docs/design.md section 4).

The SDK (:mod:`service.client`) and the CLI use the same models, so a request
the CLI accepts is one the API accepts, and vice versa.  The stateless
kinematics' models live in :mod:`service.kinematics_schemas` (light to
import) and are re-exported here.
"""
from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal, cast

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer, \
    model_validator
from pydantic_core import PydanticCustomError

import kinematics
from octree_store import planning
from octree_store.analysis import DEFAULT_DEPTH, MAX_DEPTH, analysis_key
from octree_store.answers import PoseInfo, Summary

from .formats import MESH_FORMATS
from .working_modes import WorkingModeVolume, mode_reach
from .kinematics_schemas import (EXAMPLE_POSE, MAX_MAGNITUDE, SEED_GEOMETRY, Coordinate, ForwardRequest,
                                 ForwardResponse, ForwardResult, Geometry, InverseRequest, InverseResponse,
                                 InverseResult, JointSliceRequest, JointSliceResponse, Length, Pose, SliceRegions,
                                 Solution, TrackEvent, TrackRequest, TrackResponse, TrackStop, field_error)

if TYPE_CHECKING:
    from .figures import FigureSpec
    from .jobs import Job

__all__ = [
    "ClassifiedPose", "ClassifyRequest", "LabelledPose", "ClassifyResponse", "CompareRequest", "Comparison",
    "DesignMetrics",
    "DesignRow",
    "FigureInfo", "FigureList", "FigureParameter", "JointSliceRequest", "JointSliceResponse", "SWEEP_PARAMETERS",
    "SweepAxis", "PlanEvent", "PlanRequest", "PlanResponse", "ForwardRequest", "ForwardResponse", "ForwardResult",
    "Geometry", "Health", "InverseRequest", "InverseResponse", "InverseResult", "Manipulator",
    "EmbeddedWorkerStatus", "ErrorItem", "InvalidBody", "LiveWorker", "MAX_MAGNITUDE", "MESH_FORMATS",
    "NameConflictBody", "ManipulatorCreate", "Message", "NotReadyBody", "PoseInfo", "Readiness",
    "SliceRegions", "Solution", "Status", "MIN_BUILDABLE_DEPTH", "DirectJointMotion", "SingularCrossing",
    "CrossingCondition", "TrackEvent", "TrackRequest",
    "TrackResponse", "TrackStop",
    "SEED_GEOMETRY", "verification_fields",
]

MIN_BUILDABLE_DEPTH = 5
"""Shallowest depth a request may ask for.  At depth 4 the seed and the
geometry base (0,0),(20,0),(8,16), sides (10,9,12), limits [8,30] fail ("too
coarse: no cell lies inside one basic region"); depth 5 builds both.
(``octree_store`` accepts 4, which some geometries survive.)"""

Depth = Annotated[int, Field(strict=True, ge=MIN_BUILDABLE_DEPTH, le=MAX_DEPTH)]
Status = Literal["queued", "running", "ready", "failed"]
_STATUSES: tuple[str, ...] = typing.get_args(Status)

_ID = re.compile(r"^[0-9a-f]{64}$")


def _not_an_id(name: str) -> str:
    if _ID.match(name):
        raise PydanticCustomError("name", "a name must not look like an id (64 hex digits)")
    return name


ManipulatorName = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"), AfterValidator(_not_an_id)]


class ManipulatorCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"geometry": SEED_GEOMETRY, "depth": 7, "name": "my-design"}]})

    geometry: Geometry
    depth: Depth | None = Field(
        None,
        description="Octree depth, built exactly. When omitted, the deepening rule applies: the analysis is "
                    "built at the server's default depth and one level deeper while it fails its own "
                    "verification, up to the server's max_depth; if even that fails it is served as unverified.")
    name: ManipulatorName | None = Field(None, description="A unique name, usable wherever an id is.")


class Manipulator(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": analysis_key(kinematics.WENGER_CHABLAT, DEFAULT_DEPTH), "name": kinematics.SEED_NAME,
        "geometry": SEED_GEOMETRY, "depth": DEFAULT_DEPTH, "max_depth": None,
        "status": "running", "progress": 0.4, "stage": "depth 7: basic regions", "eta_seconds": 21.5,
        "error": None, "summary": None, "working_modes": None}]})

    id: str = Field(description="Content hash of the request: (geometry, depth, algorithm version) for an "
                                "explicit depth; (geometry, default depth, max_depth, algorithm version) for "
                                "one built by the deepening rule.")
    name: str | None
    geometry: Geometry
    depth: int = Field(description="Octree depth of the analysis once ready (the depth the deepening rule "
                                   "kept); before, the depth requested or the one deepening starts from.")
    max_depth: int | None = Field(None, description="Registered without a depth: the deepest depth the "
                                                    "deepening rule may build. Null for an explicit depth.")
    status: Status
    progress: float = Field(ge=0, le=1)
    stage: str | None = Field(None, description="The build's stage, as its worker last reported it (with the "
                                                "depth being built); null while queued.")
    eta_seconds: float | None = Field(None, ge=0, description=(
        "Seconds until ready, estimated from the build's elapsed time and progress (the stages' fractions "
        "follow their share of a build's time); 0 once ready; null while queued, when failed, or too early to "
        "tell (progress under 2 %)."))
    error: str | None
    summary: Summary | None = Field(
        description="The analysis Summary once ready, else null. summary.verified is true only when every "
                    "entry of summary.checks ({name, value, limit, passed, detail}) passed.")
    working_modes: list[WorkingModeVolume] | None = Field(None, description=(
        "Once ready (with the summary), the workspace volume of every working mode of the geometry: the 8 sign "
        "triples of a 3-PRR or 3-RRR, the 3-RPR's one. The analysis is of the geometry's own mode (analysed: "
        "true); the others' volumes, Monte Carlo estimates with their standard errors, tell a designer which "
        "mode reaches most. Else null."))

    @classmethod
    def from_result(cls, job: Job, summary: Summary | None, *, now: datetime | None = None,
                    working_modes: list[WorkingModeVolume] | None = None) -> Manipulator:
        """From its job, the summary of the analysis serving it once ready (the depth it was built at), and
        the working modes' volumes (:func:`service.working_modes.working_mode_volumes`) to show with it."""
        return cls(id=job.id, name=job.name, geometry=Geometry.model_validate(job.geometry),
                   depth=summary.octree.depth if summary else job.depth, max_depth=job.max_depth,
                   status=job.status, progress=job.progress, stage=job.stage,
                   eta_seconds=_eta_seconds(job, now or datetime.now(UTC)), error=job.error, summary=summary,
                   working_modes=working_modes if summary else None)

    @model_serializer(mode="wrap")
    def _summary_as_stored(self, handler: SerializerFunctionWrapHandler):
        # The summary's JSON is the library's own (Summary.to_dict, the form the store keeps): a
        # field that is absent while None (deepening) is left out, not sent as null.
        out = handler(self)
        if self.summary is not None:
            out["summary"] = self.summary.to_dict()
        return out


ETA_MIN_PROGRESS = 0.02
"""Below this progress a build's estimate says too little: ``eta_seconds`` is null."""


def _eta_seconds(job: Job, now: datetime) -> float | None:
    """elapsed * (1 - progress) / progress of a running job, 0 for a ready one, else None."""
    if job.status == "ready":
        return 0.0
    if job.status != "running" or job.started_at is None or job.progress < ETA_MIN_PROGRESS:
        return None
    started = job.started_at if job.started_at.tzinfo else job.started_at.replace(tzinfo=UTC)  # SQLite: naive UTC
    elapsed = max((now - started).total_seconds(), 0.0)
    return round(elapsed * (1.0 - job.progress) / job.progress, 1)


class ClassifyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"poses": [EXAMPLE_POSE]}]})

    poses: list[Pose] = Field(min_length=1, description="Poses [x, y, phi].")


_ANALYSIS_VERIFIED = ("Whether the analysis this answer is computed on passed every check of its own "
                      "verification (summary.verified). When false, aspects, regions and domains may be wrong.")
_ANALYSIS_WARNING = ("Null on a verified analysis; otherwise which checks of summary.checks failed, "
                     "with their figures.")


def _row(values: np.ndarray) -> tuple[float, float, float]:
    """A vector of shape (3,) as the wire's 3-tuple of Python floats."""
    x, y, z = np.asarray(values, dtype=float).tolist()
    return x, y, z


def _rows(values: np.ndarray) -> list[tuple[float, float, float]]:
    """The rows of an array of shape (m, 3) as the wire's 3-tuples of Python floats (``.tolist()``, not per element).

    The three columns as lists, zipped into the rows' tuples: a plan's path holds hundreds of rows, and
    a list per row first (``map(tuple, rows.tolist())``) cost 40 % more, in twice the objects for the
    collector to count.
    """
    return list(zip(*np.asarray(values, dtype=float).reshape(-1, 3).T.tolist()))


def verification_fields(summary: Summary) -> dict[str, bool | str | None]:
    """``analysis_verified`` and ``analysis_warning`` of an answer computed on an analysis with this summary."""
    if summary.verified:
        return {"analysis_verified": True, "analysis_warning": None}
    failed = summary.failed_checks
    named = "; ".join(f"{check.name} ({check.detail})" for check in failed)
    return {"analysis_verified": False, "analysis_warning": (
        f"The analysis failed its own verification, so this answer may be wrong. Failed checks: {named}"
        if failed else "The analysis records no verification checks, so this answer is unchecked.")}


@dataclasses.dataclass(frozen=True, kw_only=True)
class LabelledPose(PoseInfo):
    """The labels of one pose (:class:`octree_store.answers.PoseInfo`), its joints null where out of reach."""

    # Wider than PoseInfo's on purpose: the library's NaN (a leg out of reach) is the wire's null.
    joints: tuple[float | None, float | None, float | None]  # type: ignore[assignment]
    """Its joint vector in the geometry's working mode; null for a leg that cannot reach the pose (3-PRR,
    3-RRR)."""
    det_a: float | None  # type: ignore[assignment]
    """det A there; null without inverse kinematics in the working mode."""

    @classmethod
    def of(cls, info: PoseInfo, **more) -> LabelledPose:
        """The labels of ``info``, and the fields ``more`` of a subclass."""
        return cls(**{field.name: getattr(info, field.name) for field in dataclasses.fields(info)}, **more)


@dataclasses.dataclass(frozen=True, kw_only=True)
class ClassifiedPose(LabelledPose):
    """The labels of one pose, and where it stands against the working modes."""

    in_working_mode: bool
    """Whether the pose has its inverse kinematics in the geometry's working mode (each platform point within its
    leg's reach, the limits aside): the analysis is of that mode, so a pose out of it is in no region of it.
    Always true for the 3-RPR."""
    working_modes: tuple[tuple[int, int, int], ...]
    """The working modes whose workspace holds the pose (inverse kinematics within the limits): the geometry's
    own among them exactly when in_workspace; the others are where the same pose is reached with the legs
    otherwise assembled (3-PRR, 3-RRR)."""


class ClassifyResponse(BaseModel):
    results: list[ClassifiedPose]
    analysis_verified: bool = Field(description=_ANALYSIS_VERIFIED)
    analysis_warning: str | None = Field(None, description=_ANALYSIS_WARNING)

    @classmethod
    def from_result(cls, results: Sequence[PoseInfo], summary: Summary,
                    geometry: kinematics.Manipulator) -> ClassifyResponse:
        """From the PoseInfo of the poses, the summary of the analysis that classified them, and its geometry."""
        poses = np.array([info.pose for info in results], dtype=float).reshape(-1, 3)
        solvable, within = mode_reach(geometry, poses)
        modes = geometry.working_modes.tolist()
        own = modes.index(list(geometry.working_mode))
        classified = [
            ClassifiedPose.of(info, in_working_mode=bool(solvable[own, i]),
                              working_modes=tuple(tuple(mode) for mode, inside
                                                  in zip(modes, within[:, i], strict=True) if inside))
            for i, info in enumerate(results)]
        return cls.model_validate({"results": classified, **verification_fields(summary)})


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

    @classmethod
    def from_result(cls, event: planning.PlanEvent) -> PlanEvent:
        return cls(index=event.index, kind=event.kind, pose=event.pose.tolist())


class SingularCrossing(BaseModel):
    """Where a case-1 path crosses det A = 0 (``octree_store.planning.SingularCrossing``)."""

    index: int = Field(description="Index of the crossing pose in workspace_path.")
    pose: tuple[float, float, float] = Field(description="The singular pose [x, y, phi], phi wrapped.")
    joints: tuple[float, float, float] = Field(description="Its joint vector [q1, q2, q3].")
    det_a: float = Field(description=(
        "det A at the crossing pose (a verified path has |normalised det A| <= 1e-6 there)."))
    det_sign_before: int = Field(description="Sign of det A before the crossing (-1 or 1).")
    det_sign_after: int = Field(description="Sign of det A after the crossing (-1 or 1).")
    kernel: tuple[float, float, float] = Field(
        description="Kernel direction of A at the crossing (dx, dy, dphi), unit in the metric.")
    along_kernel: bool = Field(description="Whether the path crosses along the kernel (Nenchev et al.'s "
                                           "singularity-consistent condition).")
    kernel_alignment: float = Field(description="|cos| of the angle between the path and the kernel at the "
                                                "crossing (1.0 when along it).")
    note: str = Field(description="The crossing condition, and whether this path meets it.")

    @classmethod
    def from_result(cls, crossing: planning.SingularCrossing) -> SingularCrossing:
        return cls(index=crossing.index, pose=crossing.pose.tolist(), joints=crossing.joints.tolist(),
                   det_a=crossing.det_a, det_sign_before=crossing.det_sign_before,
                   det_sign_after=crossing.det_sign_after, kernel=crossing.kernel.tolist(),
                   along_kernel=crossing.along_kernel, kernel_alignment=crossing.kernel_alignment,
                   note=crossing.note)


class CrossingCondition(BaseModel):
    """A case-1 answer without a crossing path: the condition a crossing must meet."""

    model_config = ConfigDict(extra="forbid")

    note: str

    @classmethod
    def from_result(cls, condition: planning.CrossingCondition) -> CrossingCondition:
        return cls(note=condition.note)


class DirectJointMotion(BaseModel):
    """What the straight joint segment IK(start) -> IK(goal) does under FK continuation from the start."""

    outcome: Literal["arrives", "other_assembly_mode", "singularity", "working_mode", "joint_limits"] = Field(
        description="'arrives': the robot reaches the goal (final pose within 1e-6 L of it, L the platform's "
                    "characteristic length); 'other_assembly_mode': it completes the segment in another "
                    "assembly mode, at the goal's joint values but not at the goal; 'singularity': it meets the "
                    "singular surface (FK continuation loses the assembly mode at a fold) and stops; "
                    "'working_mode': it would leave the geometry's working mode (a leg's serial singularity, "
                    "3-PRR and 3-RRR) and stops; 'joint_limits': the segment leaves the actuator limits (only "
                    "when a pose is outside the workspace).")
    final_pose: tuple[float, float, float] | None = Field(
        description="[x, y, phi] where the motion completes ('arrives', 'other_assembly_mode'), else null.")
    stop_fraction: float = Field(ge=0, le=1, description="Fraction of the segment where the motion stops "
                                                         "(1.0 when it completes).")
    stop_joints: tuple[float | None, float | None, float | None] = Field(description=(
        "[q1, q2, q3] where the motion stops; null for a leg that cannot reach the start (outcome "
        "'working_mode')."))
    stop_pose: tuple[float, float, float] = Field(description="The last tracked pose [x, y, phi].")
    min_normalized_abs_det: float = Field(
        description="Smallest |det A| / (|d1| |d2| |d3| L) met along the tracked part (0 at a singularity).")
    joint_path: list[tuple[float | None, float | None, float | None]] = Field(
        description="The straight segment, cut into joint-space steps of at most 0.01 L (its start alone when "
                    "the start or the goal is out of the working mode's reach).")
    tracked_poses: list[tuple[float, float, float]] = Field(
        description="The pose tracked at each joint_path point, up to the stop.")
    reason: str = Field(description="One sentence.")

    @classmethod
    def from_result(cls, motion: planning.DirectMotion) -> DirectJointMotion:
        # Built without validation, field types exact (see _rows): the library's DirectMotion is typed.
        final_pose = None if motion.final_pose is None else _row(motion.final_pose)
        return cls.model_construct(
            outcome=motion.outcome, final_pose=final_pose, stop_fraction=float(motion.stop_fraction),
            stop_joints=_row(motion.stop_joints), stop_pose=_row(motion.stop_pose),
            min_normalized_abs_det=float(motion.min_normalized_abs_det),
            joint_path=cast(list[tuple[float | None, float | None, float | None]], _rows(motion.joint_path)),
            tracked_poses=_rows(motion.tracked_poses), reason=motion.reason)


class PlanResponse(BaseModel):
    case: int = Field(ge=0, le=3, description=(
        "The paper's case, from the analysis labels, checked against the kinematics. 0: a pose is outside the "
        "workspace or the two are in different components: no path. 1: different aspects: every path crosses "
        "the singular surface (a singular change of assembly mode); the returned path crosses it once. 2: same "
        "aspect, no uniqueness domain holds both: a non-singular change of assembly mode is needed, and the "
        "returned path goes around a cusp, crossing characteristic surfaces; a pose and its same-aspect FK "
        "sibling (same joint values) are always case 2. 3: a uniqueness domain holds both: a path within it "
        "exists and is returned (see verified). Case 3 does NOT mean that the straight joint motion "
        "IK(start) -> IK(goal) arrives: read direct_joint_motion, or check your own motion with "
        "POST /v1/kinematics/track."))
    reason: str = Field(description="Why this case; where the labels and the straight joint motion disagree "
                                    "(case 2 but it arrives, case 3 but it does not), it says so.")
    start: LabelledPose
    goal: LabelledPose
    connected: bool
    workspace_path: list[tuple[float, float, float]]
    joint_path: list[tuple[float, float, float]]
    events: list[PlanEvent]
    verified: bool = Field(description=(
        "The returned path was checked by FK continuation: every joint vector within the limits, and "
        "continuation from the start along joint_path follows workspace_path point by point to the goal, det A "
        "keeping its sign (case 1: on each side of the one crossing). True is a guarantee for this path only; "
        "false means the check failed (the reason says where), not that no path exists."))
    max_step: float
    singularity: SingularCrossing | CrossingCondition | None = Field(
        default=None, description="Case 1: where det A changes sign, and the condition for crossing it (the "
                                  "condition alone when no crossing path was found); null otherwise.")
    direct_joint_motion: DirectJointMotion = Field(description=(
        "What the straight joint motion IK(start) -> IK(goal) does, by FK continuation from the start: "
        "independent of the case, and the honest answer to 'if I command this joint motion, where does the "
        "robot end up?'."))
    analysis_verified: bool = Field(description=_ANALYSIS_VERIFIED)
    analysis_warning: str | None = Field(None, description=_ANALYSIS_WARNING)

    @classmethod
    def from_result(cls, plan: planning.Plan, summary: Summary) -> PlanResponse:
        """From :class:`octree_store.planning.Plan` and the summary of the analysis it was planned on."""
        singularity = plan.singularity
        verification = verification_fields(summary)
        warning = verification["analysis_warning"]
        # Built without validation (the library's Plan is typed, and every field is given its wire type
        # here): validating a path's thousands of floats into tuples cost 2-3 ms a plan, as much as
        # serialising the answer.  tests/service/test_plan_schema.py holds this to the validated model.
        return cls.model_construct(
            case=int(plan.case), reason=plan.reason, start=LabelledPose.of(plan.start),
            goal=LabelledPose.of(plan.goal), connected=bool(plan.connected),
            workspace_path=_rows(plan.workspace_path), joint_path=_rows(plan.joint_path),
            events=[PlanEvent.from_result(event) for event in plan.events], verified=bool(plan.verified),
            max_step=float(plan.max_step),
            singularity=(SingularCrossing.from_result(singularity)
                         if isinstance(singularity, planning.SingularCrossing)
                         else None if singularity is None else CrossingCondition.from_result(singularity)),
            direct_joint_motion=DirectJointMotion.from_result(plan.direct_joint_motion),
            analysis_verified=bool(verification["analysis_verified"]),
            analysis_warning=None if warning is None else str(warning))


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

    @classmethod
    def from_result(cls, specs: Iterable[FigureSpec], manipulator_id: str) -> FigureList:
        """From the figures' specs (:data:`service.figures.FIGURES`), with their paths on this manipulator."""
        return cls(figures=[FigureInfo(
            name=spec.name, description=spec.description, width=spec.size[0], height=spec.size[1],
            path=f"/v1/manipulators/{manipulator_id}/figures/{spec.name}.png",
            parameters=[FigureParameter(name=k, description=v) for k, v in spec.parameters.items()])
            for spec in specs])


class MeshInfo(BaseModel):
    name: str = Field(description="The mesh's name, as in its path.")
    kind: Literal["workspace", "aspects", "aspect", "singular-surface", "basic-region", "uniqueness-domain"]
    id: int | None = Field(None, description="The aspect, basic region or uniqueness domain id.")
    aspect: int | None = Field(None, description="The aspect it lies in.")
    basic_component: int | None = Field(None, description="A basic region's basic component (its association).")
    volume: float | None = Field(None, description="The analysis's volume of the solid (none for a surface).")
    paths: dict[str, str] = Field(description="Where to GET it, by format (ply, stl, glb).")


class MeshList(BaseModel):
    grid: int = Field(description="Grid nodes per axis of the resampled labels the meshes are extracted from.")
    meshes: list[MeshInfo]

    @classmethod
    def from_result(cls, grid: int, entries: Iterable[dict[str, Any]], manipulator_id: str) -> MeshList:
        """From :meth:`service.meshes.AnalysisMeshes.available`, with their paths on this manipulator."""
        return cls(grid=grid, meshes=[MeshInfo(**entry, paths={
            f: f"/v1/manipulators/{manipulator_id}/meshes/{entry['name']}.{f}" for f in MESH_FORMATS})
            for entry in entries])


class NotReadyBody(BaseModel):
    """The 409 answer to a query on an analysis that is not ready."""

    detail: str
    id: str
    status: Status
    progress: float
    error: str | None


class Message(BaseModel):
    detail: str


class NameConflictBody(BaseModel):
    """The 409 answer to a registration whose name conflicts."""

    detail: str
    loc: list[str | int] = Field(description="The name's field: [\"body\", \"name\"], or [\"body\", \"names\", i].")
    id: str = Field(description="The manipulator that has the name, or that has another name.")
    name: str | None = Field(description="The name that manipulator has.")


class ErrorItem(BaseModel):
    loc: list[str | int] = Field(description="Where the error is, e.g. [\"body\", \"geometry\", \"base\"].")
    msg: str
    type: str


class InvalidBody(BaseModel):
    """The 422 (and 413) answer: one entry per error."""

    detail: list[ErrorItem]


class Health(BaseModel):
    status: Literal["ok"]


class LiveWorker(BaseModel):
    owner: str = Field(description="The worker's identity (host:pid:nonce), as written on the jobs it claims.")
    seconds_since_seen: float = Field(description="Since its last heartbeat (at most a lease).")


class EmbeddedWorkerStatus(BaseModel):
    alive: bool
    pid: int | None
    owner: str
    restarts: int = Field(description="Times the API restarted it after it died.")
    last_exit_code: int | None = Field(description="Exit code of the last child that died (-9: SIGKILL).")


class Readiness(BaseModel):
    status: Literal["ready", "degraded", "unavailable"] = Field(
        description="ready: database and at least one live worker; degraded: queries are answered but no "
                    "worker is alive, so queued builds wait; unavailable (503): no database.")
    database: str = Field(description="'ok', or why the database cannot be reached.")
    jobs: dict[str, int] = Field(description="Number of jobs by status.")
    workers: list[LiveWorker] = Field(default_factory=list, description="Workers seen within a lease.")
    embedded_worker: EmbeddedWorkerStatus | None = Field(
        default=None, description="The worker process the API supervises, if it runs one.")


PER_LEG_PARAMETERS = ("rho_min", "rho_max", "s_min", "s_max", "rail_angles", "distal", "proximal", "theta_min",
                      "theta_max")
"""The families' per-leg fields (a number or three): a sweep sets one leg's (``distal[1]``) or every leg's."""

SWEEP_PARAMETERS = (
    *(name for field in PER_LEG_PARAMETERS for name in (field, *(f"{field}[{i}]" for i in range(3)))),
    *(f"base[{i}][{j}]" for i in range(3) for j in range(2)),
    *(f"platform[{i}][{j}]" for i in range(3) for j in range(2)),
    *(f"platform_sides[{i}]" for i in range(3)),
    "platform_scale",
    "working_mode", *(f"working_mode[{i}]" for i in range(3)),
)
"""What a sweep may vary: a field of the base geometry's family.  Indices are
positions in the Geometry's arrays, from 0: ``rho_max[2]`` is leg 3's upper
limit, ``base[1][0]`` is the x of A2.  A per-leg field without an index
(``rho_max``, ``distal``) sets every leg; ``platform_scale`` multiplies the
platform (points or sides) of the base geometry; ``working_mode[i]`` takes
1 or -1 (leg i's sign), ``working_mode`` the index 0-7 of a working mode in
the order GET /v1/manipulators/{ref} lists them ([1, 1, 1], [1, 1, -1], ...,
[-1, -1, -1]), so one axis sweeps all eight."""

SweepParameter = Literal[SWEEP_PARAMETERS]  # type: ignore[valid-type]  # a Literal of a tuple of names, for pydantic
MAX_SWEEP_VALUES = 1000
"""Most values one sweep axis may list or generate (the design count is bounded separately)."""


class SweepAxis(BaseModel):
    """One swept parameter: explicit ``values``, or ``num`` values evenly spaced from ``start`` to ``stop``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"parameter": "rho_max", "values": [28, 32, 36]},
        {"parameter": "platform_scale", "start": 0.8, "stop": 1.2, "num": 3},
        {"parameter": "working_mode", "start": 0, "stop": 7, "num": 8}]})

    parameter: SweepParameter = Field(description="The geometry parameter to vary (see the endpoint's description).")
    values: list[Coordinate] | None = Field(None, min_length=1, max_length=MAX_SWEEP_VALUES)
    start: Coordinate | None = None
    stop: Coordinate | None = None
    num: Annotated[int, Field(strict=True, ge=1, le=MAX_SWEEP_VALUES)] | None = Field(
        None, description="Values from start to stop, both included.")

    @model_validator(mode="after")
    def _one_form(self):
        ranged = [self.start, self.stop, self.num]
        if self.values is None and None in ranged:
            missing = ["start", "stop", "num"][ranged.index(None)]
            raise field_error(missing, "give values, or start, stop and num", None, kind="sweep")
        if self.values is not None and any(v is not None for v in ranged):
            raise field_error("values", "give values, or start, stop and num, not both", self.values,
                               kind="sweep")
        return self

    @property
    def count(self) -> int:
        if self.values is not None:
            return len(self.values)
        assert self.num is not None  # _one_form: values, or start, stop and num
        return self.num

    def points(self) -> list[float]:
        """The swept values, in order."""
        if self.values is not None:
            return [float(v) for v in self.values]
        assert self.start is not None and self.stop is not None and self.num is not None  # _one_form
        return np.linspace(self.start, self.stop, self.num).tolist()


class CompareRequest(BaseModel):
    """A list of designs, or a base design and a sweep over one or two of its parameters."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"designs": [SEED_GEOMETRY, {**SEED_GEOMETRY, "rho_max": 36}], "depth": 5},
        {"base": SEED_GEOMETRY, "sweep": [{"parameter": "rho_max", "start": 28, "stop": 36, "num": 3}],
         "depth": 5}]})

    designs: list[Geometry] | None = Field(
        None, min_length=1, max_length=MAX_SWEEP_VALUES,
        description="Geometries to compare (at most the server's max_designs: 413 beyond).")
    base: Geometry | None = Field(None, description="The design a sweep starts from.")
    sweep: list[SweepAxis] | None = Field(
        None, min_length=1, max_length=2, description="One or two axes; two give their grid product, "
                                                      "the first axis varying slowest.")
    depth: Depth | None = Field(None, description="Octree depth of every design; the server's default when omitted.")
    names: list[ManipulatorName | None] | None = Field(
        None, description="A manipulator name per design (null for none), taken as POST /v1/manipulators "
                          "takes a name.")

    @model_validator(mode="after")
    def _one_form(self):
        if (self.designs is None) == (self.sweep is None):
            raise field_error("designs", "give designs, or base and sweep", self.designs, kind="compare")
        if self.sweep is None and self.base is not None:
            raise field_error("base", "base goes with sweep", None, kind="compare")
        if self.sweep is not None and self.base is None:
            raise field_error("base", "a sweep needs a base geometry", None, kind="compare")
        if self.sweep is not None and len(self.sweep) == 2 and self.sweep[0].parameter == self.sweep[1].parameter:
            raise field_error(("sweep", 1, "parameter"), "the two axes sweep the same parameter",
                               self.sweep[1].parameter, kind="sweep")
        return self


class DesignMetrics(BaseModel):
    """The comparison row of a ready design, read from its analysis summary."""

    workspace_volume: float = Field(description="Volume of the workspace in (x, y, phi): length² · rad.")
    aspects: int = Field(description="Number of aspects.")
    uniqueness_domains: int = Field(description="Number of uniqueness domains, all aspects together.")
    safe_regions: int = Field(description="Number of safe regions, all aspects together.")
    largest_safe_region_volume: float = Field(
        description="Workspace volume of the largest safe region (0 if none): where every joint motion inside "
                    "its joint image keeps the assembly mode, the designer's honest figure of merit.")
    largest_safe_region_share: float | None = Field(
        description="largest_safe_region_volume / workspace_volume (null for an empty workspace).")
    largest_domain_volume: float = Field(description="Volume of the largest uniqueness domain (0 if none).")
    largest_domain_share: float | None = Field(
        description="largest_domain_volume / workspace_volume (null for an empty workspace).")
    largest_domain_complete: bool | None = Field(
        description="Whether the largest uniqueness domain is complete (covers its aspect's whole reachable joint "
                    "image, up to the marked singular image); false for a partial domain, which IK maps onto only "
                    "largest_domain_joint_coverage of it (null if there is no domain).")
    largest_domain_joint_coverage: float | None = Field(
        description="The largest uniqueness domain's joint_coverage, 0..1 (null if there is no domain).")
    largest_complete_domain_volume: float = Field(
        description="Volume of the largest complete uniqueness domain (0 if none): the paper's figure, without "
                    "the partial domains.")
    partial_domains: int = Field(description="Number of partial uniqueness domains (complete false).")
    verified: bool = Field(description="The analysis passed every check of its own verification "
                                       "(summary.verified; low depths usually do not).")

    @classmethod
    def from_result(cls, summary: Summary) -> DesignMetrics:
        """The figures of merit of an analysis, from its Summary."""
        volume = summary.workspace.volume
        domains = summary.uniqueness_domains
        largest = max(domains, key=lambda domain: domain.volume, default=None)
        largest_volume = largest.volume if largest is not None else 0.0
        safe = summary.safe_regions
        largest_safe = max((region.workspace_volume for region in safe), default=0.0)
        return cls(
            safe_regions=len(safe), largest_safe_region_volume=largest_safe,
            largest_safe_region_share=largest_safe / volume if volume > 0 else None,
            workspace_volume=volume, aspects=len(summary.aspects), uniqueness_domains=len(domains),
            largest_domain_volume=largest_volume,
            largest_domain_share=largest_volume / volume if volume > 0 else None,
            largest_domain_complete=None if largest is None else largest.complete,
            largest_domain_joint_coverage=None if largest is None else largest.joint_coverage,
            largest_complete_domain_volume=max((domain.volume for domain in domains if domain.complete),
                                               default=0.0),
            partial_domains=sum(not domain.complete for domain in domains),
            verified=summary.verified)


class DesignRow(BaseModel):
    index: int = Field(description="Position in the expanded list of designs (the grid, row-major, for a sweep).")
    parameters: dict[str, float] = Field(description="The swept values of this design ({} for a list of designs).")
    id: str = Field(description="The manipulator's id: query or plan on it once ready.")
    name: str | None
    geometry: Geometry
    status: Status
    progress: float = Field(ge=0, le=1)
    error: str | None = Field(description="Why the build failed, if it did.")
    metrics: DesignMetrics | None = Field(description="Once ready, else null.")

    @classmethod
    def from_result(cls, index: int, parameters: dict[str, float], geometry: Geometry,
                    manipulator: Manipulator) -> DesignRow:
        """Row ``index`` of a comparison: the design's swept ``parameters`` and geometry, and its manipulator."""
        return cls(index=index, parameters=parameters, id=manipulator.id, name=manipulator.name, geometry=geometry,
                   status=manipulator.status, progress=manipulator.progress, error=manipulator.error,
                   metrics=None if manipulator.summary is None else DesignMetrics.from_result(manipulator.summary))


class Comparison(BaseModel):
    status: Literal["pending", "complete"] = Field(
        description="complete once every design is ready or failed (answered 200), pending before (202).")
    progress: float = Field(ge=0, le=1, description="Mean progress of the designs.")
    depth: int
    parameters: list[str] = Field(description="The swept parameters, in axis order ([] for a list of designs).")
    counts: dict[str, int] = Field(description="Number of designs by status.")
    designs: list[DesignRow]

    @classmethod
    def from_result(cls, rows: list[DesignRow], *, depth: int, parameters: list[str]) -> Comparison:
        """The table of ``rows``: complete once every design is ready or failed, progress their mean."""
        finished = [row.status in ("ready", "failed") for row in rows]
        return cls(status="complete" if all(finished) else "pending",
                   progress=float(np.mean([1.0 if done else row.progress for row, done in zip(rows, finished)])),
                   depth=depth, parameters=parameters,
                   counts={status: sum(row.status == status for row in rows) for status in _STATUSES},
                   designs=rows)
