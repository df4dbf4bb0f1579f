"""Geometry model: the seed constant, construction, validation, serialisation."""
import math
import pickle

import numpy as np
import pytest

from kinematics import (SEED_NAME, WENGER_CHABLAT, Geometry, GeometryError, inverse_kinematics,
                        platform_from_sides, within_limits, wrap_angle)

BASE = [[0.0, 0.0], [15.91, 0.0], [0.0, 10.0]]
SIDES = [17.04, 16.54, 20.84]


def valid(**changes):
    data = {"base": BASE, "platform_sides": SIDES, "rho_min": 10.0, "rho_max": 32.0}
    data.update(changes)
    return {k: v for k, v in data.items() if v is not None}


def side_lengths(points):
    """|P1P2|, |P2P3|, |P3P1| with plain math, point by point."""
    (x1, y1), (x2, y2), (x3, y3) = points
    return [math.hypot(x2 - x1, y2 - y1), math.hypot(x3 - x2, y3 - y2),
            math.hypot(x1 - x3, y1 - y3)]


# -- the seed constant ------------------------------------------------------

def test_seed_constant_matches_the_paper():
    assert SEED_NAME == "wenger-chablat"
    np.testing.assert_array_equal(WENGER_CHABLAT.base, BASE)
    np.testing.assert_allclose(side_lengths(WENGER_CHABLAT.platform), SIDES, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(WENGER_CHABLAT.rho_min, [10.0] * 3)
    np.testing.assert_array_equal(WENGER_CHABLAT.rho_max, [32.0] * 3)


def test_platform_frame_convention():
    """B1 at the origin, B2 on +x, B3 above the x axis."""
    p = WENGER_CHABLAT.platform
    np.testing.assert_array_equal(p[0], [0.0, 0.0])
    assert p[1, 1] == 0.0 and p[1, 0] == pytest.approx(17.04)
    assert p[2, 1] > 0.0


def test_platform_from_sides_by_the_law_of_cosines():
    points = platform_from_sides([3.0, 4.0, 5.0])
    # |B1B2| = 3, |B2B3| = 4, |B3B1| = 5: a right angle at B2 = (3, 0).
    np.testing.assert_allclose(points, [[0, 0], [3, 0], [3, 4]], atol=1e-12)
    np.testing.assert_allclose(side_lengths(points), [3, 4, 5], atol=1e-12)


def test_arrays_are_read_only():
    with pytest.raises(ValueError):
        WENGER_CHABLAT.base[0, 0] = 1.0


# -- serialisation, equality -------------------------------------------------

def test_round_trip_through_dict():
    again = Geometry.from_dict(WENGER_CHABLAT.to_dict())
    assert again == WENGER_CHABLAT
    assert hash(again) == hash(WENGER_CHABLAT)
    np.testing.assert_array_equal(again.platform, WENGER_CHABLAT.platform)
    assert again.fingerprint() == WENGER_CHABLAT.fingerprint()


def test_per_leg_limits_and_points_form():
    geometry = Geometry.from_dict({"base": BASE, "platform": [[0, 0], [2, 0], [0, 2]],
                                   "rho_min": [1, 2, 3], "rho_max": [4, 5, 6]})
    np.testing.assert_array_equal(geometry.rho_min, [1, 2, 3])
    np.testing.assert_array_equal(geometry.rho_max, [4, 5, 6])
    assert geometry != WENGER_CHABLAT


def test_characteristic_length_and_radii():
    p = np.asarray(WENGER_CHABLAT.platform)
    centroid = p.mean(axis=0)
    expected = np.mean([math.hypot(*(q - centroid)) for q in p])
    assert WENGER_CHABLAT.characteristic_length == pytest.approx(expected)
    np.testing.assert_allclose(WENGER_CHABLAT.platform_radii, [math.hypot(*q) for q in p])


def test_position_box_contains_every_reachable_origin():
    rng = np.random.default_rng(1)
    lower, upper = WENGER_CHABLAT.position_box()
    poses = np.column_stack([rng.uniform(-60, 60, (20000, 2)), rng.uniform(-np.pi, np.pi, 20000)])
    inside = within_limits(WENGER_CHABLAT, inverse_kinematics(WENGER_CHABLAT, poses))
    assert inside.sum() > 100
    assert np.all(poses[inside, :2] >= lower) and np.all(poses[inside, :2] <= upper)


# -- wrap_angle ---------------------------------------------------------------

@pytest.mark.parametrize("angle, expected", [
    (0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi, -math.pi),
    (2 * math.pi + 0.5, 0.5), (-0.5 - 4 * math.pi, -0.5),
])
def test_wrap_angle_values(angle, expected):
    assert float(wrap_angle(angle)) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_edges_of_the_range():
    just_below = np.nextafter(-math.pi, -math.inf)
    just_inside = np.nextafter(math.pi, 0.0)
    assert -math.pi <= wrap_angle(just_below) < math.pi
    assert wrap_angle(just_inside) == just_inside
    values = np.array([just_below, -math.pi, just_inside, math.pi])
    wrapped = wrap_angle(values)
    assert wrapped.shape == (4,) and np.all((wrapped >= -math.pi) & (wrapped < math.pi))


# -- validation -----------------------------------------------------------------

@pytest.mark.parametrize("data, message", [
    (valid(base=[[0, 0], [1, 1], [2, 2]]), "collinear"),
    (valid(base=[[0, 0], [0, 0], [1, 1]]), "collinear"),
    (valid(platform_sides=None, platform=[[0, 0], [1, 0], [2, 0]]), "degenerate"),
    (valid(platform_sides=[1, 2, 3]), "triangle inequality"),
    (valid(platform_sides=[1, 1, 5]), "triangle inequality"),
    (valid(platform_sides=[0, 1, 1]), "positive"),
    (valid(platform_sides=[-1, 1, 1]), "positive"),
    (valid(base=[[0, 0], [float("nan"), 0], [0, 1]]), "finite"),
    (valid(base=[[0, 0], [float("inf"), 0], [0, 1]]), "finite"),
    (valid(platform_sides=[1, float("nan"), 1]), "finite"),
    (valid(rho_min=float("nan")), "finite"),
    (valid(rho_max=float("inf")), "finite"),
    (valid(rho_min=32.0), "smaller"),
    (valid(rho_min=40.0), "smaller"),
    (valid(rho_min=[10, 33, 10]), "smaller"),
    (valid(rho_min=0.0), "positive"),
    (valid(rho_min=-1.0), "positive"),
    (valid(rho_min=None), "rho_min is required"),
    (valid(rho_max=None), "rho_max is required"),
    (valid(base=[[0, 0], [1, 0]]), "base must have shape"),
    (valid(base=[0, 1, 2, 3, 4, 5]), "base must have shape"),
    (valid(platform_sides=[1, 1]), "platform_sides must have shape"),
    (valid(platform_sides=None, platform=[[0, 0, 0], [1, 0, 0], [0, 1, 0]]), "platform must have shape"),
    (valid(rho_min=[1, 2]), "rho_min must have shape"),
    (valid(base="abc"), "base must be numeric"),
    (valid(base=[[0, 0], [1, "x"], [0, 1]]), "base must be numeric"),
    (valid(rho_min={"a": 1}), "rho_min must be a number"),
    (valid(rho_max="many"), "rho_max must be a number"),
    (valid(colour="red"), "unknown geometry field"),
    (valid(platform=[[0, 0], [1, 0], [0, 1]]), "exactly one of platform and platform_sides"),
    (valid(platform_sides=None), "exactly one of platform and platform_sides"),
    ({"platform_sides": SIDES, "rho_min": 1, "rho_max": 2}, "base is required"),
])
def test_bad_geometry_raises_value_error(data, message):
    with pytest.raises(ValueError, match=message):
        Geometry.from_dict(data)


def test_geometry_must_be_a_mapping():
    with pytest.raises(ValueError, match="object"):
        Geometry.from_dict([1, 2, 3])


def test_constructor_validates_too():
    with pytest.raises(ValueError, match="collinear"):
        Geometry([[0, 0], [1, 0], [2, 0]], [[0, 0], [1, 0], [0, 1]], 1.0, 2.0)
    with pytest.raises(ValueError, match="smaller"):
        Geometry(BASE, [[0, 0], [1, 0], [0, 1]], 3.0, 2.0)


def test_no_reachable_position_is_reported():
    far = Geometry([[0, 0], [1000, 0], [0, 1000]], [[0, 0], [1, 0], [0, 1]], 1.0, 2.0)
    with pytest.raises(ValueError, match="no reachable position"):
        far.position_box()


@pytest.mark.parametrize("data, field", [
    (valid(base=[[0, 0], [1, 1], [2, 2]]), "base"),
    (valid(platform_sides=None, platform=[[0, 0], [1, 0], [2, 0]]), "platform"),
    (valid(platform_sides=[1, 2, 3]), "platform_sides"),
    (valid(rho_min=float("nan")), "rho_min"),
    (valid(rho_max=float("inf")), "rho_max"),
    (valid(rho_min=40.0), "rho_min"),
    (valid(rho_max=None), "rho_max"),
    (valid(platform_sides=None), "platform"),
    ({"platform_sides": SIDES, "rho_min": 1, "rho_max": 2}, "base"),
    (valid(colour="red"), None),
])
def test_a_geometry_error_names_its_field(data, field):
    with pytest.raises(GeometryError) as raised:
        Geometry.from_dict(data)
    assert raised.value.field == field and isinstance(raised.value, ValueError)


def test_a_geometry_error_survives_pickling():
    far = Geometry([[0, 0], [1000, 0], [0, 1000]], [[0, 0], [1, 0], [0, 1]], 1.0, 2.0)
    with pytest.raises(GeometryError) as raised:
        far.position_box()
    again = pickle.loads(pickle.dumps(raised.value))
    assert (type(again), again.field, str(again)) == (GeometryError, "rho_max", str(raised.value))
