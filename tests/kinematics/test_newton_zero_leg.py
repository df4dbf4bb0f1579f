"""Newton's method from a pose with a leg of zero length (a platform point on its base point).

There the leg's row of A vanishes: the pose is singular, and the normalized
det A (det A over the product of the leg lengths) is 0 / 0.  Issue 13 found
the resulting ``RuntimeWarning: invalid value encountered in divide`` in the
server log; NaN conditioning also made such a column count as converged.
"""
import warnings

import numpy as np
import pytest

from kinematics import WENGER_CHABLAT, inverse_kinematics, newton_polish
from other_geometries import OFFSET_BASE, SECOND

GEOMETRIES = pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND, OFFSET_BASE], ids=["seed", "second", "third"])


def pose_on_base_point(geometry, leg, phi):
    """The pose whose platform point ``leg`` lies on base point ``leg``."""
    c, s = np.cos(phi), np.sin(phi)
    px, py = geometry.platform[leg]
    ax, ay = geometry.base[leg]
    return np.array([ax - (c * px - s * py), ay - (s * px + c * py), phi])


@GEOMETRIES
@pytest.mark.parametrize("leg", [0, 1, 2])
def test_zero_leg_start_warns_nothing_and_reports_its_true_residual(geometry, leg):
    rng = np.random.default_rng(13 + leg)
    phi = rng.uniform(-np.pi, np.pi, 4)
    starts = np.array([pose_on_base_point(geometry, leg, p) for p in phi])
    assert np.allclose(inverse_kinematics(geometry, starts)[:, leg], 0.0, atol=1e-12)
    targets = rng.uniform(geometry.rho_min, geometry.rho_max, (4, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        polished, residual = newton_polish(geometry, starts, targets)
    assert np.isfinite(polished).all() and np.isfinite(residual).all()
    # The reported residual is the leg-length error of the returned pose (IK is the oracle).
    truth = np.abs(inverse_kinematics(geometry, polished) - targets).max(axis=1)
    assert np.allclose(residual, truth, rtol=1e-9, atol=1e-12)


@GEOMETRIES
def test_regular_starts_still_converge(geometry):
    # FK of IK: from a perturbed pose, Newton's method returns to the pose whose legs it was given.
    rng = np.random.default_rng(7)
    lower, upper = geometry.position_box()
    poses = np.column_stack([rng.uniform(lower, upper, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    targets = inverse_kinematics(geometry, poses)
    starts = poses + rng.normal(scale=1e-3, size=poses.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        polished, residual = newton_polish(geometry, starts, targets)
    assert np.median(residual) < 1e-9
    assert np.allclose(inverse_kinematics(geometry, polished[residual < 1e-9]), targets[residual < 1e-9], atol=1e-8)
