"""The 3-PRR and the 3-RRR: geometry, working modes, IK, FK against a second solver, A and B, cell bounds, slices."""
import hashlib
import json
import math

import numpy as np
import pytest

import independent_families as independent
from kinematics import (PRR, RRR, WENGER_CHABLAT, GeometryError, Manipulator, Geometry, det_a, forward_kinematics,
                        inverse_kinematics, jacobian_matrices, joint_slice, normalized_det_a, platform_points,
                        sample_poses, solution_counts, track_assembly_mode, track_joint_path, within_limits, wrap_angle)
from kinematics import _elbow_kernels
from other_geometries import (NEW_FAMILIES, PRR_EXAMPLE, PRR_EXAMPLE_SPEC, PRR_PARALLEL, PRR_SKEW, RRR_EXAMPLE,
                              RRR_EXAMPLE_SPEC, RRR_LIMITED, RRR_WIDE, SECOND_SPEC)

FAMILY_GEOMETRIES = pytest.mark.parametrize("geometry", list(NEW_FAMILIES.values()), ids=list(NEW_FAMILIES))
CORNERS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=float) * 2 - 1


def angle_gap(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b)))


def joint_gap(geometry, a, b):
    """|a - b| per joint, crank angles compared modulo a turn."""
    gap = np.abs(np.asarray(a, float) - np.asarray(b, float))
    if geometry.family == "3-RRR":
        gap = angle_gap(a, b)
    return gap


def pose_gap(geometry, a, b):
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., 2] = wrap_angle(d[..., 2]) * geometry.characteristic_length
    return np.linalg.norm(d, axis=-1)


# -- geometry ------------------------------------------------------------------------

def test_the_issues_examples_read_as_their_families():
    prr, rrr = Manipulator.from_dict(PRR_EXAMPLE_SPEC), Manipulator.from_dict(RRR_EXAMPLE_SPEC)
    assert isinstance(prr, PRR) and isinstance(rrr, RRR)
    np.testing.assert_array_equal(prr.distal, [9, 9, 9])
    np.testing.assert_allclose(prr.rail_angles, [0, 2.094, 4.189])
    np.testing.assert_array_equal(rrr.proximal, [9, 9, 9])
    assert rrr.joint_periodic == (True, True, True) and prr.joint_periodic == (False, False, False)
    assert len(prr.working_modes) == len(rrr.working_modes) == 8
    assert len({tuple(m) for m in prr.working_modes.tolist()}) == 8
    for geometry in (prr, rrr):
        assert Manipulator.from_dict(geometry.to_dict()) == geometry


def test_a_geometry_without_family_is_the_3rpr_with_the_fingerprint_from_before():
    geometry = Manipulator.from_dict(SECOND_SPEC)
    assert isinstance(geometry, Geometry) and geometry.family == "3-RPR"
    # The fingerprint's formula before the families: the sorted JSON of the four fields rounded to 12 digits.
    fields = {"base": geometry.base, "platform": geometry.platform, "rho_min": geometry.rho_min,
              "rho_max": geometry.rho_max}
    canonical = json.dumps({k: np.round(np.asarray(v), 12).tolist() for k, v in fields.items()}, sort_keys=True)
    assert geometry.fingerprint() == hashlib.sha256(canonical.encode()).hexdigest()
    assert Manipulator.from_dict({**SECOND_SPEC, "family": "3-RPR"}) == geometry
    assert "family" not in geometry.to_dict()


def test_the_working_mode_is_part_of_the_identity():
    other = PRR_EXAMPLE.with_working_mode([1, -1, 1])
    assert other != PRR_EXAMPLE and other.fingerprint() != PRR_EXAMPLE.fingerprint()
    assert other.working_mode == (1, -1, 1) and other.with_working_mode((1, 1, 1)) == PRR_EXAMPLE
    assert Manipulator.from_dict({k: v for k, v in RRR_EXAMPLE_SPEC.items() if k != "working_mode"}) == RRR_EXAMPLE
    with pytest.raises(GeometryError) as raised:
        WENGER_CHABLAT.with_working_mode([1, -1, 1])
    assert raised.value.field == "working_mode"


def test_numbers_or_three():
    per_leg = Manipulator.from_dict({**PRR_EXAMPLE_SPEC, "distal": [9, 8, 7], "s_min": [0, 1, 2],
                                     "rail_angles": 0.5})
    np.testing.assert_array_equal(per_leg.distal, [9, 8, 7])
    np.testing.assert_array_equal(per_leg.s_min, [0, 1, 2])
    np.testing.assert_array_equal(per_leg.rail_angles, [0.5] * 3)
    limited = Manipulator.from_dict({**RRR_EXAMPLE_SPEC, "theta_min": -1, "theta_max": [1, 2, 3]})
    assert limited.joint_periodic == (False, False, False)
    np.testing.assert_array_equal(limited.joint_box()[1], [1, 2, 3])


@pytest.mark.parametrize("spec, changes, field", [
    (PRR_EXAMPLE_SPEC, {"platform_sides": None, "platform": [[0, 0], [1, 0], [2, 0]]}, "platform"),
    (PRR_EXAMPLE_SPEC, {"platform_sides": [1, 2, 3]}, "platform_sides"),
    (PRR_EXAMPLE_SPEC, {"s_min": 20}, "s_min"),
    (PRR_EXAMPLE_SPEC, {"s_min": [0, 25, 0]}, "s_min"),
    (PRR_EXAMPLE_SPEC, {"distal": 0}, "distal"),
    (PRR_EXAMPLE_SPEC, {"distal": [9, -1, 9]}, "distal"),
    (PRR_EXAMPLE_SPEC, {"distal": None}, "distal"),
    (PRR_EXAMPLE_SPEC, {"rail_angles": float("nan")}, "rail_angles"),
    (PRR_EXAMPLE_SPEC, {"rail_angles": [0, 1]}, "rail_angles"),
    (PRR_EXAMPLE_SPEC, {"s_max": float("inf")}, "s_max"),
    (PRR_EXAMPLE_SPEC, {"base": [[0, 0], [1, float("nan")], [0, 1]]}, "base"),
    (PRR_EXAMPLE_SPEC, {"working_mode": [1, 0, 1]}, "working_mode"),
    (PRR_EXAMPLE_SPEC, {"working_mode": [1, 1]}, "working_mode"),
    (PRR_EXAMPLE_SPEC, {"working_mode": [True, True, True]}, "working_mode"),
    (PRR_EXAMPLE_SPEC, {"working_mode": "up"}, "working_mode"),
    (PRR_EXAMPLE_SPEC, {"proximal": 3}, None),
    (PRR_EXAMPLE_SPEC, {"family": "3-RPRR"}, "family"),
    (RRR_EXAMPLE_SPEC, {"proximal": -2}, "proximal"),
    (RRR_EXAMPLE_SPEC, {"proximal": None}, "proximal"),
    (RRR_EXAMPLE_SPEC, {"distal": [8, 8, float("nan")]}, "distal"),
    (RRR_EXAMPLE_SPEC, {"theta_min": -1}, "theta_max"),
    (RRR_EXAMPLE_SPEC, {"theta_max": 1}, "theta_min"),
    (RRR_EXAMPLE_SPEC, {"theta_min": 1, "theta_max": 1}, "theta_min"),
    (RRR_EXAMPLE_SPEC, {"theta_min": -4, "theta_max": 3}, "theta_max"),
    (RRR_EXAMPLE_SPEC, {"working_mode": [1, 1, -2]}, "working_mode"),
    (RRR_EXAMPLE_SPEC, {"s_min": 0}, None),
    ({**SECOND_SPEC}, {"working_mode": [1, -1, 1]}, "working_mode"),
])
def test_a_bad_geometry_is_a_geometry_error_naming_its_field(spec, changes, field):
    data = {k: v for k, v in {**spec, **changes}.items() if v is not None}
    with pytest.raises(GeometryError) as raised:
        Manipulator.from_dict(data)
    assert raised.value.field == field


def test_a_family_class_refuses_another_familys_json():
    with pytest.raises(GeometryError) as raised:
        PRR.from_dict(RRR_EXAMPLE_SPEC)
    assert raised.value.field == "family"
    with pytest.raises(GeometryError):
        Geometry.from_dict(PRR_EXAMPLE_SPEC)


# -- inverse kinematics and the working modes -----------------------------------------

@FAMILY_GEOMETRIES
def test_each_working_mode_has_the_issues_sign(geometry):
    rng = np.random.default_rng(1)
    lower, upper = geometry.workspace_box()
    poses = rng.uniform(lower, upper, (4000, 3))
    reachable = 0
    for mode in geometry.working_modes:
        joints = inverse_kinematics(geometry, poses, working_mode=mode)
        ok = np.isfinite(joints).all(axis=1)
        reachable += ok.sum()
        signs = independent.working_modes(geometry, joints[ok], poses[ok])
        assert (signs == mode).all()
        # The legs in reach are in reach in every mode: the two solutions exist together.
        assert (np.isfinite(joints) == np.isfinite(inverse_kinematics(geometry, poses))).all()
    assert reachable > 1000


@FAMILY_GEOMETRIES
def test_fk_of_ik_finds_the_pose_in_its_working_mode_and_ik_of_fk_gives_the_joints(geometry):
    rng = np.random.default_rng(2)
    poses = sample_poses(geometry, 1500, rng)
    joints = inverse_kinematics(geometry, poses)
    assert within_limits(geometry, joints).all()
    fk = forward_kinematics(geometry, joints)
    assert (np.nanmin(pose_gap(geometry, fk.poses, poses[:, None]), axis=1) < 1e-7).all()
    assert (fk.working_mode[fk.valid] == np.array(geometry.working_mode)).all()
    every = forward_kinematics(geometry, joints, every_working_mode=True)
    assert (every.count >= fk.count).all() and (every.count % 2 == 0).all()
    for mode in geometry.working_modes:
        mine = every.valid & (every.working_mode == mode).all(axis=2)
        back = inverse_kinematics(geometry, every.poses[mine], working_mode=mode)
        assert (joint_gap(geometry, back, np.repeat(joints, mine.sum(axis=1), axis=0)) < 1e-7).all()
    np.testing.assert_array_equal(solution_counts(geometry, joints), fk.count)


@pytest.mark.parametrize("geometry", [RRR_EXAMPLE, RRR_LIMITED], ids=["full-turns", "limited"])
def test_crank_angles_come_back_in_the_period_of_their_limits(geometry):
    joints = inverse_kinematics(geometry, sample_poses(geometry, 2000, np.random.default_rng(3)))
    lower = geometry.joint_box()[0]
    assert ((joints >= lower) & (joints < lower + 2 * np.pi)).all()


# -- forward kinematics against the second solver ---------------------------------------

def _agreement(geometry, joints):
    """Counts and poses of the product's FK (every working mode) against the independent solver."""
    solutions, modes, ambiguous = independent.solve(geometry, joints)
    fk = forward_kinematics(geometry, joints, every_working_mode=True)
    counts = np.array([len(s) for s in solutions])
    worst = 0.0
    for i in np.nonzero(counts == fk.count)[0]:
        if counts[i]:
            gap = pose_gap(geometry, solutions[i][:, None], fk.poses[i, :counts[i]][None])
            worst = max(worst, float(gap.min(axis=1).max()))
            np.testing.assert_array_equal(modes[i], fk.working_mode[i, :counts[i]])
    in_mode = forward_kinematics(geometry, joints)
    expected = np.array([(m == np.array(geometry.working_mode)).all(axis=1).sum() for m in modes])
    return counts, fk.count, ambiguous, worst, expected, in_mode.count


@FAMILY_GEOMETRIES
def test_fk_agrees_with_a_second_solver(geometry):
    """1000 uniform joint vectors (the slow test takes 10 000): same counts, poses within 1e-9 L, same modes."""
    joints = np.random.default_rng(4).uniform(*geometry.joint_box(), (1000, 3))
    counts, found, ambiguous, worst, expected, in_mode = _agreement(geometry, joints)
    assert ambiguous.sum() <= 2
    np.testing.assert_array_equal(found[~ambiguous], counts[~ambiguous])
    np.testing.assert_array_equal(in_mode[~ambiguous], expected[~ambiguous])
    assert worst < 1e-9 * geometry.characteristic_length
    assert counts.max() >= 4


@pytest.mark.slow
@pytest.mark.parametrize("geometry", [PRR_EXAMPLE, PRR_SKEW, RRR_EXAMPLE, RRR_LIMITED],
                         ids=["prr_example", "prr_skew", "rrr_example", "rrr_limited"])
def test_fk_agrees_with_a_second_solver_on_ten_thousand_joint_vectors(geometry):
    joints = np.random.default_rng(5).uniform(*geometry.joint_box(), (10_000, 3))
    counts, found, ambiguous, worst, expected, in_mode = _agreement(geometry, joints)
    assert ambiguous.mean() < 1e-3
    np.testing.assert_array_equal(found[~ambiguous], counts[~ambiguous])
    np.testing.assert_array_equal(in_mode[~ambiguous], expected[~ambiguous])
    assert worst < 1e-9 * geometry.characteristic_length


def test_congruent_elbows_with_equal_links_are_an_architecture_singularity():
    from kinematics import ArchitectureSingularityError
    # Sliders on three rails through the vertices of the platform's own triangle, at s = 0: elbows = platform.
    geometry = PRR(base=[[0, 0], [6, 0], [3, 5]], rail_angles=[0.3, 1.2, 2.5], distal=4,
                   platform=[[0, 0], [6, 0], [3, 5]], s_min=-5, s_max=5)
    with pytest.raises(ArchitectureSingularityError):
        forward_kinematics(geometry, [[0.0, 0.0, 0.0]])
    assert forward_kinematics(geometry, [[0.5, -0.7, 1.1]]).count.shape == (1,)


# -- A and B ---------------------------------------------------------------------------

@FAMILY_GEOMETRIES
def test_the_jacobians_against_finite_differences_of_the_inverse_kinematics(geometry):
    rng = np.random.default_rng(6)
    poses = sample_poses(geometry, 400, rng)
    a, b = jacobian_matrices(geometry, poses)
    diagonal = np.einsum("nii->ni", b)
    keep = (np.abs(diagonal).min(axis=1) > 0.05 * geometry.distal.min())
    poses, a, diagonal = poses[keep], a[keep], diagonal[keep]
    assert len(poses) > 100
    np.testing.assert_array_equal(b[keep] - np.einsum("ni,ij->nij", diagonal, np.eye(3)), 0)
    step = 1e-6
    for axis in range(3):
        shift = np.zeros(3)
        shift[axis] = step
        dq = inverse_kinematics(geometry, poses + shift) - inverse_kinematics(geometry, poses - shift)
        if geometry.family == "3-RRR":
            dq = wrap_angle(dq)
        predicted = -a[:, :, axis] / diagonal
        np.testing.assert_allclose(dq / (2 * step), predicted, rtol=1e-4, atol=1e-6)
    # det A from the matrix equals the closed form, and it is the 3-RPR's with the elbows as base points.
    np.testing.assert_allclose(np.linalg.det(a), det_a(geometry, poses), rtol=1e-9,
                               atol=1e-9 * np.abs(det_a(geometry, poses)).max())


@FAMILY_GEOMETRIES
def test_b_vanishes_at_the_serial_singularity_and_its_sign_is_the_working_mode(geometry):
    poses = sample_poses(geometry, 2000, np.random.default_rng(7))
    diagonal = geometry.serial_jacobian(poses)
    assert (geometry.mode_sense * np.sign(diagonal) == np.array(geometry.working_mode)).all()
    # Where two modes' joints of a leg meet, B_ii is 0: the reach margin at 0 is the serial singularity.
    margins = geometry.reach_margins(poses)
    assert (margins >= 0).all()
    near = margins < 1e-3 * margins.max()
    if near.any():
        assert np.abs(diagonal[near]).max() < np.abs(diagonal).max() * 0.1


def test_a_crank_of_1e_300_is_out_of_reach_without_a_warning():
    # Found by schemathesis: the reach margin's ratio overflowed (a RuntimeWarning), though its answer was right.
    tiny = Manipulator.from_dict({**RRR_EXAMPLE_SPEC, "proximal": 1e-300})
    # What numpy warns of by default raises here (an underflow to 0 is silent, and harmless).
    with np.errstate(divide="raise", over="raise", invalid="raise"):
        margins = tiny.reach_margins(np.array([[3.0, 4.0, 0.2]]))
    assert margins[0, 0] == -np.inf


# -- rigorous cell bounds ------------------------------------------------------------------

@FAMILY_GEOMETRIES
def test_cell_bounds_hold_every_sample_and_the_status_is_rigorous(geometry):
    rng = np.random.default_rng(8)
    lower, upper = geometry.workspace_box()
    centres = rng.uniform(lower, upper, (1500, 3))
    half = rng.uniform(0.01, 0.6, (1500, 1)) * np.array([[1.0, 1.0, 0.15]])
    status = geometry.cell_status(centres, half)
    low, high = geometry.cell_joint_bounds(centres, half)
    offsets = np.concatenate([CORNERS, rng.uniform(-1, 1, (40, 3))])
    samples = centres[:, None] + offsets[None] * half[:, None]
    joints = inverse_kinematics(geometry, samples.reshape(-1, 3)).reshape(len(centres), -1, 3)
    reach = np.isfinite(joints)
    inside = within_limits(geometry, joints.reshape(-1, 3)).reshape(len(centres), -1)
    # Every joint reached in the cell lies within its bounds (a crank angle modulo a turn).
    measured = joints - low[:, None] if geometry.family != "3-RRR" else np.mod(joints - low[:, None], 2 * np.pi)
    span = (high - low)[:, None]
    ok = ~reach | ((measured >= -1e-12) & (measured <= span + 1e-12))
    assert ok.all(), np.argwhere(~ok)[:5]
    assert inside[status == 1].all()
    assert not inside[status == 0].any()
    assert set(np.unique(status).tolist()) == {0, 1, 2}
    # Cells of size 0 are points: inside exactly where the IK is within limits.
    points = geometry.cell_status(centres, np.zeros_like(half))
    np.testing.assert_array_equal(points == 1, within_limits(geometry, inverse_kinematics(geometry, centres)))


def _on_reach_boundary(geometry, poses, leg, rng):
    """The poses translated so that platform point ``leg`` lies on its reach boundary, and that leg's joint there.

    The 3-PRR's boundary is ``|n . (B - A)| = b``, where ``s = u . (B - A)``;
    the 3-RRR's is ``|B - A| = a + b`` or ``|a - b|``, where the crank points
    at B (or away from it when folded with a < b).
    """
    legs = platform_points(geometry, poses)[:, leg] - geometry.base[leg]
    b = geometry.distal[leg]
    if geometry.family == "3-PRR":
        u = np.array([math.cos(geometry.rail_angles[leg]), math.sin(geometry.rail_angles[leg])])
        n = np.array([-u[1], u[0]])
        across = legs @ n
        side = np.where(across >= 0, 1.0, -1.0)
        moved = poses.copy()
        moved[:, :2] += ((side * b - across)[:, None]) * n
        return moved, (legs + ((side * b - across)[:, None]) * n) @ u
    a = geometry.proximal[leg]
    r = np.hypot(legs[:, 0], legs[:, 1])
    folded = rng.random(len(poses)) < 0.5
    radius = np.where(folded, abs(a - b), a + b)
    moved = poses.copy()
    moved[:, :2] += ((radius - r) / r)[:, None] * legs
    angle = np.arctan2(legs[:, 1], legs[:, 0]) + np.where(folded & (a < b), np.pi, 0.0)
    return moved, angle


@FAMILY_GEOMETRIES
def test_singular_image_bounds_hold_the_reach_boundary_and_thin_the_cells_image(geometry):
    """Where a cell's singular poses are one leg's serial ones, that leg's bounds hold its joint on the reach
    boundary (computed in closed form here), within the cell's, and are much thinner than the cell's."""
    rng = np.random.default_rng(21)
    lower, upper = geometry.workspace_box()
    centres = rng.uniform(lower, upper, (6000, 3))
    half = rng.uniform(0.005, 0.2, (6000, 1)) * np.array([[1.0, 1.0, 0.1]])
    full_low, full_high = geometry.cell_joint_bounds(centres, half)
    low, high = geometry.singular_image_bounds(centres, half)
    reached = np.isfinite(full_low)
    np.testing.assert_array_equal(np.isfinite(low), reached)
    # Within the cell's bounds (a crank's interval modulo a turn).
    start = low - full_low if geometry.family != "3-RRR" else np.mod(low - full_low + 1e-12, 2 * np.pi) - 1e-12
    assert ((start >= -1e-12) & (start + high - low <= full_high - full_low + 1e-12))[reached].all()
    thinned = reached & (high - low < full_high - full_low)
    assert (thinned.sum(axis=1) <= 1).all()
    assert thinned.any(axis=0).all(), "every leg's reach boundary crosses some cell"
    width, full_width = (high - low)[thinned], (full_high - full_low)[thinned]
    assert np.median(width / full_width) < 0.5
    # The cells the proof alone calls sign-definite (whose children skip det A's signs) hold every thinned one.
    definite = _elbow_kernels.elbow_det_definite(geometry._kernel_elbows, *geometry._arrays, centres, half)
    assert definite[thinned.any(axis=1)].all()
    # A sign-definite cell holds no parallel singularity: det A keeps one sign wherever the legs reach in it.
    cells = np.flatnonzero(definite)
    inner = centres[cells, None] + rng.uniform(-1, 1, (len(cells), 200, 3)) * half[cells, None]
    signs = np.sign(det_a(geometry, inner.reshape(-1, 3))).reshape(len(cells), -1)
    signs = np.where(np.isfinite(signs), signs, 0)
    assert not ((signs > 0).any(axis=1) & (signs < 0).any(axis=1)).any()
    for leg in range(3):
        cells = np.repeat(np.flatnonzero(thinned[:, leg]), 20)
        offsets = rng.uniform(-1, 1, (len(cells), 3))
        moved, joint = _on_reach_boundary(geometry, centres[cells] + offsets * half[cells], leg, rng)
        kept = (np.abs(moved - centres[cells]) <= half[cells] * (1 - 1e-9)).all(axis=1)
        assert kept.sum() >= 20
        measured = joint[kept] - low[cells[kept], leg]
        if geometry.family == "3-RRR":
            measured = np.mod(measured, 2 * np.pi)
        span = high[cells[kept], leg] - low[cells[kept], leg]
        assert ((measured >= -1e-9) & (measured <= span + 1e-9)).all()


@FAMILY_GEOMETRIES
def test_a_cell_across_a_reach_boundary_is_singular_for_the_joint_space(geometry):
    """A cell whose samples are partly in a leg's reach and partly not may hold a serial singularity: its det A
    sign is 0, so its image is marked in the joint space, and the children across the boundary are kept."""
    rng = np.random.default_rng(12)
    lower, upper = geometry.workspace_box()
    centres = rng.uniform(lower, upper, (1500, 3))
    half = rng.uniform(0.02, 0.4, (1500, 1)) * np.array([[1.0, 1.0, 0.1]])
    samples = centres[:, None] + rng.uniform(-1, 1, (1, 60, 3)) * half[:, None]
    reach = np.isfinite(inverse_kinematics(geometry, samples.reshape(-1, 3))).reshape(1500, 60, 3)
    mixed = (reach.any(axis=1) & ~reach.all(axis=1)).any(axis=1)
    assert mixed.sum() > 20
    signs = geometry.cell_det_signs(centres, half, CORNERS)
    assert (signs[mixed] == 0).all()
    from octree_store.workspace import straddling_children
    child_centres, child_half = straddling_children(geometry, centres[mixed], half[mixed])
    assert len(child_centres) >= mixed.sum()


def test_joint_differences_go_the_short_way_round_a_crank():
    delta = RRR_EXAMPLE.joint_difference([[3.0, -3.0, 0.0]], [[-3.0, 3.0, 1.0]])
    np.testing.assert_allclose(delta, [[2 * np.pi - 6, 6 - 2 * np.pi, 1.0]])
    np.testing.assert_allclose(PRR_EXAMPLE.joint_difference([[3.0, -3.0, 0.0]], [[-3.0, 3.0, 1.0]]),
                               [[-6.0, 6.0, 1.0]])


@FAMILY_GEOMETRIES
def test_corner_joints_and_det_signs_are_the_pointwise_ones(geometry):
    rng = np.random.default_rng(9)
    lower, upper = geometry.workspace_box()
    centres = rng.uniform(lower, upper, (3000, 3))
    half = np.full((3000, 3), 0.2)
    corner = geometry.corner_joints(centres, half, CORNERS)
    points = np.concatenate([centres[:, None], centres[:, None] + CORNERS[None] * half[:, None]], axis=1)
    expected = inverse_kinematics(geometry, points.reshape(-1, 3)).reshape(corner.shape)
    np.testing.assert_allclose(corner, expected, rtol=0, atol=1e-12, equal_nan=True)
    signs = geometry.det_signs(centres)
    reference = np.sign(np.nan_to_num(det_a(geometry, centres)))
    np.testing.assert_array_equal(signs, reference)


# -- continuation ---------------------------------------------------------------------------

@FAMILY_GEOMETRIES
def test_continuation_follows_a_pose_along_the_joint_path_of_a_pose_segment(geometry):
    rng = np.random.default_rng(10)
    starts = sample_poses(geometry, 60, rng)
    goals = starts + rng.uniform(-0.05, 0.05, starts.shape) * np.array([1, 1, 0.2])
    fraction = np.linspace(0, 1, 40)[:, None, None]
    pose_paths = starts[None] + fraction * (goals - starts)[None]
    joint_paths = inverse_kinematics(geometry, pose_paths.reshape(-1, 3)).reshape(40, -1, 3).transpose(1, 0, 2)
    if geometry.family == "3-RRR":
        joint_paths = np.unwrap(joint_paths, axis=1)
    keep = np.isfinite(joint_paths).all(axis=(1, 2)) & \
        (np.abs(normalized_det_a(geometry, pose_paths.reshape(-1, 3))).reshape(40, -1).min(axis=0) > 0.02)
    tracking = track_assembly_mode(geometry, starts[keep], joint_paths[keep])
    assert keep.sum() > 20 and tracking.ok.mean() > 0.9
    assert (pose_gap(geometry, tracking.final[tracking.ok], goals[keep][tracking.ok]) < 1e-6).all()


def test_a_joint_motion_through_a_serial_singularity_stops_there():
    geometry = PRR_EXAMPLE
    poses = sample_poses(geometry, 4000, np.random.default_rng(11))
    margins = geometry.reach_margins(poses)
    # A pose whose leg 1 is near its serial singularity: move its slider through it.
    start = poses[np.argmin(margins[:, 0] + 100 * (np.abs(normalized_det_a(geometry, poses)) < 0.1))]
    joints = inverse_kinematics(geometry, start[None])[0]
    pulled = inverse_kinematics(geometry, start[None], working_mode=[-1, 1, 1])[0]
    # Straight on from the joints past the point where both modes meet.
    target = joints + 2.0 * (pulled - joints) - np.array([0.0, 0.0, 0.0])
    track = track_joint_path(geometry, start, np.stack([joints, target]))
    assert track.outcome in ("working_mode", "joint_limits", "singularity")
    assert track.outcome == "working_mode", track.reason
    assert "working mode" in track.reason


# -- joint slices ------------------------------------------------------------------------------

def _explained(section):
    """Share of the grid's neighbouring pairs with different counts that lie within 1.5 steps of a curve."""
    from scipy.spatial import cKDTree
    points = [np.concatenate(section.singular_curves)]
    for curve in section.singular_curves:
        for f in (0.25, 0.5, 0.75):
            points.append(curve[:-1] + f * np.diff(curve, axis=0))
    tree = cKDTree(np.concatenate(points))
    grid_a, grid_b = np.meshgrid(section.a, section.b, indexing="ij")
    step = max(section.a[1] - section.a[0], section.b[1] - section.b[0])
    distances = []
    for axis in (0, 1):
        i, j = np.nonzero(np.diff(section.solutions, axis=axis) != 0)
        middle = np.column_stack([grid_a[i, j] + 0.5 * (section.a[1] - section.a[0]) * (axis == 0),
                                  grid_b[i, j] + 0.5 * (section.b[1] - section.b[0]) * (axis == 1)])
        distances.append(tree.query(middle)[0])
    distances = np.concatenate(distances)
    return float(np.mean(distances <= 1.5 * step)), len(distances)


@pytest.mark.parametrize("geometry, leg, value", [
    (PRR_EXAMPLE, 1, 10.0), (PRR_PARALLEL, 1, 7.0), (PRR_SKEW, 2, 9.5), (RRR_EXAMPLE, 1, 0.5),
    (RRR_WIDE, 3, -2.0), (RRR_LIMITED, 2, 1.5)])
def test_the_singular_curves_bound_the_regions_of_constant_fk_count(geometry, leg, value):
    section = joint_slice(geometry, leg, value, resolution=121)
    share, pairs = _explained(section)
    assert pairs > 50 and share >= 0.995
    lower, upper = geometry.joint_box()
    for curve in section.singular_curves:
        assert (curve >= lower[[a - 1 for a in section.axes]] - 1e-9).all()
        assert (curve <= upper[[a - 1 for a in section.axes]] + 1e-9).all()


def _wedge_share(geometry, leg, value, cusp, radius, samples=20000):
    """On a circle about a point of the slice: the share of joint vectors with more than the circle's least FK count."""
    t = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    joints = np.full((samples, 3), float(value))
    axes = [i for i in (1, 2, 3) if i != leg]
    joints[:, axes[0] - 1] = cusp[0] + radius * np.cos(t)
    joints[:, axes[1] - 1] = cusp[1] + radius * np.sin(t)
    counts = forward_kinematics(geometry, joints).count
    return float(np.mean(counts > counts.min())), joints[counts > counts.min()]


def _triple_spread(geometry, joints):
    """The smallest diameter (metric with L) of three FK solutions of one joint vector among ``joints``."""
    fk = forward_kinematics(geometry, joints)
    best = np.inf
    for i in range(len(joints)):
        solutions = fk.solutions(i)
        if len(solutions) >= 3:
            gap = pose_gap(geometry, solutions[:, None], solutions[None])
            for a in range(len(solutions)):
                nearest = np.sort(gap[a])[:3]
                best = min(best, float(nearest.max()))
    return best


@pytest.mark.parametrize("geometry, leg, value", [(RRR_EXAMPLE, 1, 0.5), (RRR_EXAMPLE, 3, 0.0),
                                                  (PRR_PARALLEL, 1, 7.0), (PRR_SKEW, 2, 9.5)])
def test_a_cusp_is_where_three_assembly_modes_coalesce(geometry, leg, value):
    """At a cusp three FK solutions (of the working mode) coalesce: about it, a wedge of two more solutions
    that thins as the circle shrinks, whose three nearby solutions close in on one another."""
    section = joint_slice(geometry, leg, value, resolution=31)
    assert len(section.cusps) >= 1
    for cusp in section.cusps:
        shares, spreads = [], []
        for radius in (1e-3, 1e-4):
            share, wedge = _wedge_share(geometry, leg, value, cusp, radius)
            shares.append(share)
            spreads.append(_triple_spread(geometry, wedge[:: max(len(wedge) // 50, 1)]) if len(wedge) else np.inf)
        assert 0 < shares[1] < shares[0] < 0.2, (cusp, shares)
        assert spreads[1] < spreads[0] and spreads[1] < 0.3 * geometry.characteristic_length, (cusp, spreads)


def test_a_crank_slice_wraps():
    section = joint_slice(RRR_EXAMPLE, 2, 3 * np.pi - 0.2, resolution=21)
    assert section.value == pytest.approx(np.pi - 0.2)
    np.testing.assert_allclose([section.a[0], section.a[-1]], [-np.pi, np.pi])
    for curve in section.singular_curves:
        assert (np.abs(np.diff(curve, axis=0)) < np.pi).all()  # cut at the seam, not drawn across the box


# -- published results ---------------------------------------------------------------------------

def _loop_changes_assembly_mode(geometry, leg, value, cusp, radius=2e-3, steps=4000):
    """Track every FK solution once around a circle about a cusp, starting in its wedge.

    Returns the tracks that come back to their start joint vector in another
    assembly mode, having kept the sign of det A and the working mode all the
    way (a non-singular change of assembly mode), and the start joint vector.
    """
    _, wedge = _wedge_share(geometry, leg, value, cusp, radius, samples=20000)
    start = wedge[len(wedge) // 2]
    axes = [i for i in (1, 2, 3) if i != leg]
    angle0 = math.atan2(start[axes[1] - 1] - cusp[1], start[axes[0] - 1] - cusp[0])
    t = angle0 + np.linspace(0, 2 * np.pi, steps)
    path = np.full((steps, 3), float(value))
    path[:, axes[0] - 1] = cusp[0] + radius * np.cos(t)
    path[:, axes[1] - 1] = cusp[1] + radius * np.sin(t)
    fk = forward_kinematics(geometry, path[:1])
    starts = fk.solutions(0)
    tracking = track_assembly_mode(geometry, starts, np.repeat(path[None], len(starts), axis=0))
    changed = [k for k in range(len(starts)) if tracking.ok[k]
               and pose_gap(geometry, tracking.final[k], starts[k]) > 1e-3 * geometry.characteristic_length]
    return changed, tracking, starts


def test_the_symmetric_3rrr_changes_assembly_mode_without_a_singularity():
    """Chablat & Wenger, "The kinematic analysis of a symmetrical three-degree-of-freedom planar parallel
    manipulator" (arXiv:0705.0959): a 3-RRR with equilateral base and platform triangles admits a non-singular
    assembly-mode changing trajectory.

    Reproduced on issue 23's symmetric 3-RRR (equilateral base and platform, equal cranks and links; the
    paper's own dimensions could not be read): a joint loop of its working mode (1, 1, 1) around a cusp of the
    section theta1 = 0.5 takes the platform to another assembly mode of the same joint vector, det A keeping
    its sign and the working mode kept along the whole motion.
    """
    section = joint_slice(RRR_EXAMPLE, 1, 0.5, resolution=31)
    changed = []
    for cusp in section.cusps:
        changed, tracking, starts = _loop_changes_assembly_mode(RRR_EXAMPLE, 1, 0.5, cusp)
        if changed:
            break
    assert changed
    k = changed[0]
    signs = np.sign(normalized_det_a(RRR_EXAMPLE, tracking.poses[k]))
    assert (signs == signs[0]).all()
    # The other assembly mode is an FK solution of the start joints in the same working mode.
    assert np.min(pose_gap(RRR_EXAMPLE, starts, tracking.final[k])) < 1e-6


def test_a_3prr_changes_assembly_mode_by_encircling_a_cusp():
    """Moroz, Chablat, Wenger & Rouillier, "Cusp points in the parameter space of RPR-2PRR parallel manipulators"
    (arXiv:1012.2662), after Chablat, Moroz & Wenger, "Uniqueness domains and non singular assembly mode changing
    trajectories" (ICRA 2011, arXiv:1104.0840): a cusp point is a configuration where three direct kinematic
    solutions coalesce, and a non-singular assembly-mode changing motion of a 3-PRR encircles one.

    Reproduced on a 3-PRR with parallel rails (tests/other_geometries.py PRR_PARALLEL): the cusp of the section
    s1 = 7 is a triple root (test_a_cusp_is_where_three_assembly_modes_coalesce), and the joint loop around it
    returns to its start joints in another assembly mode without crossing det A = 0 or leaving the working mode.
    """
    section = joint_slice(PRR_PARALLEL, 1, 7.0, resolution=31)
    assert len(section.cusps)
    changed, tracking, starts = _loop_changes_assembly_mode(PRR_PARALLEL, 1, 7.0, section.cusps[0])
    assert changed
    signs = np.sign(normalized_det_a(PRR_PARALLEL, tracking.poses[changed[0]]))
    assert (signs == signs[0]).all()
