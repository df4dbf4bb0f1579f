"""The analysis's compiled cell tests and its cheaper classification, against direct computation."""
import numpy as np
import pytest

from kinematics import (WENGER_CHABLAT, forward_kinematics, inverse_kinematics, normalized_det_a,
                        sample_poses, within_limits)
from octree_store import _kernels as octree_kernels
from octree_store.workspace import (_CORNER_SIGNS, INSIDE, OUTSIDE, STRADDLE, WorkspaceRefinement,
                                    det_sign_over_cells)
from other_geometries import OBTUSE_BASE, SECOND


@pytest.fixture(scope="module", params=["second", "seed"])
def small_analysis(request):
    """The second geometry's and the seed's analysis at depth 5 (tests/conftest.py)."""
    return request.getfixturevalue(f"{request.param}_analysis_depth5")


def test_classification_reusing_fk_is_the_classification_solving_it(small_analysis):
    geometry = small_analysis.geometry
    poses = sample_poses(geometry, 3000, np.random.default_rng(31))
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, poses))
    solved = small_analysis.classify_arrays(poses)
    reused = small_analysis.classify_arrays(poses, fk=fk)
    for name, values in solved.items():
        np.testing.assert_array_equal(reused[name], values, err_msg=name)
    # Poses on boundary leaves took point labels, so the on-demand nearest leaves were used.
    assert solved["on_boundary"].any() and (solved["basic_region"][solved["on_boundary"]] >= 0).any()


def test_classification_does_not_depend_on_the_batch(small_analysis):
    """Which poses look up their nearest leaves depends on the batch; the labels must not."""
    geometry = small_analysis.geometry
    poses = sample_poses(geometry, 120, np.random.default_rng(32))
    batch = small_analysis.classify_arrays(poses)
    for i in range(len(poses)):
        one = small_analysis.classify_arrays(poses[i:i + 1])
        for name in ("component", "aspect", "basic_region", "on_boundary"):
            assert one[name][0] == batch[name][i], (name, i)


@pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND, OBTUSE_BASE], ids=["seed", "second", "third"])
def test_workspace_cells_are_classified_as_ik_on_a_fine_sample_says(geometry):
    """A cell called inside (outside) has every sampled pose inside (outside) the leg limits; det A signs hold."""
    workspace = WorkspaceRefinement(geometry, 5)
    tree, state = workspace.tree, workspace.state
    rng = np.random.default_rng(33)
    centres, half = tree.centers(), tree.half_sizes()
    points = centres[:, None] + (rng.random((len(centres), 20, 3)) * 2 - 1) * half[:, None]
    within = within_limits(geometry, inverse_kinematics(geometry, points.reshape(-1, 3))).reshape(-1, 20)
    assert within[state["workspace"] == INSIDE].all()
    assert not within[state["workspace"] == OUTSIDE].any()
    assert (state["workspace"] == STRADDLE).any()
    sign = det_sign_over_cells(geometry, centres, half)
    np.testing.assert_array_equal(sign, state["sign"])
    assert np.all(np.sign(normalized_det_a(geometry, centres))[sign != 0] == sign[sign != 0])


def test_kept_children_are_numpys_gather_of_the_kept_children():
    """The compiled pass builds the same floats, in the same order, as numpy's nonzero and gathers."""
    rng = np.random.default_rng(5)
    centres = rng.normal(scale=10.0, size=(500, 3))
    half = rng.uniform(0.001, 1.0, (500, 3))
    keep = rng.random((500, 8)) < 0.4
    children, child_half = octree_kernels.kept_children(centres, half, keep, _CORNER_SIGNS)
    cell, child = np.nonzero(keep)
    np.testing.assert_array_equal(child_half, half[cell] / 2)
    np.testing.assert_array_equal(children, centres[cell] + _CORNER_SIGNS[child] * (half[cell] / 2))
    empty = octree_kernels.kept_children(centres, half, np.zeros((500, 8), bool), _CORNER_SIGNS)
    assert empty[0].shape == empty[1].shape == (0, 3)
