"""Verification of a discretised path by FK continuation along its joint path.

Every joint vector must be within the limits.  FK continuation
(:func:`kinematics.track_assembly_mode`, each step of the joint path split
into sub-steps of at most one joint-space voxel, with a jump bound of four
sub-step lengths) must carry every path point to the next one, with
``det A`` keeping its sign.  For case 1 both sides of the crossing are
tracked that way, and the crossing itself is checked: the crossing pose is
singular, the poses either side are one step away with opposite det A
signs, and det A changes sign exactly once along the path.
"""
from __future__ import annotations

import math

import numpy as np

from kinematics import newton_polish, straight_joint_paths, track_assembly_mode

from .metric import metric
from .unchecked import det_signs, normalized_det

__all__ = ["track_segments", "verify", "SINGULAR"]

SINGULAR = 1e-6
"""Largest |normalized det A| of a crossing pose."""

_MAX_SUBSTEPS = 4
_ARRIVAL = 1e-7          # arrival tolerance of the verification, times L


def track_segments(geometry, points, joints, segments, voxel, period):
    """FK continuation over the given steps of a path, as one batch.

    Each step is split into sub-steps of at most one joint-space ``voxel``.
    Returns a boolean array: each step's track arrived at the next point,
    det A keeping its sign.  The track's end is polished by Newton's method
    at full precision before it is compared with the next point: the
    continuation accepts a pose once its leg-length error is below its
    tolerance, and near the singular surface such a pose can still be
    ``1e-6 L`` off the point on the same branch (a path at ``|det A| ~ 1e-3``
    of the second geometry was reported lost for that reason alone).
    """
    length = geometry.characteristic_length
    segments = np.asarray(segments, np.int64)
    if not len(segments):
        return np.ones(0, bool)
    j0, j1 = joints[segments], joints[segments + 1]
    largest = float(np.abs(j1 - j0).max())
    substeps = int(min(max(math.ceil(largest / voxel), 1), _MAX_SUBSTEPS))
    paths = straight_joint_paths(j0, j1, substeps + 1)
    step_len = float(metric(points[segments], points[segments + 1], length, period).max())
    max_jump = max(4.0 * step_len / substeps, 1e-3 * length)
    tracking = track_assembly_mode(geometry, points[segments], paths, max_jump=max_jump)
    arrived = tracking.ok.copy()
    if arrived.any():
        final, _ = newton_polish(geometry, tracking.final[arrived], j1[arrived])
        arrived[arrived] = metric(final, points[segments + 1][arrived], length, period) <= _ARRIVAL * length
    return arrived


def verify(graph, points, joints, sign, crossing=None):
    """Verification of a discretised path; returns (verified, why not)."""
    geometry, length = graph.geometry, graph.length
    if len(points) < 2:
        return False, "the path is empty"
    inside = geometry.within_limits(joints)
    if not inside.all():
        return False, f"joint vector {int(np.nonzero(~inside)[0][0])} is outside the limits"
    signs = det_signs(geometry, points)
    steps = np.arange(len(points) - 1)
    if crossing is None:
        if not np.all(signs == sign):
            return False, "det A changes sign along the path"
    else:
        c = crossing
        if not 0 < c < len(points) - 1:
            return False, "the crossing is not inside the path"
        steps = steps[(steps != c - 1) & (steps != c)]
        if not (np.all(signs[:c] == sign) and np.all(signs[c + 1:] == -sign)):
            return False, "det A does not change sign exactly once"
        if abs(float(normalized_det(geometry, points[c:c + 1])[0])) > SINGULAR:
            return False, "the crossing pose is not singular"
        around = metric(points[c - 1:c + 1], points[c:c + 2], length, graph.period)
        if np.any(around > metric(points[:-1], points[1:], length, graph.period).max() + 1e-12):
            return False, "the crossing is longer than a step"
    arrived = track_segments(geometry, points, joints, steps, graph.voxel, graph.period)
    if not arrived.all():
        first = int(steps[np.nonzero(~arrived)[0][0]])
        return False, f"FK continuation lost the path between points {first} and {first + 1}"
    return True, ""
