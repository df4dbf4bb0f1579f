"""The stateless kinematics operations, shared by the routes and the CLI.

Each function takes the validated request model and returns the response
model, so ``assembly-modes ik --json`` prints what ``POST
/v1/kinematics/inverse`` answers, by construction.
"""
from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel

from kinematics import (ArchitectureSingularityError, InputError, det_a, forward_kinematics, inverse_kinematics,
                        joint_slice, track_joint_path, within_limits)

from .errors import InvalidRequest, RequestTooLarge
from .schemas import (ForwardRequest, ForwardResponse, InverseRequest, InverseResponse, JointSliceRequest,
                      JointSliceResponse, TrackRequest, TrackResponse)

__all__ = ["check_count", "forward", "inverse", "joint_slice_section", "render_json", "track"]


def check_count(items: Sequence, loc: Sequence[str], limit: int) -> None:
    """Refuse a request with more than ``limit`` poses or joint vectors (413)."""
    if len(items) > limit:
        raise RequestTooLarge(loc, len(items), limit)


def render_json(model: BaseModel) -> str:
    """A response model as the API sends it (Starlette's JSONResponse encoding)."""
    return json.dumps(model.model_dump(mode="json"), ensure_ascii=False, allow_nan=False,
                      separators=(",", ":"))


def inverse(request: InverseRequest, *, max_poses: int) -> InverseResponse:
    """``POST /v1/kinematics/inverse``: joints, limits and det A of each pose."""
    check_count(request.poses, ("body", "poses"), max_poses)
    geometry = request.geometry.to_kinematics()
    poses = np.asarray(request.poses, dtype=float)
    joints = inverse_kinematics(geometry, poses)
    inside = within_limits(geometry, joints)
    dets = det_a(geometry, poses)
    return InverseResponse.model_validate({"results": [
        {"joints": j, "within_limits": w, "det_a": d}
        for j, w, d in zip(joints.tolist(), inside.tolist(), dets.tolist(), strict=True)]})


def forward(request: ForwardRequest, *, max_poses: int) -> ForwardResponse:
    """``POST /v1/kinematics/forward``: every real assembly mode of each joint vector."""
    check_count(request.joints, ("body", "joints"), max_poses)
    geometry = request.geometry.to_kinematics()
    try:
        solutions = forward_kinematics(geometry, np.asarray(request.joints, dtype=float))
    except ArchitectureSingularityError as error:
        raise InvalidRequest(("body", "joints"), str(error), "architecture_singularity") from None
    poses, dets = solutions.poses.tolist(), solutions.det_a.tolist()
    return ForwardResponse.model_validate({"results": [
        {"solutions": [{"pose": p, "det_a": d} for p, d in zip(poses[i][:count], dets[i][:count], strict=True)]}
        for i, count in enumerate(solutions.count.tolist())]})


def joint_slice_section(request: JointSliceRequest) -> JointSliceResponse:
    """``POST /v1/kinematics/joint-slice``: singular curves, cusps and FK counts at ``rho_leg = value``."""
    try:
        section = joint_slice(request.geometry.to_kinematics(), request.leg, request.value,
                              resolution=request.resolution)
    except ArchitectureSingularityError as error:
        raise InvalidRequest(("body", "geometry"), str(error), "architecture_singularity") from None
    return JointSliceResponse.model_validate({
        "leg": section.leg, "value": section.value, "axes": section.axes, "cusps": section.cusps.tolist(),
        "singular_curves": [curve.tolist() for curve in section.singular_curves],
        "regions": {"a": section.a.tolist(), "b": section.b.tolist(), "solutions": section.solutions.tolist()}})


def track(request: TrackRequest, *, max_poses: int) -> TrackResponse:
    """``POST /v1/kinematics/track``: what FK continuation along a joint path does."""
    check_count(request.joint_path, ("body", "joint_path"), max_poses)
    geometry = request.geometry.to_kinematics()
    try:
        result = track_joint_path(geometry, request.start, request.joint_path, goal=request.goal,
                                  max_step=request.max_step)
    except InputError as error:
        raise InvalidRequest(("body", error.field), str(error)) from None
    return TrackResponse.model_validate({
        "outcome": result.outcome,
        "final_pose": None if result.final_pose is None else result.final_pose.tolist(),
        "reached_goal": result.reached_goal,
        "stop": {"index": result.stop_index, "fraction": result.stop_fraction, "pose": result.stop_pose.tolist(),
                 "joints": result.stop_joints.tolist()},
        "min_normalized_abs_det": result.min_normalized_abs_det,
        "events": [event.as_dict() for event in result.events],
        "poses": result.poses.tolist() if request.return_poses else None,
        "reason": result.reason})
