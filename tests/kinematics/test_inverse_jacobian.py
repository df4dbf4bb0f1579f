"""Inverse kinematics, the velocity model and parallel singularities."""
import math

import numpy as np
import pytest

from kinematics import (WENGER_CHABLAT, Geometry, as_joints, as_poses, concurrency_point,
                        det_a, inverse_kinematics, is_singular, jacobian_matrices,
                        normalized_det_a, platform_points, sample_poses, within_limits)

G = WENGER_CHABLAT


def random_poses(rng, n):
    return np.column_stack([rng.uniform(-25, 25, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def ik_by_hand(geometry, pose):
    """Leg lengths of one pose with plain math."""
    x, y, phi = pose
    c, s = math.cos(phi), math.sin(phi)
    out = []
    for (ax, ay), (px, py) in zip(geometry.base, geometry.platform):
        bx, by = x + c * px - s * py, y + s * px + c * py
        out.append(math.hypot(bx - ax, by - ay))
    return out


def det3(m):
    """3x3 determinant by the rule of Sarrus."""
    return (m[0][0] * m[1][1] * m[2][2] + m[0][1] * m[1][2] * m[2][0] + m[0][2] * m[1][0] * m[2][1]
            - m[0][2] * m[1][1] * m[2][0] - m[0][0] * m[1][2] * m[2][1] - m[0][1] * m[1][0] * m[2][2])


def singular_pose(rng):
    """A pose with det A = 0, by bisection on det A along a random line."""
    while True:
        start = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-np.pi, np.pi)])
        direction = rng.normal(size=3)
        ts = np.linspace(-4, 4, 81)
        values = det_a(G, start + ts[:, None] * direction)
        change = np.nonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0]
        if len(change):
            lo, hi = ts[change[0]], ts[change[0] + 1]
            f_lo = det_a(G, [start + lo * direction])[0]
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                f_mid = det_a(G, [start + mid * direction])[0]
                if np.sign(f_mid) == np.sign(f_lo):
                    lo, f_lo = mid, f_mid
                else:
                    hi = mid
                if hi - lo < 1e-15:
                    break
            return start + 0.5 * (lo + hi) * direction


# -- inverse kinematics -------------------------------------------------------

def test_inverse_kinematics_matches_plain_math():
    rng = np.random.default_rng(10)
    poses = random_poses(rng, 200)
    joints = inverse_kinematics(G, poses)
    assert joints.shape == (200, 3)
    expected = np.array([ik_by_hand(G, pose) for pose in poses])
    np.testing.assert_allclose(joints, expected, rtol=1e-13, atol=1e-12)


def test_platform_points_keep_the_platform_shape():
    rng = np.random.default_rng(11)
    poses = random_poses(rng, 100)
    points = platform_points(G, poses)
    assert points.shape == (100, 3, 2)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        expected = np.linalg.norm(G.platform[i] - G.platform[j])
        np.testing.assert_allclose(np.linalg.norm(points[:, i] - points[:, j], axis=1), expected)
    # The origin of the platform frame is B1 (p1 = 0) in the seed frame.
    np.testing.assert_allclose(points[:, 0], poses[:, :2], atol=1e-12)


def test_single_pose_is_accepted_as_a_row():
    assert inverse_kinematics(G, [1.0, 2.0, 0.3]).shape == (1, 3)


def test_within_limits():
    joints = np.array([[10, 20, 32], [9.99, 20, 20], [20, 32.01, 20], [10, 10, 10]])
    np.testing.assert_array_equal(within_limits(G, joints), [True, False, False, True])
    np.testing.assert_array_equal(within_limits(G, joints, tol=0.02), [True] * 4)


@pytest.mark.parametrize("bad, message", [
    ([[0.0, float("nan"), 0.0]], "finite"),
    ([[0.0, float("inf"), 0.0]], "finite"),
    ([[0.0, 1.0]], "shape"),
    ([[[0.0, 1.0, 2.0]]], "shape"),
    ("pose", "numeric"),
    ([[0, "a", 1]], "numeric"),
    ([[0, 1, 2], [3, 4]], "numeric|shape"),
])
def test_bad_poses_raise_value_error(bad, message):
    for function in (as_poses, lambda p: inverse_kinematics(G, p), lambda p: det_a(G, p),
                     lambda p: jacobian_matrices(G, p), lambda p: platform_points(G, p)):
        with pytest.raises(ValueError, match=message):
            function(bad)


@pytest.mark.parametrize("bad, message", [
    ([[10.0, float("nan"), 10.0]], "finite"),
    ([[10.0, -float("inf"), 10.0]], "finite"),
    ([[10.0, 10.0]], "shape"),
    ([[10.0, -1.0, 10.0]], "positive"),
    ([[10.0, 0.0, 10.0]], "positive"),
    ({"rho": 1}, "numeric"),
])
def test_bad_joints_raise_value_error(bad, message):
    with pytest.raises(ValueError, match=message):
        as_joints(bad)


# -- the velocity model -----------------------------------------------------------

def test_det_a_equals_the_determinant_of_a():
    """Reference-free det[B_i - A_i, A_i x B_i] against det of A = [d_i, r_i x d_i]."""
    rng = np.random.default_rng(12)
    poses = random_poses(rng, 300)
    a, b = jacobian_matrices(G, poses)
    by_sarrus = np.array([det3(m) for m in a])
    np.testing.assert_allclose(det_a(G, poses), by_sarrus, rtol=1e-9,
                               atol=1e-9 * np.abs(by_sarrus).max())
    np.testing.assert_allclose(b, -inverse_kinematics(G, poses)[:, :, None] * np.eye(3))


def test_velocity_model_against_finite_differences():
    """A t + B rho_dot = 0 with rho_dot from central differences of IK."""
    rng = np.random.default_rng(13)
    poses = random_poses(rng, 100)
    twists = rng.normal(size=(100, 3))
    eps = 1e-6
    rho_dot = (inverse_kinematics(G, poses + eps * twists)
               - inverse_kinematics(G, poses - eps * twists)) / (2 * eps)
    a, b = jacobian_matrices(G, poses)
    lhs = np.einsum("nij,nj->ni", a, twists) + np.einsum("nij,nj->ni", b, rho_dot)
    scale = np.abs(np.einsum("nij,nj->ni", a, twists)).max(axis=1, keepdims=True)
    assert np.all(np.abs(lhs) <= 1e-6 * scale)


def test_normalized_det_a_is_dimensionless_and_bounded():
    rng = np.random.default_rng(14)
    poses = random_poses(rng, 2000)
    value = normalized_det_a(G, poses)
    np.testing.assert_allclose(value * np.prod(inverse_kinematics(G, poses), axis=1)
                               * G.characteristic_length, det_a(G, poses), rtol=1e-12)
    assert np.all(np.abs(value) < 10)
    # Scaling every length by 3 scales det A by 3^4 (rows [d, d, A x d]) but
    # not the normalized value.
    big = Geometry(G.base * 3, G.platform * 3, G.rho_min * 3, G.rho_max * 3)
    scaled = poses * [3, 3, 1]
    np.testing.assert_allclose(det_a(big, scaled), 81 * det_a(G, poses), rtol=1e-9)
    np.testing.assert_allclose(normalized_det_a(big, scaled), value, rtol=1e-9, atol=1e-12)


# -- singular poses -------------------------------------------------------------------

def test_concurrency_point_at_a_singular_pose():
    rng = np.random.default_rng(15)
    for _ in range(5):
        pose = singular_pose(rng)
        assert is_singular(G, [pose], rtol=1e-9)[0]
        point, residual = concurrency_point(G, [pose])
        assert residual[0] < 1e-6
        # Independently: the distance from the point to each leg line.
        bx = pose[0] + np.cos(pose[2]) * G.platform[:, 0] - np.sin(pose[2]) * G.platform[:, 1]
        by = pose[1] + np.sin(pose[2]) * G.platform[:, 0] + np.cos(pose[2]) * G.platform[:, 1]
        for (ax, ay), x, y in zip(G.base, bx, by):
            dx, dy = x - ax, y - ay
            distance = abs(dx * (point[0, 1] - ay) - dy * (point[0, 0] - ax)) / math.hypot(dx, dy)
            assert distance < 1e-6 * max(1.0, abs(point).max())


def test_regular_poses_are_not_singular():
    rng = np.random.default_rng(16)
    poses = random_poses(rng, 500)
    value = normalized_det_a(G, poses)
    np.testing.assert_array_equal(is_singular(G, poses), np.abs(value) <= 1e-9)
    assert not is_singular(G, poses[np.abs(value) > 1e-3]).any()
    # The legs of a regular pose do not meet in one point.
    _, residual = concurrency_point(G, poses[np.abs(value) > 1e-2])
    assert np.all(residual > 1e-6)


def test_parallel_legs_are_singular_with_no_finite_meeting_point():
    """A translation that makes all three legs parallel (platform = base shifted)."""
    base = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    geometry = Geometry(base, base - base[0], 1.0, 20.0)
    pose = np.array([[5.0, 7.0, 0.0]])
    assert is_singular(geometry, pose)[0]
    point, _ = concurrency_point(geometry, pose)
    assert np.isnan(point).all()


def test_sample_poses_lie_in_the_workspace():
    poses = sample_poses(WENGER_CHABLAT, 500, np.random.default_rng(11))
    assert poses.shape == (500, 3)
    assert within_limits(WENGER_CHABLAT, inverse_kinematics(WENGER_CHABLAT, poses)).all()
    assert np.all((poses[:, 2] >= -np.pi) & (poses[:, 2] < np.pi))
    # Uniform in phi over a dextrous workspace: every quarter turn is represented.
    assert len(np.unique(np.floor((poses[:, 2] + np.pi) / (np.pi / 2)))) == 4
