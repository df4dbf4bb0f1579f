"""Property tests: random geometries and poses, angle wrapping, serialisation, bad input."""
import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kinematics import (ArchitectureSingularityError, Geometry, forward_kinematics,
                        inverse_kinematics, normalized_det_a, wrap_angle)

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

coordinate = st.floats(-20, 20, allow_nan=False, allow_infinity=False)
point = st.tuples(coordinate, coordinate)


def area_ratio(points):
    """Twice the area over the squared longest side: 0 for a segment."""
    (ax, ay), (bx, by), (cx, cy) = points
    area = abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))
    longest = max(math.dist(p, q) for p, q in ((points[0], points[1]), (points[1], points[2]),
                                                (points[2], points[0])))
    return area / longest**2 if longest > 1e-3 else 0.0


triangle = st.tuples(point, point, point).filter(lambda t: area_ratio(t) > 0.05)


@st.composite
def geometry_and_pose(draw):
    base = draw(triangle)
    platform = draw(triangle)
    geometry = Geometry(base, platform, 0.1, 100.0)
    pose = (draw(coordinate), draw(coordinate), draw(st.floats(-math.pi, math.pi)))
    return geometry, np.array(pose)


def pose_distance(pose, solutions, length):
    delta = solutions - pose
    delta[:, 2] = np.angle(np.exp(1j * delta[:, 2])) * length
    return np.linalg.norm(delta, axis=1)


@SETTINGS
@given(geometry_and_pose())
def test_fk_of_ik_contains_the_pose(case):
    geometry, pose = case
    joints = inverse_kinematics(geometry, [pose])
    size = max(np.abs(geometry.base).max(), np.abs(geometry.platform).max(), 1.0)
    assume(joints.min() > 1e-3 * size)
    assume(abs(normalized_det_a(geometry, [pose])[0]) > 1e-3)
    try:
        fk = forward_kinematics(geometry, joints)
    except ArchitectureSingularityError:
        # Only a design congruent to its base, with equal legs, is a continuum.
        assume(False)
    solutions = fk.solutions(0)
    assert len(solutions) > 0
    length = geometry.characteristic_length
    assert pose_distance(pose, solutions, length).min() < 1e-6 * max(size, 1.0)
    # Every solution is one, by its own leg lengths.
    np.testing.assert_allclose(inverse_kinematics(geometry, solutions),
                               np.repeat(joints, len(solutions), axis=0),
                               atol=1e-8 * max(size, joints.max()))
    assert len(solutions) <= 6


@SETTINGS
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_range_and_idempotence(angle):
    wrapped = float(wrap_angle(angle))
    assert -math.pi <= wrapped < math.pi
    assert float(wrap_angle(wrapped)) == wrapped
    # The same angle: the difference is a multiple of 2 pi (to rounding).
    turns = (angle - wrapped) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9 * max(1.0, abs(angle))


@SETTINGS
@given(st.lists(st.floats(-50, 50, allow_nan=False), min_size=1, max_size=20))
def test_wrap_angle_keeps_angles_in_range(angles):
    values = np.array(angles)
    inside = (values >= -math.pi) & (values < math.pi)
    np.testing.assert_array_equal(wrap_angle(values)[inside], values[inside])


@SETTINGS
@given(triangle, triangle, st.floats(0.1, 10), st.floats(0.1, 50))
def test_geometry_round_trip(base, platform, rho_min, extra):
    geometry = Geometry(base, platform, rho_min, rho_min + extra)
    again = Geometry.from_dict(geometry.to_dict())
    assert again == geometry
    for name in ("base", "platform", "rho_min", "rho_max"):
        np.testing.assert_array_equal(getattr(again, name), getattr(geometry, name))
    sides = [math.dist(platform[0], platform[1]), math.dist(platform[1], platform[2]),
             math.dist(platform[2], platform[0])]
    from_sides = Geometry.from_dict({"base": base, "platform_sides": sides,
                                     "rho_min": rho_min, "rho_max": rho_min + extra})
    # Same triangle up to a rigid motion: the side lengths agree.
    p = from_sides.platform
    np.testing.assert_allclose([math.dist(p[0], p[1]), math.dist(p[1], p[2]),
                                math.dist(p[2], p[0])], sides, rtol=1e-9, atol=1e-9)


junk = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5), st.lists(st.floats(allow_nan=True), max_size=4),
    st.lists(st.lists(st.one_of(st.floats(allow_nan=True), st.text(max_size=2)), max_size=3),
             max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.complex_numbers(allow_nan=False, allow_infinity=False),
)
fields = st.sampled_from(["base", "platform", "platform_sides", "rho_min", "rho_max", "colour"])


SEED = {"base": [[0, 0], [15.91, 0], [0, 10]], "platform_sides": [17.04, 16.54, 20.84],
        "rho_min": 10, "rho_max": 32}


def only_value_error(function, *args):
    """Run; any exception must be a ValueError with a message."""
    try:
        with np.errstate(all="ignore"):  # huge finite values may overflow
            function(*args)
    except ValueError as error:
        assert str(error)


@SETTINGS
@given(st.dictionaries(fields, junk, max_size=6))
def test_invalid_geometry_raises_value_error_only(data):
    only_value_error(Geometry.from_dict, data)


@SETTINGS
@given(st.dictionaries(fields, junk, max_size=3))
def test_corrupting_a_valid_geometry_raises_value_error_only(changes):
    only_value_error(Geometry.from_dict, {**SEED, **changes})


@SETTINGS
@given(junk)
def test_invalid_poses_and_joints_raise_value_error_only(value):
    geometry = Geometry.from_dict(SEED)
    for function in (inverse_kinematics, forward_kinematics, normalized_det_a):
        only_value_error(function, geometry, value)
