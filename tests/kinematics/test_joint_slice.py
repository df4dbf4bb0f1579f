"""Joint-space slices: singular curves, FK-count grid and cusps, against independent checks."""
import math

import numpy as np
import pytest
from test_forward import cramer_zeros, oracle, pose_distance

from kinematics import (MAX_SLICE_RESOLUTION, WENGER_CHABLAT, JointSlice, det_a, fk_polynomial,
                        forward_kinematics, inverse_kinematics, joint_slice, normalized_det_a,
                        track_assembly_mode)
from kinematics.joint_slice import (_PHI_SAMPLES, _chain_edges, _cramer_conditioning, _det_harmonics,
                                    _ordered_chains, _origins, _theta_roots)

G = WENGER_CHABLAT
RHO1 = 14.98
ORDERS = np.arange(-3, 4)


@pytest.fixture(scope="module")
def seed_slice():
    return joint_slice(G, 1, RHO1)


def slice_joints(rho_ab, value=RHO1):
    rho_ab = np.atleast_2d(rho_ab)
    return np.column_stack([np.full(len(rho_ab), value), rho_ab])


def polynomial_and_derivatives(joints, phi):
    """``E, E', E''`` at ``phi`` over the natural scale of E, shape (k, 3)."""
    coefficients, scale = fk_polynomial(G, joints)
    waves = coefficients * np.exp(1j * np.outer(np.atleast_1d(phi), ORDERS))
    return np.stack([((1j * ORDERS) ** d * waves).sum(axis=1).real for d in range(3)], axis=1) / scale[:, None]


def most_singular(joints):
    """The FK solution of one joint vector with the smallest |normalized det A|."""
    poses = forward_kinematics(G, joints).solutions(0)
    return poses[np.argmin(np.abs(normalized_det_a(G, poses)))]


def wedge_direction(cusp, distance, samples=3600):
    """Unit vector from a cusp into its wedge, found by brute force.

    On a ring of radius ``distance`` around the cusp, the points inside the
    wedge are those where FK finds three solutions near the cusp pose; the
    direction is the circular mean of their angles.
    """
    pose = most_singular(slice_joints(cusp))
    angles = np.linspace(-np.pi, np.pi, samples, endpoint=False)
    ring = cusp + distance * np.column_stack([np.cos(angles), np.sin(angles)])
    fk = forward_kinematics(G, slice_joints(ring))
    near = pose_distance(pose, fk.poses.reshape(-1, 3)).reshape(samples, -1) < 30 * math.sqrt(distance)
    inside = (near & fk.valid).sum(axis=1) == 3
    assert inside.any()
    mean = np.exp(1j * angles[inside]).mean()
    return np.array([mean.real, mean.imag]) / abs(mean)


def test_result_layout(seed_slice):
    assert isinstance(seed_slice, JointSlice)
    assert (seed_slice.leg, seed_slice.value, seed_slice.axes) == (1, RHO1, (2, 3))
    n = len(seed_slice.a)
    assert seed_slice.solutions.shape == (n, n) and seed_slice.b.shape == (n,)
    assert seed_slice.a[0] == G.rho_min[1] and seed_slice.a[-1] == G.rho_max[1]
    assert seed_slice.solutions.dtype.kind == "i"
    assert all(c.ndim == 2 and c.shape[1] == 2 and len(c) >= 2 for c in seed_slice.singular_curves)
    assert seed_slice.cusps.shape[1] == 2
    inside = np.concatenate(seed_slice.singular_curves + [seed_slice.cusps])
    assert np.all((inside >= 10) & (inside <= 32))
    with pytest.raises(ValueError):
        seed_slice.solutions[0, 0] = 7


def test_other_legs_and_axes():
    section = joint_slice(G, 2, 20.0, resolution=11)
    assert section.axes == (1, 3) and section.solutions.shape == (11, 11)
    # The grid point (a[i], b[j]) is the joint vector [a[i], 20, b[j]].
    expected = forward_kinematics(G, [[section.a[3], 20.0, section.b[7]]]).count[0]
    assert section.solutions[3, 7] == expected


def test_seed_slice_has_four_cusps(seed_slice):
    # The slice rho1 = 14.98 of the seed example: a curvilinear quadrilateral
    # of 4-solution points with a cusp at each of its four tips.
    assert len(seed_slice.cusps) == 4


def test_cusps_are_triple_roots(seed_slice):
    for cusp in seed_slice.cusps:
        joints = slice_joints(cusp)
        # Independently of the Newton iteration: the generic polynomial root
        # finder puts three roots of z^3 E(z) together on the unit circle.
        coefficients, _ = fk_polynomial(G, joints)
        roots = np.roots(coefficients[0, ::-1])
        roots = roots[np.abs(np.abs(roots) - 1) < 1e-3]
        angles = np.angle(roots)
        spread = np.abs(np.angle(np.exp(1j * (angles[:, None] - angles[None]))))
        cluster = np.sort(spread, axis=1)[:, 2]  # distance to the second-nearest other root
        assert cluster.min() < 1e-4
        # A perturbed triple root splits by eps^(1/3), but the mean of the
        # three stays within rounding of the true root.
        members = np.argsort(spread[np.argmin(cluster)])[:3]
        centre = np.angle(np.exp(1j * angles[members]).mean())
        assert np.abs(polynomial_and_derivatives(joints, centre)).max() < 1e-8
        # The pose there is singular; nearby inside the wedge FK finds three
        # solutions close together, and one just outside.
        pose = most_singular(joints)
        assert abs(normalized_det_a(G, [pose])[0]) < 1e-6
        direction = wedge_direction(cusp, 1e-3)
        for side, expected in ((1, 3), (-1, 1)):
            joints = slice_joints(cusp + side * 1e-3 * direction)
            near = pose_distance(pose, forward_kinematics(G, joints).solutions(0))[0]
            assert np.sum(near < 1.0) == expected


def test_det_a_on_the_leg_circle_is_a_low_degree_trigonometric_polynomial():
    # The 8 x 8 Fourier coefficients reproduce det A everywhere: its degree
    # really is at most 3 in phi and 2 in theta.
    rng = np.random.default_rng(60)
    for leg, value in ((1, RHO1), (2, 27.0), (3, 10.0)):
        harmonics = _det_harmonics(G, leg, value)
        phi, theta = rng.uniform(-np.pi, np.pi, (2, 200))
        waves = np.exp(1j * (np.outer(phi, np.arange(-3, 4))[:, :, None]
                             + np.outer(theta, np.arange(-2, 3))[:, None, :]))
        series = (harmonics * waves).sum(axis=(1, 2))
        direct = det_a(G, np.column_stack([_origins(G, leg, value, phi, theta), phi]))
        np.testing.assert_allclose(series.real, direct, rtol=0, atol=1e-10 * np.abs(direct).max())
        assert np.abs(series.imag).max() < 1e-10 * np.abs(direct).max()
        # The platform point of the leg is on its circle.
        poses = np.column_stack([_origins(G, leg, value, phi, theta), phi])
        np.testing.assert_allclose(inverse_kinematics(G, poses)[:, leg - 1], value)


@pytest.mark.parametrize("leg, value", [(1, RHO1), (2, 20.0), (3, 12.0)])
def test_chains_visit_every_root_once_in_steps_of_one_orientation(leg, value):
    harmonics = _det_harmonics(G, leg, value)
    phi = -np.pi + 2 * np.pi * np.arange(_PHI_SAMPLES) / _PHI_SAMPLES
    rows, theta = _theta_roots(harmonics, phi)
    # Every root is a root: det A vanishes there (checked directly, not by the series).
    poses = np.column_stack([_origins(G, leg, value, phi[rows], theta), phi[rows]])
    assert np.abs(normalized_det_a(G, poses)).max() < 1e-9
    chains = _ordered_chains(_chain_edges(rows, theta, _PHI_SAMPLES), len(rows))
    # The singular curves of the torus are closed: each chain comes back to its start.
    assert all(len(c) > 2 and c[0] == c[-1] for c in chains)
    visited = np.concatenate([c[:-1] for c in chains])
    assert np.array_equal(np.sort(visited), np.arange(len(rows)))
    for c in chains:
        steps = np.abs((rows[c[1:]] - rows[c[:-1]] + _PHI_SAMPLES // 2) % _PHI_SAMPLES - _PHI_SAMPLES // 2)
        assert steps.max() <= 1


def test_every_count_change_on_the_grid_is_near_a_curve(seed_slice):
    points = np.concatenate(seed_slice.singular_curves)
    gap = max(np.linalg.norm(np.diff(c, axis=0), axis=1).max() for c in seed_slice.singular_curves)
    spacing = seed_slice.a[1] - seed_slice.a[0]
    grid = np.stack(np.meshgrid(seed_slice.a, seed_slice.b, indexing="ij"), axis=-1)
    counts = seed_slice.solutions
    midpoints = np.concatenate([
        (0.5 * (grid[1:] + grid[:-1]))[counts[1:] != counts[:-1]],
        (0.5 * (grid[:, 1:] + grid[:, :-1]))[counts[:, 1:] != counts[:, :-1]]])
    assert len(midpoints) > 100
    distance = np.linalg.norm(midpoints[:, None] - points[None], axis=-1).min(axis=1)
    assert distance.max() <= spacing + gap


def test_singular_curve_points_are_double_roots(seed_slice):
    rng = np.random.default_rng(61)
    points = np.concatenate(seed_slice.singular_curves)
    for point in points[rng.choice(len(points), 40, replace=False)]:
        joints = slice_joints(point)
        pose = most_singular(joints)
        assert abs(normalized_det_a(G, [pose])[0]) < 1e-6
        values = polynomial_and_derivatives(joints, pose[2])[0]
        assert abs(values[0]) < 1e-9 and abs(values[1]) < 1e-6


def test_fk_count_changes_by_two_across_a_curve(seed_slice):
    rng = np.random.default_rng(62)
    delta = 1e-3
    checked = 0
    for curve in seed_slice.singular_curves:
        for index in rng.choice(np.arange(1, len(curve) - 1), min(10, len(curve) - 2), replace=False):
            tangent = curve[index + 1] - curve[index - 1]
            normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
            others = np.concatenate([np.delete(c, np.s_[max(index - 5, 0):index + 6], axis=0)
                                     if c is curve else c for c in seed_slice.singular_curves])
            # Away from cusps, crossings and the box edges only one branch is crossed.
            if (np.linalg.norm(others - curve[index], axis=1).min() < 20 * delta
                    or np.linalg.norm(seed_slice.cusps - curve[index], axis=1).min() < 0.2
                    or np.any(np.abs(curve[index] - [[10], [32]]) < 2 * delta)):
                continue
            counts = forward_kinematics(G, slice_joints(curve[index] + [[delta], [-delta]] * normal)).count
            assert abs(int(counts[0]) - int(counts[1])) == 2
            checked += 1
    assert checked >= 20


def test_grid_counts_match_the_scan_oracle(seed_slice):
    compared = 0
    # Every fifth grid value of the default grid: 21 x 21 joint vectors.
    for i in range(0, len(seed_slice.a), 5):
        for j in range(0, len(seed_slice.b), 5):
            poses, resolved = oracle(G, [RHO1, seed_slice.a[i], seed_slice.b[j]])
            if resolved:
                assert seed_slice.solutions[i, j] == len(poses)
                compared += 1
    assert compared >= 400


def loop(centre, radius, start_angle, steps=2001, turns=1.0):
    angles = start_angle + turns * np.linspace(0.0, 2 * np.pi, steps)
    return slice_joints(centre + radius * np.column_stack([np.cos(angles), np.sin(angles)]))


def near_cusp_solutions(cusp, joints):
    """The three FK solutions of ``joints`` closest to the cusp pose, with their det A signs."""
    pose = most_singular(slice_joints(cusp))
    poses = forward_kinematics(G, joints[None]).solutions(0)
    near = poses[np.argsort(pose_distance(pose, poses)[0])[:3]]
    return near, np.sign(normalized_det_a(G, near))


def test_loop_around_a_cusp_changes_assembly_mode_without_singularity(seed_slice):
    radius = 0.02
    for cusp in seed_slice.cusps:
        direction = wedge_direction(cusp, radius)
        start_angle = math.atan2(direction[1], direction[0])
        start = cusp + radius * direction  # inside the wedge: three solutions nearby
        near, signs = near_cusp_solutions(cusp, slice_joints(start)[0])
        # The two outer solutions share an aspect; the middle one has the other sign.
        assert sorted(signs) in ([-1, 1, 1], [-1, -1, 1])
        outer = near[signs == np.sign(signs.sum())]
        for turns in (1.0, -1.0):
            path = loop(cusp, radius, start_angle, turns=turns)
            np.testing.assert_allclose(path[-1], path[0], atol=1e-12)
            tracking = track_assembly_mode(G, outer, np.stack([path, path]))
            # Going one way round, exactly one of the two survives; the other
            # meets the singularity.  The survivor arrives on the other one.
            assert tracking.ok.sum() == 1
            survivor = np.nonzero(tracking.ok)[0][0]
            final = tracking.final[survivor]
            assert pose_distance(final, outer[1 - survivor])[0, 0] < 1e-6
            assert pose_distance(final, outer[survivor])[0, 0] > 1e-2
            dets = normalized_det_a(G, tracking.poses[survivor])
            assert np.all(np.sign(dets) == tracking.det_sign[survivor])


def test_loop_that_does_not_enclose_a_cusp_returns_to_the_same_pose(seed_slice):
    radius = 0.02
    for cusp in seed_slice.cusps:
        direction = wedge_direction(cusp, radius)
        # A circle across the wedge, beyond the cusp: it crosses both
        # branches but encloses no cusp.
        centre = cusp + 3 * radius * direction
        path = loop(centre, radius, math.atan2(-direction[1], -direction[0]))
        starts = forward_kinematics(G, path[:1]).solutions(0)
        tracking = track_assembly_mode(G, starts, np.repeat(path[None], len(starts), axis=0))
        assert 0 < tracking.ok.sum() < len(starts)
        for k in np.nonzero(tracking.ok)[0]:
            assert pose_distance(tracking.final[k], starts[k])[0, 0] < 1e-6


def test_spurious_roots_at_the_cramer_angles_are_recognised():
    zeros = cramer_zeros(G)
    assert len(zeros) >= 2
    assert np.all(_cramer_conditioning(G, np.array(zeros)) < 1e-12)
    assert np.all(_cramer_conditioning(G, np.array(zeros) + 0.05) > 1e-3)


@pytest.mark.parametrize("leg, value, resolution, message", [
    (0, 20.0, 11, "leg"),
    (4, 20.0, 11, "leg"),
    (True, 20.0, 11, "leg"),
    (1, float("nan"), 11, "finite"),
    (1, "x", 11, "number"),
    (1, 9.0, 11, "within the limits"),
    (2, 32.5, 11, "within the limits"),
    (1, 20.0, 1, "resolution"),
    (1, 20.0, MAX_SLICE_RESOLUTION + 1, "resolution"),
    (1, 20.0, 10.5, "resolution"),
])
def test_bad_input_raises_value_error(leg, value, resolution, message):
    with pytest.raises(ValueError, match=message):
        joint_slice(G, leg, value, resolution=resolution)
