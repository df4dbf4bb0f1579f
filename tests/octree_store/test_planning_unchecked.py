"""The planner's unchecked kinematics calls give the public functions' floats, on every family.

:mod:`octree_store.planning.unchecked` skips the public functions' argument
checks; the answers must be the same bits (the planner's outputs are compared
bit for bit between versions by benchmarks/compare_plans.py).  The poses:
random ones of each geometry's workspace box (some out of a working mode's
reach, NaN joints), with views and non-contiguous arrays among them.
"""
from __future__ import annotations

import numpy as np
import pytest

from kinematics import WENGER_CHABLAT, inverse_kinematics, normalized_det_a, within_limits
from other_geometries import PRR_EXAMPLE, RRR_EXAMPLE, RRR_LIMITED, SECOND
from octree_store.planning.unchecked import det_signs, joints_of, normalized_det

GEOMETRIES = {"seed": WENGER_CHABLAT, "second": SECOND, "prr": PRR_EXAMPLE, "rrr": RRR_EXAMPLE,
              "rrr_limited": RRR_LIMITED}


def _poses(geometry, rng, count=400):
    lower, upper = geometry.workspace_box()
    return rng.uniform(lower, upper, (count, 3))


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_unchecked_calls_are_the_public_functions_bit_for_bit(name):
    geometry = GEOMETRIES[name]
    rng = np.random.default_rng(sorted(GEOMETRIES).index(name))
    poses = _poses(geometry, rng)
    # A strided view (every other row, reversed) as well as the array itself.
    for points in (poses, poses[::-2], np.asfortranarray(poses)):
        np.testing.assert_array_equal(joints_of(geometry, points), inverse_kinematics(geometry, points))
        np.testing.assert_array_equal(normalized_det(geometry, points), normalized_det_a(geometry, points))
        np.testing.assert_array_equal(det_signs(geometry, points), np.sign(normalized_det_a(geometry, points)))
    assert len(joints_of(geometry, poses[:0])) == 0 and len(normalized_det(geometry, poses[:0])) == 0


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_within_limits_reads_the_box_once_and_answers_as_the_box_read_afresh(name):
    """The planner calls ``within_limits`` directly: its cached box and axes give the box's own answer."""
    geometry = GEOMETRIES[name]
    rng = np.random.default_rng(10 + sorted(GEOMETRIES).index(name))
    lower, upper = geometry.joint_box()
    span = upper - lower
    # Joint vectors around the box, some exactly on its faces, some NaN (a leg out of reach).
    joints = rng.uniform(lower - 0.2 * span, upper + 0.2 * span, (500, 3))
    joints[:50] = np.where(rng.random((50, 3)) < 0.5, lower, upper)
    joints[50:60, rng.integers(0, 3)] = np.nan
    joints = np.vstack([joints, inverse_kinematics(geometry, _poses(geometry, rng, 200))])
    periodic = np.array(geometry.joint_periodic)
    for tol in (0.0, 0.05 * span.min()):
        # The reference: the box read afresh, each axis on its own.
        expected = np.ones(len(joints), bool)
        for axis in range(3):
            q = joints[:, axis]
            expected &= np.isfinite(q) if periodic[axis] else (q >= lower[axis] - tol) & (q <= upper[axis] + tol)
        assert 0 < expected.sum() < len(expected)
        np.testing.assert_array_equal(within_limits(geometry, joints, tol), expected)
    cached = geometry._limit_arrays
    assert cached is geometry._limit_arrays and not any(array.flags.writeable for array in cached[:3])
