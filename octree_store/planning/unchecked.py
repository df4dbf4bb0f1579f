"""The kinematics of the planner's own arrays, without the public functions' argument checks.

A plan asks the kinematics of its path points some hundred times (IK, the
normalised det A, the joint limits), most calls on a few points, where the
validation layers of :func:`kinematics.inverse_kinematics` and
:func:`kinematics.normalized_det_a` cost
about 2 us of a small call's 4 to 5 us (measured on the seed: det A of one
pose 4.6 us through the public function, 2.6 us through the geometry's
method; of 300 poses 13.6 against 11.3 us).  The planner's arrays are finite float
arrays of shape (n, 3) that it built itself, so these call the geometry's
methods directly, with the arguments the public functions would pass: the
same floats (tests/octree_store/test_planning_unchecked.py holds them to the
public functions).
"""
from __future__ import annotations

import numpy as np

__all__ = ["joints_of", "normalized_det", "det_signs"]


def joints_of(geometry, points):
    """IK of poses (n, 3) in the geometry's working mode, shape (n, 3): ``kinematics.inverse_kinematics``."""
    return geometry.inverse_kinematics(np.ascontiguousarray(points, dtype=float))


def normalized_det(geometry, points):
    """Normalised det A of poses (n, 3), shape (n,): ``kinematics.normalized_det_a``."""
    return geometry.det_values(np.ascontiguousarray(points, dtype=float))[1]


def det_signs(geometry, points):
    """The sign of det A at poses (n, 3), float (n,) of -1, 0, 1: ``np.sign(normalized_det_a(...))``."""
    return np.sign(normalized_det(geometry, points))
