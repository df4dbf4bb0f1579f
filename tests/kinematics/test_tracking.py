"""track_joint_path against an independent tracker, on three geometries.

The independent tracker is written here from the leg equations alone: plain
Newton's method on ``f_i(p) = |B_i(p) - A_i|^2 - rho_i^2`` with its own
analytic Jacobian, at half the library's step, no loss confirmation, and its
own singularity test: the sign of ``det J`` (``J = 2 A``, so it is the sign
of det A) must not change.
"""
import numpy as np
import pytest

from kinematics import (WENGER_CHABLAT, Geometry, forward_kinematics, inverse_kinematics, normalized_det_a,
                        sample_poses, track_joint_path, within_limits)
from kinematics.tracking import ARRIVAL_TOLERANCE, DEFAULT_TRACK_STEP, START_TOLERANCE

SECOND = Geometry.from_dict({"base": [[0, 0], [20, 0], [8, 16]], "platform_sides": [10, 9, 12],
                             "rho_min": 8, "rho_max": 30})
# A third geometry nobody tuned for: a wide base, a slim platform, per-leg limits.
THIRD = Geometry.from_dict({"base": [[0, 0], [24, 2], [6, 20]], "platform_sides": [7, 11, 9.5],
                            "rho_min": [6, 7, 6.5], "rho_max": [27, 29, 26]})


def _platform(geometry, poses):
    cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    px, py = geometry.platform[:, 0], geometry.platform[:, 1]
    rx = cos[:, None] * px - sin[:, None] * py
    ry = sin[:, None] * px + cos[:, None] * py
    return rx, ry


def _residual_and_jacobian(geometry, poses, rho):
    rx, ry = _platform(geometry, poses)
    dx = poses[:, 0, None] + rx - geometry.base[:, 0]
    dy = poses[:, 1, None] + ry - geometry.base[:, 1]
    residual = dx ** 2 + dy ** 2 - rho ** 2
    jacobian = 2 * np.stack([dx, dy, -dx * ry + dy * rx], axis=-1)
    return residual, jacobian


def independent_tracks(geometry, cases, step=None):
    """(outcome, final pose or None) per (start, knots, goal) case, by plain Newton at half the library's step.

    All cases march together, one joint point per round (a finished path
    repeats its last point, which Newton's method leaves alone).
    """
    length = geometry.characteristic_length
    step = 0.5 * DEFAULT_TRACK_STEP * length if step is None else step
    paths = []
    for _, knots, _ in cases:
        points = [knots[:1]]
        for a, b in zip(knots[:-1], knots[1:]):
            pieces = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
            points.append(a + np.arange(1, pieces + 1)[:, None] / pieces * (b - a))
        paths.append(np.vstack(points))
    longest = max(len(p) for p in paths)
    joints = np.stack([np.vstack([p, np.repeat(p[-1:], longest - len(p), axis=0)]) for p in paths])
    inside = np.all((joints >= geometry.rho_min) & (joints <= geometry.rho_max), axis=2)
    pose = np.array([start for start, _, _ in cases], float)
    sign = np.sign(np.linalg.det(_residual_and_jacobian(geometry, pose, joints[:, 0])[1]))
    outcome = np.full(len(cases), "", dtype=object)
    for k in range(1, longest):
        alive = outcome == ""
        outcome[alive & ~inside[:, k]] = "joint_limits"
        alive = outcome == ""
        if not alive.any():
            break
        previous = pose.copy()
        rho = joints[:, k]
        for _ in range(30):
            residual, jacobian = _residual_and_jacobian(geometry, pose, rho)
            todo = alive & (np.abs(residual).max(axis=1) >= 1e-11 * rho.max(axis=1) ** 2)
            if not todo.any():
                break
            pose[todo] -= np.linalg.solve(jacobian[todo], residual[todo][..., None])[..., 0]
        residual, jacobian = _residual_and_jacobian(geometry, pose, rho)
        jump = _distance(geometry, previous, pose)
        lost = alive & ((np.abs(residual).max(axis=1) > 1e-8 * rho.max(axis=1) ** 2) | (jump > 0.25 * length)
                        | (np.sign(np.linalg.det(jacobian)) != sign))
        outcome[lost] = "singularity"
        pose[lost] = previous[lost]
    results = []
    for (_, _, goal), kind, final in zip(cases, outcome, pose):
        final = np.array([final[0], final[1], (final[2] + np.pi) % (2 * np.pi) - np.pi])
        if kind:
            results.append((kind, None))
        elif goal is None:
            results.append(("completes", final))
        else:
            arrived = _distance(geometry, final, goal) <= ARRIVAL_TOLERANCE * length
            results.append(("arrives" if arrived else "other_assembly_mode", final))
    return results


def _distance(geometry, a, b):
    d = np.asarray(b, float) - np.asarray(a, float)
    dphi = (d[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (geometry.characteristic_length * dphi) ** 2)


def same_sign_pairs(geometry, rng, count):
    poses = sample_poses(geometry, 6 * count, rng)
    signs = np.sign(normalized_det_a(geometry, poses))
    pairs = []
    for sign in (-1, 1):
        mine = poses[signs == sign]
        half = len(mine) // 2
        pairs += list(zip(mine[:half], mine[half:2 * half]))
    order = rng.permutation(len(pairs))[:count]
    return [pairs[i] for i in order]


def agreement(geometry, cases):
    """Share of (start, knots, goal) cases where library and independent outcomes (and final poses) agree."""
    length = geometry.characteristic_length
    agree, outcomes, disagreements = 0, {}, []
    for (start, knots, goal), (expected, final) in zip(cases, independent_tracks(geometry, cases)):
        result = track_joint_path(geometry, start, knots, goal=goal)
        same = result.outcome == expected
        if same and final is not None:
            same = _distance(geometry, result.final_pose, final) <= 1e-6 * length
        agree += same
        outcomes[result.outcome] = outcomes.get(result.outcome, 0) + 1
        if not same:
            disagreements.append((result.outcome, expected, start.tolist()))
    return agree / len(cases), outcomes, disagreements


@pytest.mark.parametrize("geometry, count, seed", [(WENGER_CHABLAT, 300, 1), (SECOND, 60, 2), (THIRD, 60, 3)],
                         ids=["seed", "second", "third"])
def test_straight_segments_agree_with_an_independent_tracker(geometry, count, seed):
    rng = np.random.default_rng(seed)
    cases = [(s, inverse_kinematics(geometry, np.stack([s, g])), g) for s, g in same_sign_pairs(geometry, rng, count)]
    share, outcomes, disagreements = agreement(geometry, cases)
    print(f"\n{count} same-sign pairs: agreement {share:.1%}, outcomes {outcomes}, disagreements {disagreements[:3]}")
    assert share >= 0.99, disagreements[:5]
    # The pairs exercise every outcome a straight segment between workspace poses can have.
    assert {"arrives", "other_assembly_mode", "singularity"} <= set(outcomes)


def random_joint_paths(geometry, rng, count):
    """Start poses and piecewise-linear joint paths of 2-4 segments, some leaving the limits, half with a goal."""
    cases = []
    starts = sample_poses(geometry, count, rng)
    for start in starts:
        knots = [inverse_kinematics(geometry, start[None])[0]]
        ends = sample_poses(geometry, int(rng.integers(2, 5)), rng)
        for end in ends:
            # Short hops, so that many paths complete; one in eight knots is pushed outside the limits.
            target = inverse_kinematics(geometry, end[None])[0]
            knot = knots[-1] + rng.uniform(0.1, 0.5) * (target - knots[-1])
            if rng.random() < 0.125:
                knot = knot + np.where(rng.random(3) < 0.5, -1, 1) * 0.6 * (geometry.rho_max - geometry.rho_min)
            knots.append(np.maximum(knot, 0.5))
        knots = np.array(knots)
        goal = None
        if rng.random() < 0.5 and within_limits(geometry, knots[-1:])[0]:
            fk = forward_kinematics(geometry, knots[-1:])
            if fk.count[0]:
                goal = fk.poses[0, int(rng.integers(fk.count[0]))]
        cases.append((start, knots, goal))
    return cases


@pytest.mark.parametrize("geometry, count, seed", [(WENGER_CHABLAT, 200, 4), (SECOND, 60, 5), (THIRD, 60, 6)],
                         ids=["seed", "second", "third"])
def test_joint_paths_agree_with_an_independent_tracker(geometry, count, seed):
    rng = np.random.default_rng(seed)
    share, outcomes, disagreements = agreement(geometry, random_joint_paths(geometry, rng, count))
    print(f"\n{count} joint paths: agreement {share:.1%}, outcomes {outcomes}, disagreements {disagreements[:3]}")
    assert share >= 0.99, disagreements[:5]
    assert {"completes", "singularity", "joint_limits"} <= set(outcomes)


def test_a_return_trip_comes_back_to_the_start():
    # FK∘IK identity: out and back along one segment, away from folds, the robot returns to the start.
    rng = np.random.default_rng(7)
    returned = 0
    for start in sample_poses(WENGER_CHABLAT, 40, rng):
        a = inverse_kinematics(WENGER_CHABLAT, start[None])[0]
        knots = np.array([a, a + rng.normal(0, 0.3, 3), a])
        result = track_joint_path(WENGER_CHABLAT, start, knots, goal=start)
        if result.outcome in ("singularity", "joint_limits"):
            continue
        returned += 1
        assert result.outcome == "arrives"
        assert result.reached_goal is True
        assert _distance(WENGER_CHABLAT, result.final_pose, start) <= 1e-6 * WENGER_CHABLAT.characteristic_length
        assert np.allclose(inverse_kinematics(WENGER_CHABLAT, result.poses), result.joints[:len(result.poses)],
                           atol=1e-6)
    assert returned >= 30


def _crossing_case():
    """A seed segment with characteristic crossings (fixed seed, found by search)."""
    rng = np.random.default_rng(8)
    for start, goal in same_sign_pairs(WENGER_CHABLAT, rng, 50):
        knots = inverse_kinematics(WENGER_CHABLAT, np.stack([start, goal]))
        result = track_joint_path(WENGER_CHABLAT, start, knots)
        if any(e.kind == "characteristic_crossing" for e in result.events):
            return start, knots, result
    pytest.fail("no segment with a characteristic crossing among 50")


def test_characteristic_crossings_change_the_same_aspect_count():
    start, knots, result = _crossing_case()
    sign = np.sign(normalized_det_a(WENGER_CHABLAT, start[None]))[0]
    for event in (e for e in result.events if e.kind == "characteristic_crossing"):
        assert abs(event.detail["solutions_after"] - event.detail["solutions_before"]) >= 1
        # Just before and just after the event, FK itself counts the stated numbers.
        direction = knots[1] - knots[0]
        offset = 1e-4 * direction / np.linalg.norm(direction)
        fk = forward_kinematics(WENGER_CHABLAT, np.stack([event.joints - offset, event.joints + offset]))
        counts = (fk.valid & (np.sign(np.nan_to_num(fk.det_a)) == sign)).sum(axis=1)
        assert counts.tolist() == [event.detail["solutions_before"], event.detail["solutions_after"]]
        assert np.allclose(inverse_kinematics(WENGER_CHABLAT, event.pose[None])[0], event.joints, atol=1e-6)
        assert np.allclose(knots[0] + event.fraction * direction, event.joints, atol=1e-9)


def test_closest_approach_is_the_smallest_det_along_the_track():
    start, knots, result = _crossing_case()
    (closest,) = [e for e in result.events if e.kind == "closest_to_singular"]
    dets = np.abs(normalized_det_a(WENGER_CHABLAT, result.poses))
    assert abs(closest.detail["normalized_det_a"]) == pytest.approx(result.min_normalized_abs_det)
    assert result.min_normalized_abs_det <= dets.min() + 1e-15
    fractions = [e.fraction for e in result.events]
    assert fractions == sorted(fractions)


def test_a_path_leaving_the_limits_stops_at_the_limit():
    # Leg 2 lengthened past its limit, from the first start whose motion meets no fold first.
    cases = []
    for start in sample_poses(WENGER_CHABLAT, 40, np.random.default_rng(10)):
        a = inverse_kinematics(WENGER_CHABLAT, start[None])[0]
        b = a.copy()
        b[1] = WENGER_CHABLAT.rho_max[1] + 4.0
        cases.append((start, np.array([a, b]), None))
    first = [kind for kind, _ in independent_tracks(WENGER_CHABLAT, cases)].index("joint_limits")
    start, (a, b), _ = cases[first]
    result = track_joint_path(WENGER_CHABLAT, start, np.array([a, b]))
    assert result.outcome == "joint_limits"
    assert result.final_pose is None and result.reached_goal is None
    (limit,) = [e for e in result.events if e.kind == "joint_limit"]
    assert limit.detail == {"leg": 2, "bound": "rho_max"}
    expected = (WENGER_CHABLAT.rho_max[1] - a[1]) / (b[1] - a[1])
    assert limit.fraction == pytest.approx(expected) == pytest.approx(result.stop_fraction)
    assert result.stop_joints[1] == pytest.approx(WENGER_CHABLAT.rho_max[1])
    assert np.allclose(inverse_kinematics(WENGER_CHABLAT, result.stop_pose[None])[0], result.stop_joints, atol=1e-6)


def test_a_start_outside_the_limits_stops_at_once():
    start = np.array([40.0, 40.0, 0.0])
    knots = inverse_kinematics(WENGER_CHABLAT, np.stack([start, start + [1.0, 0.0, 0.0]]))
    result = track_joint_path(WENGER_CHABLAT, start, knots)
    assert result.outcome == "joint_limits"
    assert result.stop_index == 0 and result.stop_fraction == 0.0


def test_a_sibling_goal_is_another_assembly_mode():
    # Same joint values, another pose of the same aspect: a motion along the
    # (zero-length) segment cannot reach it.
    rng = np.random.default_rng(9)
    for start in sample_poses(WENGER_CHABLAT, 200, rng):
        joints = inverse_kinematics(WENGER_CHABLAT, start[None])
        fk = forward_kinematics(WENGER_CHABLAT, joints)
        sign = np.sign(normalized_det_a(WENGER_CHABLAT, start[None]))[0]
        for pose, det in zip(fk.poses[0, :fk.count[0]], fk.det_a[0, :fk.count[0]]):
            if np.sign(det) == sign and _distance(WENGER_CHABLAT, pose, start) > 1e-3:
                result = track_joint_path(WENGER_CHABLAT, start, np.vstack([joints, joints]), goal=pose)
                assert result.outcome == "other_assembly_mode"
                assert result.reached_goal is False
                assert _distance(WENGER_CHABLAT, result.final_pose, start) < 1e-9
                return
    pytest.fail("no same-sign sibling found")


@pytest.mark.parametrize("kwargs, message", [
    ({"start": [1.0, 2.0]}, "start must have shape"),
    ({"start": [np.nan, 0.0, 0.0]}, "start must be finite"),
    ({"joint_path": [[20.0, 20.0, 20.0]]}, "joint_path must have shape"),
    ({"joint_path": [[20.0, 20.0], [20.0, 20.0]]}, "joint_path must have shape"),
    ({"joint_path": [[20.0, 20.0, 20.0], [20.0, np.inf, 20.0]]}, "joint_path must be finite"),
    ({"joint_path": [[20.0, 20.0, 20.0], [20.0, -1.0, 20.0]]}, "positive"),
    ({"joint_path": "abc"}, "joint_path must"),
    ({"start": [0.0, 0.0, 0.0]}, "start is not an FK solution"),
    ({"goal": [0.0, 0.0, 0.0]}, "goal is not an FK solution"),
    ({"max_step": 0.0}, "max_step must be a positive"),
    ({"max_step": True}, "max_step must be a number"),
    ({"max_step": 1e-9}, "joint_path would need"),
])
def test_bad_inputs_name_the_problem(kwargs, message):
    start = np.array([8.0, 6.0, 0.3])
    a = inverse_kinematics(WENGER_CHABLAT, start[None])[0]
    arguments = {"start": start, "joint_path": np.array([a, a + 1.0]), **kwargs}
    with pytest.raises(ValueError, match=message):
        track_joint_path(WENGER_CHABLAT, **arguments)


def test_the_start_tolerance_is_the_stated_one():
    start = np.array([8.0, 6.0, 0.3])
    a = inverse_kinematics(WENGER_CHABLAT, start[None])[0]
    tolerance = START_TOLERANCE * WENGER_CHABLAT.characteristic_length
    track_joint_path(WENGER_CHABLAT, start, np.array([a + 0.5 * tolerance, a + 1.0]))
    with pytest.raises(ValueError, match="start is not an FK solution"):
        track_joint_path(WENGER_CHABLAT, start, np.array([a + 2.0 * tolerance, a + 1.0]))
