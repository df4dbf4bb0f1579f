"""An FK continuation tracker written from the leg equations alone, to check the library's.

Plain Newton's method on ``f_i(p) = |B_i(p) - A_i|^2 - rho_i^2`` with its own
analytic Jacobian, at half the library's default step, with no confirmation
of a loss on finer steps, and its own singularity test: the sign of
``det J`` (``J = 2 A``, so it is the sign of det A) must not change.
"""
import numpy as np

from kinematics import normalized_det_a, sample_poses, track_joint_path
from kinematics.tracking import ARRIVAL_TOLERANCE, DEFAULT_TRACK_STEP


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
        jump = distance(geometry, previous, pose)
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
            arrived = distance(geometry, final, goal) <= ARRIVAL_TOLERANCE * length
            results.append(("arrives" if arrived else "other_assembly_mode", final))
    return results


def distance(geometry, a, b):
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


def library_track(geometry, start, knots, goal):
    """(outcome, final pose or None) of :func:`kinematics.track_joint_path`."""
    result = track_joint_path(geometry, start, knots, goal=goal)
    return result.outcome, result.final_pose


def agreement(geometry, cases, follow=library_track):
    """Share of (start, knots, goal) cases where ``follow`` and the independent tracker agree.

    ``follow(geometry, start, knots, goal)`` returns (outcome, final pose or
    None); both must give the same outcome and, when the motion completes,
    final poses within 1e-6 L.  Returns the share, the count of each
    outcome, and the disagreements (outcome, independent outcome, start).
    """
    length = geometry.characteristic_length
    agree, outcomes, disagreements = 0, {}, []
    for (start, knots, goal), (expected, final) in zip(cases, independent_tracks(geometry, cases)):
        outcome, final_pose = follow(geometry, start, knots, goal)
        same = outcome == expected
        if same and final is not None:
            same = distance(geometry, final_pose, final) <= 1e-6 * length
        agree += same
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
        if not same:
            disagreements.append((outcome, expected, np.asarray(start).tolist()))
    return agree / len(cases), outcomes, disagreements


