"""The joint space of the 3-PRR and the 3-RRR: a crank's axis wraps, cells out of reach have no image."""
import itertools

import numpy as np
import pytest

from kinematics import solution_counts
from octree_store.build import _refined_workspace
from octree_store.joint_space import _boxes_touching, mark_boxes, touched_voxels
from other_geometries import PRR_EXAMPLE, RRR_EXAMPLE, RRR_LIMITED


def _brute_marked(geometry, depth, lower, upper):
    """Voxels touched by boxes, each box also shifted by a period either way on an angle's axis (a crank's,
    turning freely or within limits)."""
    low, high = geometry.joint_box()
    n = 2**depth
    size = (high - low) / n
    edges = low + np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1) * size
    marked = np.zeros((n,) * 3, bool)
    periods = geometry.joint_periods
    shifts = [(-1, 0, 1) if np.isfinite(period) else (0,) for period in periods]
    for lo, hi in zip(lower, upper):
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            continue
        for shift in itertools.product(*shifts):
            offset = np.where(np.isfinite(periods), np.array(shift) * periods, 0.0)
            a, b = lo + offset, hi + offset
            marked |= np.all((edges + size >= a) & (edges <= b), axis=-1)
    return marked


def test_a_box_across_a_cranks_seam_marks_both_sides():
    lower = np.array([[3.0, -0.3, 0.2], [-1.0, 2.9, -3.3], [0.05, 0.03, 0.02]])
    upper = np.array([[3.5, 0.3, 0.4], [-0.8, 3.4, -2.9], [7.0, 0.13, 0.12]])
    depth = 4
    marked = mark_boxes(RRR_EXAMPLE, depth, lower, upper)
    np.testing.assert_array_equal(marked, _brute_marked(RRR_EXAMPLE, depth, lower, upper))
    # The first box runs past +pi on axis 0: the voxels at -pi are marked too.
    assert marked[0].any() and marked[-1].any()
    assert _boxes_touching(RRR_EXAMPLE, depth, marked, lower, upper).all()
    keys = np.ravel_multi_index(np.nonzero(marked), (2**depth,) * 3)
    touched, touching = touched_voxels(RRR_EXAMPLE, depth, lower, upper, keys)
    assert touched.all() and touching.all()


def test_a_cell_out_of_a_legs_reach_marks_nothing():
    lower = np.array([[1.0, np.nan, 2.0], [4.0, 4.0, 4.0]])
    upper = np.array([[2.0, np.nan, 3.0], [5.0, 5.0, 5.0]])
    marked = mark_boxes(PRR_EXAMPLE, 3, lower, upper)
    np.testing.assert_array_equal(marked, mark_boxes(PRR_EXAMPLE, 3, lower[1:], upper[1:]))
    assert not _boxes_touching(PRR_EXAMPLE, 3, marked, lower, upper)[0]


def test_a_cell_across_a_limited_cranks_lower_limit_marks_the_voxels_above_it():
    # The inverse kinematics puts a crank's angles in [low, low + 2 pi): the bounds of a cell that straddles the
    # lower limit start just below low + 2 pi, and their part past it is the part within the limits.
    low, high = RRR_LIMITED.joint_box()
    lower = np.array([[low[0] + 2 * np.pi - 0.05, 0.03, -0.97]])
    upper = np.array([[low[0] + 2 * np.pi + 0.05, 0.13, -0.91]])
    depth = 5
    marked = mark_boxes(RRR_LIMITED, depth, lower, upper)
    assert marked[0].any() and not marked[1:].any()
    np.testing.assert_array_equal(marked, _brute_marked(RRR_LIMITED, depth, lower, upper))


@pytest.mark.parametrize("geometry", [RRR_EXAMPLE, RRR_LIMITED], ids=["full_turns", "limited"])
def test_random_boxes_across_the_seams_mark_touch_and_are_found_as_by_brute_force(geometry):
    """Boxes of every width (up to past a full turn) anywhere about the cranks' angles, some with NaN bounds:
    the compiled pieces at the seams mark, touch and find the voxels the shifted boxes cover."""
    rng = np.random.default_rng(4)
    depth, n = 3, 8
    low, high = geometry.joint_box()
    period = geometry.joint_periods
    # Within a period either way, as the brute force shifts them; a tenth wider than a turn.
    lower = rng.uniform(low - period / 2, low + period, (300, 3))
    upper = lower + rng.uniform(0, 1, (300, 3)) ** 3 * 0.9 * period
    full = rng.random((300, 3)) < 0.05
    lower[full] = rng.uniform(low, low + 0.9 * period, (300, 3))[full]
    upper[full] = lower[full] + 1.05 * period[np.nonzero(full)[1]]
    lower[rng.random(300) < 0.1, 1] = np.nan
    each = np.array([_brute_marked(geometry, depth, lower[[box]], upper[[box]]) for box in range(300)])
    np.testing.assert_array_equal(mark_boxes(geometry, depth, lower, upper), each.any(axis=0))
    keys = np.sort(rng.choice(n**3, 60, replace=False))
    chosen = np.zeros(n**3, bool)
    chosen[keys] = True
    chosen = chosen.reshape((n,) * 3)
    touched, touching = touched_voxels(geometry, depth, lower, upper, keys)
    np.testing.assert_array_equal(touched, each.any(axis=0).reshape(-1)[keys])
    np.testing.assert_array_equal(touching, (each & chosen).any(axis=(1, 2, 3)))
    np.testing.assert_array_equal(_boxes_touching(geometry, depth, chosen, lower, upper), touching)


def test_every_joint_vector_off_the_marked_set_lies_in_a_component_of_its_fk_count_with_limited_cranks():
    # Independent of the construction: uniform joint vectors, FK counts from the solver. The image of the cells
    # across a crank's lower limit once fell above the box, and a component of no solution took in a twentieth
    # of it where there are one or two (25 549 of 400 000 joint vectors at depth 7).
    geometry = RRR_LIMITED
    _, space = _refined_workspace(geometry, 6, np.random.default_rng(0), lambda fraction, stage: None)
    low, high = geometry.joint_box()
    joints = low + np.random.default_rng(6).random((100_000, 3)) * (high - low)
    component = space.component_of(joints)
    labelled = component >= 0
    assert labelled.mean() > 0.8
    np.testing.assert_array_equal(space.solutions[component[labelled]], solution_counts(geometry, joints[labelled]))
