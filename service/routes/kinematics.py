"""Stateless kinematics: ``/v1/kinematics/inverse`` and ``/v1/kinematics/forward``."""
from __future__ import annotations

from fastapi import APIRouter

from .. import operations
from ..schemas import ForwardRequest, ForwardResponse, InverseRequest, InverseResponse
from .deps import SettingsDep, error_responses

router = APIRouter(prefix="/v1/kinematics", tags=["kinematics"])


# Plain ``def`` routes run in the thread pool: the numerical work must not
# block the event loop.
@router.post("/inverse", operation_id="inverse_kinematics",
             summary="Inverse kinematics", response_model=InverseResponse,
             responses=error_responses(413, 422))
def inverse(request: InverseRequest, settings: SettingsDep) -> InverseResponse:
    """Inverse kinematics: the leg lengths, whether they are within limits, and det A, per pose."""
    return operations.inverse(request, max_poses=settings.max_poses)


@router.post("/forward", operation_id="forward_kinematics",
             summary="Forward kinematics", response_model=ForwardResponse,
             responses=error_responses(413, 422))
def forward(request: ForwardRequest, settings: SettingsDep) -> ForwardResponse:
    """Forward kinematics: every real assembly mode (up to 6) of each joint vector.

    An architecture-singular design with a continuum of solutions answers 422.
    """
    return operations.forward(request, max_poses=settings.max_poses)
