"""Forward kinematics: every real assembly mode, checked against independent computations."""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from kinematics import (MAX_SOLUTIONS, WENGER_CHABLAT, ArchitectureSingularityError, Geometry,
                        det_a, fk_polynomial, forward_kinematics, inverse_kinematics,
                        newton_polish, normalized_det_a, within_limits, wrap_angle)

G = WENGER_CHABLAT
L = G.characteristic_length
GRID = 4096
SPACING = 2 * math.pi / GRID


def pose_distance(a, b, length=L):
    """Distances between poses, phi weighted by the platform's size; (len(a), len(b))."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    delta = a[:, None, :] - b[None, :, :]
    delta[..., 2] = np.angle(np.exp(1j * delta[..., 2])) * length
    return np.linalg.norm(delta, axis=-1)


def ik_by_hand(geometry, pose):
    x, y, phi = pose
    c, s = math.cos(phi), math.sin(phi)
    return np.array([math.hypot(x + c * px - s * py - ax, y + s * px + c * py - ay)
                     for (ax, ay), (px, py) in zip(geometry.base, geometry.platform)])


def workspace_poses(rng, geometry, n):
    lower, upper = geometry.position_box()
    out = []
    while sum(len(o) for o in out) < n:
        poses = np.column_stack([rng.uniform(lower, upper, (4 * n, 2)),
                                 rng.uniform(-np.pi, np.pi, 4 * n)])
        out.append(poses[within_limits(geometry, inverse_kinematics(geometry, poses))])
    return np.concatenate(out)[:n]


# -- an independent oracle: circle intersection and a dense phi scan ----------------
#
# For a given phi, legs 1 and 2 put B1 on the circle (A1, rho1) and on the circle
# (A2 - R(phi)(p2 - p1), rho2): zero or two points, the two branches.  The scanned
# function is the leg-3 error at B1 + R(phi)(p3 - p1).  Where the circles stop
# meeting the two branches join, so each range of phi where they meet is one
# closed loop: branch + forwards, then branch - backwards.

_PHI = -math.pi + SPACING * np.arange(GRID)
_COS, _SIN = np.cos(_PHI), np.sin(_PHI)


class CircleScan:
    """The scan for one joint vector.

    Its functions take the cosine and sine of phi, as arrays or as floats.
    """

    def __init__(self, geometry, rho):
        (self.a1x, self.a1y), (self.a2x, self.a2y), (self.a3x, self.a3y) = geometry.base.tolist()
        p = geometry.platform
        self.u2x, self.u2y = (p[1] - p[0]).tolist()
        self.u3x, self.u3y = (p[2] - p[0]).tolist()
        self.p1x, self.p1y = p[0].tolist()
        self.r1, self.r2, self.r3 = (float(r) for r in rho)

    def circles(self, c, s):
        ex = self.a2x - (c * self.u2x - s * self.u2y) - self.a1x
        ey = self.a2y - (s * self.u2x + c * self.u2y) - self.a1y
        d = (np.hypot if np.ndim(c) else math.hypot)(ex, ey)
        along = (self.r1 ** 2 - self.r2 ** 2 + d * d) / (2 * d)
        # h2 is the squared half-chord: the circles meet where it is >= 0.
        return ex / d, ey / d, along, self.r1 ** 2 - along * along

    def leg3(self, c, s, sign):
        """Leg-3 error on one branch, and the position of the pose."""
        ux, uy, along, h2 = self.circles(c, s)
        lib = np if np.ndim(c) else math
        h = lib.sqrt(h2 * (h2 > 0))
        b1x = self.a1x + along * ux - sign * h * uy
        b1y = self.a1y + along * uy + sign * h * ux
        error = lib.hypot(b1x + c * self.u3x - s * self.u3y - self.a3x,
                         b1y + s * self.u3x + c * self.u3y - self.a3y) - self.r3
        return error, b1x - (c * self.p1x - s * self.p1y), b1y - (s * self.p1x + c * self.p1y)

    def h2_at(self, phi):
        return self.circles(math.cos(phi), math.sin(phi))[3]


class Loop:
    """A closed loop of the scan, parameter s, sampled at ``samples``.

    Either one branch over the whole circle (``sign``), or the range of phi
    from ``first`` to ``last`` where the circles meet: branch + for s in
    [first, last], then branch - back, at phi = 2 last - s.
    """

    def __init__(self, scan, samples, values, period, sign=None, last=None):
        self.scan, self.samples, self.values, self.period = scan, samples, values, period
        self.sign, self.last = sign, last

    def at(self, s):
        """Leg-3 error and pose at loop parameter s."""
        if self.sign is None and s > self.last:
            sign, phi = -1.0, 2 * self.last - s
        else:
            sign, phi = (self.sign or 1.0), s
        error, x, y = self.scan.leg3(math.cos(phi), math.sin(phi), sign)
        return error, x, y, phi

    def roots(self):
        """The roots, and whether no two of them are in neighbouring sample intervals."""
        following = np.append(self.samples[1:], self.samples[0] + self.period)
        brackets = np.nonzero(np.sign(self.values) != np.sign(np.roll(self.values, -1)))[0]
        roots = np.array([brentq(lambda t: self.at(t)[0], self.samples[k], following[k],
                                 xtol=1e-14) for k in brackets])
        gaps = np.diff(np.append(brackets, brackets[:1] + len(self.samples)))
        return roots, bool(len(brackets) < 2 or gaps.min() > 2)


def _loops(scan, valid):
    if valid.all():  # two separate periodic branches
        return [Loop(scan, _PHI, scan.leg3(_COS, _SIN, sign)[0], 2 * math.pi, sign=sign)
                for sign in (1.0, -1.0)]
    loops = []
    starts = np.nonzero(valid & ~np.roll(valid, 1))[0]
    ends = np.nonzero(valid & ~np.roll(valid, -1))[0]
    # Near a junction the pose moves like the square root of the distance in
    # phi: sample there on a quadratic scale.
    fine = SPACING * (np.arange(1, 32) / 32.0) ** 2
    for k0 in starts:
        k1 = ends[ends >= k0][0] if np.any(ends >= k0) else ends[0] + GRID
        first = brentq(scan.h2_at, _PHI[k0] - SPACING, _PHI[k0], xtol=1e-15)
        last = brentq(scan.h2_at, _PHI[0] + k1 * SPACING, _PHI[0] + (k1 + 1) * SPACING,
                      xtol=1e-15)
        inner = _PHI[0] + SPACING * np.arange(k0, k1 + 1)
        phi = np.concatenate([first + fine[first + fine < inner[0]], inner,
                              (last - fine[last - fine > inner[-1]])[::-1]])
        plus = scan.leg3(np.cos(phi), np.sin(phi), 1.0)[0]
        minus = scan.leg3(np.cos(phi), np.sin(phi), -1.0)[0]
        junction = [scan.leg3(math.cos(t), math.sin(t), 1.0)[0] for t in (first, last)]
        samples = np.concatenate([[first], phi, [last], (2 * last - phi)[::-1]])
        values = np.concatenate([[junction[0]], plus, [junction[1]], minus[::-1]])
        loops.append(Loop(scan, samples, values, 2 * (last - first), last=last))
    return loops


def oracle(geometry, rho):
    """Every real solution by scan and brentq: (poses (k, 3), resolved).

    ``resolved`` is False when the scan cannot be trusted: two roots in
    neighbouring sample intervals, or the circles nearly tangent somewhere.
    """
    scan = CircleScan(geometry, rho)
    h2 = scan.circles(_COS, _SIN)[3]
    valid = h2 >= 0
    curvature = np.abs(np.roll(h2, -1) - 2 * h2 + np.roll(h2, 1))
    same_sign = (valid == np.roll(valid, 1)) & (valid == np.roll(valid, -1))
    resolved = not np.any(same_sign & (np.abs(h2) <= 4 * curvature + 1e-12 * scan.r1 ** 2))
    poses = []
    for loop in (_loops(scan, valid) if valid.any() else []):
        roots, separated = loop.roots()
        resolved &= separated
        for root in roots:
            _, x, y, angle = loop.at(root)
            poses.append([x, y, float(wrap_angle(angle))])
    return np.array(poses).reshape(-1, 3), resolved


@pytest.fixture(scope="module")
def oracle_sample():
    """2500 joint vectors uniform in the seed limits, with oracle and FK answers."""
    rng = np.random.default_rng(2024)
    joints = rng.uniform(G.rho_min, G.rho_max, (2500, 3))
    fk = forward_kinematics(G, joints)
    answers = [oracle(G, rho) for rho in joints]
    return joints, fk, answers


def _near_double(fk, index):
    """FK solutions close to each other, or nearly singular: a near double root."""
    mine = fk.solutions(index)
    if not len(mine):
        return False
    if np.abs(normalized_det_a(G, mine)).min() < 1e-4:
        return True
    distance = pose_distance(mine, mine) + np.eye(len(mine)) * 1e9
    return bool(distance.min() < 3 * SPACING * L)


@pytest.mark.slow
def test_oracle_agrees_with_forward_kinematics(oracle_sample):
    joints, fk, answers = oracle_sample
    checked = 0
    for index, (poses, resolved) in enumerate(answers):
        if not resolved or _near_double(fk, index):
            continue
        checked += 1
        assert fk.count[index] == len(poses), (index, joints[index])
        if len(poses):
            # Every oracle root is an FK solution, and the oracle's poses are right.
            assert pose_distance(poses, fk.solutions(index)).min(axis=1).max() < 1e-7
            residual = np.array([ik_by_hand(G, p) for p in poses]) - joints[index]
            assert np.abs(residual).max() < 1e-8
    assert checked >= 2000


@pytest.mark.slow
def test_solution_count_shares_match_the_oracle(oracle_sample):
    joints, fk, answers = oracle_sample
    oracle_counts = np.array([len(poses) for poses, _ in answers])
    for k in (0, 2, 4, 6):
        assert abs(np.mean(fk.count == k) - np.mean(oracle_counts == k)) <= 0.01
    # The paper: up to six solutions; here all four even counts occur.
    assert set(np.unique(fk.count)) == {0, 2, 4, 6}


# -- FK after IK -------------------------------------------------------------------------

def test_fk_of_ik_recovers_the_pose():
    rng = np.random.default_rng(7)
    poses = workspace_poses(rng, G, 10_000)
    # Away from the singular surface, where a pose is a simple root.
    poses = poses[np.abs(normalized_det_a(G, poses)) > 1e-5]
    assert len(poses) > 9_900
    joints = inverse_kinematics(G, poses)
    fk = forward_kinematics(G, joints)
    distance = np.array([pose_distance(pose, fk.solutions(i)).min() if fk.count[i] else np.inf
                         for i, pose in enumerate(poses)])
    assert distance.max() < 1e-8
    best = np.array([np.argmin(pose_distance(pose, fk.solutions(i))[0])
                     for i, pose in enumerate(poses)])
    matched = fk.poses[np.arange(len(poses)), best]
    assert np.abs(wrap_angle(matched[:, 2] - poses[:, 2])).max() < 1e-9
    assert np.all(fk.residual[np.arange(len(poses)), best] <= 1e-9)
    # Leg residuals recomputed independently, for every returned solution.
    valid = fk.valid
    recomputed = inverse_kinematics(G, fk.poses[valid]) - np.repeat(joints, fk.count, axis=0)
    assert np.abs(recomputed).max() <= 1e-9


def test_result_layout():
    rng = np.random.default_rng(8)
    joints = rng.uniform(G.rho_min, G.rho_max, (500, 3))
    fk = forward_kinematics(G, joints)
    assert fk.poses.shape == (500, MAX_SOLUTIONS, 3)
    assert fk.det_a.shape == fk.residual.shape == (500, MAX_SOLUTIONS)
    valid = fk.valid
    np.testing.assert_array_equal(valid, np.arange(6) < fk.count[:, None])
    assert np.isnan(fk.poses[~valid]).all() and np.isnan(fk.det_a[~valid]).all()
    assert not np.isnan(fk.poses[valid]).any()
    phi = np.where(valid, fk.poses[..., 2], 10.0)
    assert np.all(np.diff(phi, axis=1)[valid[:, 1:]] >= 0)            # sorted by phi
    assert np.all((fk.poses[valid][:, 2] >= -np.pi) & (fk.poses[valid][:, 2] < np.pi))
    np.testing.assert_allclose(fk.det_a[valid], det_a(G, fk.poses[valid]), rtol=1e-9,
                               atol=1e-9 * np.abs(fk.det_a[valid]).max())
    i = int(np.argmax(fk.count))
    np.testing.assert_array_equal(fk.solutions(i), fk.poses[i, : fk.count[i]])
    empty = forward_kinematics(G, np.zeros((0, 3)))
    assert empty.poses.shape == (0, 6, 3) and empty.count.shape == (0,)


def test_single_vector_and_custom_tolerance():
    fk = forward_kinematics(G, [14.98, 15.38, 12.0], tol=1e-6)
    assert fk.count.tolist() == [6]


# -- the seed example -----------------------------------------------------------------

def test_seed_example_six_solutions_three_per_aspect():
    fk = forward_kinematics(G, [[14.98, 15.38, 12.0]])
    assert fk.count[0] == 6
    signs = np.sign(det_a(G, fk.solutions(0)))
    assert (signs > 0).sum() == 3 and (signs < 0).sum() == 3
    np.testing.assert_allclose(inverse_kinematics(G, fk.solutions(0)),
                               np.repeat([[14.98, 15.38, 12.0]], 6, axis=0), atol=1e-9)
    # The six poses are distinct.
    distance = pose_distance(fk.solutions(0), fk.solutions(0)) + np.eye(6) * 1e9
    assert distance.min() > 1e-3


def test_polynomial_vanishes_at_the_solutions():
    """E(phi) from the complex coefficients is zero at every FK angle, relative to its scale."""
    rng = np.random.default_rng(9)
    joints = rng.uniform(G.rho_min, G.rho_max, (300, 3))
    coefficients, scale = fk_polynomial(G, joints)
    assert coefficients.shape == (300, 7)
    # Self-reciprocal: E is real on the unit circle.
    np.testing.assert_allclose(coefficients[:, ::-1], np.conj(coefficients), atol=1e-9 * scale.max())
    fk = forward_kinematics(G, joints)
    k = np.arange(-3, 4)
    for i in range(300):
        for phi in fk.solutions(i)[:, 2]:
            assert abs((coefficients[i] * np.exp(1j * k * phi)).sum()) < 1e-9 * scale[i]


def test_newton_polish_converges_and_validates():
    rng = np.random.default_rng(10)
    poses = workspace_poses(rng, G, 200)
    joints = inverse_kinematics(G, poses)
    poses = poses[np.abs(normalized_det_a(G, poses)) > 1e-2]
    joints = inverse_kinematics(G, poses)
    start = poses + rng.normal(scale=1e-4, size=poses.shape)
    polished, residual = newton_polish(G, start, joints)
    assert residual.max() < 1e-11
    assert pose_distance(polished, poses).diagonal().max() < 1e-9
    np.testing.assert_allclose(residual, np.abs(inverse_kinematics(G, polished) - joints).max(1),
                               atol=1e-12)
    with pytest.raises(ValueError, match="same shape"):
        newton_polish(G, start[:3], joints[:2])


@pytest.mark.parametrize("bad, message", [
    ([[10.0, float("nan"), 10.0]], "finite"),
    ([[10.0, float("inf"), 10.0]], "finite"),
    ([[10.0, 10.0]], "shape"),
    ([[[10.0, 10.0, 10.0]]], "shape"),
    ([[10.0, -1.0, 10.0]], "positive"),
    ([[0.0, 10.0, 10.0]], "positive"),
    ("rho", "numeric"),
    ([[1e200, 1e200, 2e200]], "too large"),
])
def test_bad_joints_raise_value_error(bad, message):
    with pytest.raises(ValueError, match=message):
        forward_kinematics(G, bad)


# -- phi = +-pi ---------------------------------------------------------------------------

@pytest.mark.parametrize("phi", [math.pi, -math.pi, np.nextafter(math.pi, 0), np.nextafter(-math.pi, 0)])
def test_phi_at_plus_minus_pi(phi):
    pose = np.array([2.0, 5.0, phi])
    fk = forward_kinematics(G, inverse_kinematics(G, [pose]))
    assert pose_distance(pose, fk.solutions(0)).min() < 1e-9


def test_design_rotated_so_that_a_solution_sits_at_pi():
    rng = np.random.default_rng(11)
    for pose in workspace_poses(rng, G, 20):
        # Rotating the platform points by phi - pi turns phi into pi.
        turn = pose[2] - math.pi
        rotation = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
        rotated = Geometry(G.base, G.platform @ rotation.T, G.rho_min, G.rho_max)
        target = np.array([pose[0], pose[1], math.pi])
        joints = inverse_kinematics(G, [pose])
        np.testing.assert_allclose(inverse_kinematics(rotated, [target]), joints, atol=1e-9)
        fk = forward_kinematics(rotated, joints)
        assert pose_distance(target, fk.solutions(0)).min() < 1e-8


# -- the angles where D(phi) = 0 -----------------------------------------------------------

def cramer_determinant(geometry, phi):
    """cross(R u2 - a2, R u3 - a3): the determinant of the linear step, up to 4."""
    a = geometry.base - geometry.base[0]
    u = geometry.platform - geometry.platform[0]
    c, s = math.cos(phi), math.sin(phi)
    v2 = (c * u[1, 0] - s * u[1, 1] - a[1, 0], s * u[1, 0] + c * u[1, 1] - a[1, 1])
    v3 = (c * u[2, 0] - s * u[2, 1] - a[2, 0], s * u[2, 0] + c * u[2, 1] - a[2, 1])
    return v2[0] * v3[1] - v2[1] * v3[0]


def cramer_zeros(geometry):
    """The angles where D(phi) = 0, by a scan and brentq."""
    grid = np.linspace(-math.pi, math.pi, 721)
    values = [cramer_determinant(geometry, t) for t in grid]
    return [brentq(lambda t: cramer_determinant(geometry, t), grid[k], grid[k + 1], xtol=1e-15)
            for k in range(720) if values[k] * values[k + 1] < 0]


def test_solutions_where_cramer_fails():
    """At D(phi) = 0 the two lines coincide and two poses share the angle."""
    zeros = cramer_zeros(G)
    assert len(zeros) >= 2
    rng = np.random.default_rng(12)
    for phi0 in zeros:
        for _ in range(5):
            pose = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), phi0])
            joints = inverse_kinematics(G, [pose])
            fk = forward_kinematics(G, joints)
            assert pose_distance(pose, fk.solutions(0)).min() < 1e-8
            # The other intersection of the common line with the leg-1 circle:
            # reflect B1 - A1 across the line's normal through A1.
            c, s = math.cos(phi0), math.sin(phi0)
            a2 = G.base[1] - G.base[0]
            u2 = G.platform[1] - G.platform[0]
            normal = np.array([c * u2[0] - s * u2[1], s * u2[0] + c * u2[1]]) - a2
            normal /= np.linalg.norm(normal)
            b1 = pose[:2] + [c * G.platform[0, 0] - s * G.platform[0, 1],
                             s * G.platform[0, 0] + c * G.platform[0, 1]] - G.base[0]
            tangent = np.array([-normal[1], normal[0]])
            other_b1 = b1 - 2 * (b1 @ tangent) * tangent
            rotated_p1 = [c * G.platform[0, 0] - s * G.platform[0, 1],
                          s * G.platform[0, 0] + c * G.platform[0, 1]]
            other = np.array([*(G.base[0] + other_b1 - rotated_p1), phi0])
            assert pose_distance(pose, other)[0, 0] > 1e-3
            np.testing.assert_allclose(inverse_kinematics(G, [other]), joints, atol=1e-8)
            assert pose_distance(other, fk.solutions(0)).min() < 1e-8
            assert fk.count[0] % 2 == 0


# -- near-singular and singular joint vectors -------------------------------------------------

def singular_crossing(rng):
    """A line in pose space across det A = 0, and the crossing found by bisection."""
    while True:
        start = workspace_poses(rng, G, 1)[0]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        ts = np.linspace(-1, 1, 41)
        values = det_a(G, start + ts[:, None] * direction)
        change = np.nonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0]
        if not len(change):
            continue
        lo, hi = ts[change[0]], ts[change[0] + 1]
        sign_lo = np.sign(values[change[0]])
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if np.sign(det_a(G, [start + mid * direction])[0]) == sign_lo:
                lo = mid
            else:
                hi = mid
        return start, direction, 0.5 * (lo + hi)


def test_near_singular_poses_are_recovered():
    rng = np.random.default_rng(13)
    for _ in range(10):
        start, direction, t0 = singular_crossing(rng)
        for offset in (1e-2, -1e-2, 1e-4, -1e-4, 1e-6, -1e-6):
            pose = start + (t0 + offset) * direction
            fk = forward_kinematics(G, inverse_kinematics(G, [pose]))
            # A simple root of a nearly double pair: its accuracy degrades like
            # eps / separation.
            assert pose_distance(pose, fk.solutions(0)).min() < max(1e-9, 1e-12 / abs(offset))
            assert fk.count[0] % 2 == 0 or abs(offset) < 1e-5


def test_singular_joint_vector_gives_the_double_root_once():
    rng = np.random.default_rng(14)
    for _ in range(10):
        start, direction, t0 = singular_crossing(rng)
        pose = start + t0 * direction
        assert abs(normalized_det_a(G, [pose])[0]) < 1e-9
        fk = forward_kinematics(G, inverse_kinematics(G, [pose]))
        distance = pose_distance(pose, fk.solutions(0))[0]
        close = distance < 1e-3
        assert close.sum() == 1                         # merged, once
        assert distance.min() < 1e-5
        assert abs(normalized_det_a(G, fk.solutions(0)[close])[0]) < 1e-5
        assert fk.count[0] % 2 == 1                     # the other roots are simple


# -- architecture singularities -----------------------------------------------------------------

def test_congruent_design_with_equal_legs_is_a_continuum():
    base = np.array([[0.0, 0.0], [15.91, 0.0], [0.0, 10.0]])
    geometry = Geometry(base, base, 1.0, 40.0)
    # Independently: the platform translated on the leg-1 circle keeps the legs equal.
    for angle in np.linspace(0, 2 * np.pi, 7):
        pose = [12 * math.cos(angle), 12 * math.sin(angle), 0.0]
        np.testing.assert_allclose(inverse_kinematics(geometry, [pose]), [[12, 12, 12]])
    with pytest.raises(ArchitectureSingularityError, match="continuum"):
        forward_kinematics(geometry, [[12.0, 12.0, 12.0]])
    assert issubclass(ArchitectureSingularityError, ValueError)
    # The same design with unequal legs has finitely many, valid, solutions.
    rng = np.random.default_rng(15)
    joints = rng.uniform(5, 30, (200, 3))
    fk = forward_kinematics(geometry, joints)
    valid = fk.valid
    np.testing.assert_allclose(inverse_kinematics(geometry, fk.poses[valid]),
                               np.repeat(joints, fk.count, axis=0), atol=1e-8)
    poses = workspace_poses(rng, geometry, 200)
    poses = poses[np.abs(normalized_det_a(geometry, poses)) > 1e-4]
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, poses))
    for i, pose in enumerate(poses):
        assert pose_distance(pose, fk.solutions(i)).min() < 1e-7


@pytest.mark.parametrize("ratio, complete", [(0.5, True), (2.0, True), (1.001, True),
                                             (1.0 + 1e-7, False)])
def test_similar_triangles_give_valid_solutions_or_the_error(ratio, complete):
    """Platform similar to the base: never garbage.

    At phi_0 every pose has its legs through the centre of similarity: a
    whole plane of singular poses, roots of high multiplicity of E.  Close
    to congruence (ratio 1 + 1e-7) the leg equations are a near continuum
    there and double precision cannot tell the poses apart: the solutions
    returned must still be solutions, but not every pose is recovered.
    """
    base = np.array([[0.0, 0.0], [15.91, 0.0], [0.0, 10.0]])
    turn = np.array([[0.0, -1.0], [1.0, 0.0]])
    geometry = Geometry(base, ratio * base @ turn.T, 0.5, 60.0)
    rng = np.random.default_rng(16)
    poses = np.column_stack([rng.uniform(-5, 5, (50, 2)), np.full(50, -np.pi / 2)])
    assert np.all(np.abs(normalized_det_a(geometry, poses)) < 1e-9)
    poses = np.concatenate([poses, workspace_poses(rng, geometry, 50)])
    joints = inverse_kinematics(geometry, poses)
    try:
        fk = forward_kinematics(geometry, joints)
    except ArchitectureSingularityError:
        return
    valid = fk.valid
    np.testing.assert_allclose(inverse_kinematics(geometry, fk.poses[valid]),
                               np.repeat(joints, fk.count, axis=0), atol=1e-8)
    regular = np.abs(normalized_det_a(geometry, poses)) > 1e-4
    for i, pose in enumerate(poses):
        if complete or regular[i]:
            assert pose_distance(pose, fk.solutions(i)).min() < (1e-4 if complete else 1e-7)


# -- the benchmark, as a smoke test ----------------------------------------------------------------

def test_benchmark_quick_run():
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_fk.py"
    spec = importlib.util.spec_from_file_location("bench_fk", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    figures = bench.main(["--quick", "--repeats", "1"])
    assert figures["n"] == 10_000 and figures["baseline_n"] == 200
    assert figures["baseline_solutions_found"] == 1.0
    assert figures["fast_solutions_confirmed"] == 1.0
    assert figures["count_agreement"] == 1.0
    assert figures["vectors_missing_a_solution"] == 0
    assert figures["odd_counts"] == 0
    assert figures["max_residual"] < 1e-9
    assert abs(sum(figures["solution_shares"].values()) - 1.0) < 1e-12
    assert figures["fast_us_per_vector"] > 0 and figures["baseline_us_per_vector"] > 0
