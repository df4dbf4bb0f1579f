"""Geometries with several aspects of one sign of det A: the 3-PRR example's four det A > 0 pockets.

Two rules used to take the first aspect of a sign, or a leaf region's count in one aspect, for the
whole story, and fail where a sign has several aspects:

- a solution off the aspects' leaves took the largest aspect of its sign, so a basic component over
  one pocket seemed to hold solutions of another (the aspect counts of two pockets were then 0 on
  every component, and their regions fragments in no domain);
- a leaf region named a joint vector's component when the solution's count fitted its own aspect,
  even where the component lacked a solution of another aspect (a 1-solution component for a
  joint vector of 2), so 28 % of the solutions in one pocket got no region.

Each test checks against FK directly: the counts of sampled joint vectors, and the forward
kinematics of uniform joint vectors.
"""
import numpy as np
import pytest

from kinematics import forward_kinematics
from octree_store import DEFAULT_DEPTH
from octree_store.classify import _leaf_regions, _solutions, joint_components, kept_leaf_labels, solution_aspects
from octree_store.growth import NearestAspectLeaves, aspect_of_solutions
from octree_store.sampling import points_in_leaves, sample_per_group

from other_geometries import PRR_EXAMPLE

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def prr_analysis(shared_analysis):
    analysis = shared_analysis(PRR_EXAMPLE, DEFAULT_DEPTH)
    # The example's point: four aspects of det A > 0 beside one of det A < 0.
    assert sorted(a.det_sign for a in analysis.summary.aspects) == [-1, 1, 1, 1, 1]
    return analysis


def _per_aspect_counts(analysis, nearest, samples=200, seed=3):
    """FK solutions of each aspect at joint vectors sampled in each basic component: (c, samples, a) and (c,)."""
    space, geometry = analysis.joint_space, analysis.geometry
    rng = np.random.default_rng(seed)
    leaves = np.flatnonzero(space.component >= 0)
    chosen = leaves[sample_per_group(space.component[leaves], space.tree.volumes()[leaves], samples, rng)]
    joints = points_in_leaves(space.tree, chosen, rng)
    fk = forward_kinematics(geometry, joints)
    aspect = np.full(fk.valid.shape, -1)
    aspect[fk.valid] = aspect_of_solutions(analysis.tree, analysis.labels.aspect, analysis.aspect_signs,
                                           fk.poses[fk.valid], fk.det_a[fk.valid], nearest)
    per_aspect = np.stack([(aspect == a).sum(axis=1) for a in range(len(analysis.aspect_signs))], axis=1)
    return space.component[chosen], per_aspect


def test_the_solutions_off_the_aspects_leaves_keep_each_basic_component_in_its_own_aspects(prr_analysis):
    """A basic component's FK count in each aspect is one number: the sampled joint vectors agree on it."""
    analysis = prr_analysis
    nearest = NearestAspectLeaves(analysis.tree, analysis.labels.aspect, analysis.aspect_signs,
                                  analysis.geometry.characteristic_length)
    component, per_aspect = _per_aspect_counts(analysis, nearest)
    agree = (per_aspect == analysis.aspect_counts[component]).all(axis=1)
    for c in range(analysis.joint_space.n_components):
        assert agree[component == c].mean() >= 0.95, c
    # The largest aspect of the sign standing for every unlabelled solution splits components across pockets.
    component, per_aspect = _per_aspect_counts(analysis, None)
    majority = np.array([np.unique(per_aspect[component == c], axis=0, return_counts=True)[1].max()
                         / (component == c).sum() for c in range(analysis.joint_space.n_components)])
    assert majority.min() < 0.9


def test_the_component_named_for_a_joint_vector_has_its_fk_count(prr_analysis):
    """Uniform joint vectors: every basic component the classification names has the joint vector's FK count,
    and almost every FK solution in a thin det A > 0 pocket gets a region."""
    analysis = prr_analysis
    geometry = analysis.geometry
    rng = np.random.default_rng(5)
    low, high = geometry.joint_box()
    joints = low + rng.random((20000, 3)) * (high - low)
    fk = forward_kinematics(geometry, joints)
    row, slot = np.nonzero(fk.valid)
    poses = fk.poses[row, slot]
    solutions = _solutions(analysis, poses, fk.take(row))
    aspect = solution_aspects(analysis, solutions)
    n = ((aspect[:, :, None] == aspect[:, None, :]) & (aspect[:, None, :] >= 0)).sum(axis=2)
    leaf_regions = _leaf_regions(analysis, solutions, aspect, n)
    named = joint_components(analysis, aspect, leaf_regions, joints[row], fk.count[row])
    assert (named >= 0).mean() > 0.9
    assert np.all(analysis.joint_space.solutions[named[named >= 0]] == fk.count[row][named >= 0])
    # A leaf label is kept over the named component only, so over one of the joint vector's FK count; where
    # none is named (here as if none were, for every joint vector), no solution keeps its leaf's label.
    keep = kept_leaf_labels(analysis, leaf_regions, named)
    assert keep.any() and np.all(leaf_regions.component[keep] == np.broadcast_to(named[:, None], keep.shape)[keep])
    assert leaf_regions.count_fits.any() and not kept_leaf_labels(analysis, leaf_regions, np.full_like(named, -1)).any()
    classified = analysis.classify_arrays(poses, fk=fk.take(row))
    region = classified["basic_region"]
    labelled = region >= 0
    component = analysis.regions.basic_component[np.maximum(region, 0)]
    wrong = labelled & (analysis.joint_space.solutions[component] != fk.count[row])
    # A leaf label is the region of the leaf's centre and corners, not a rigorous box: a leaf over the
    # marked image's edge holds a few poses of the count beyond it (6 of 7 230 here), never off the image.
    assert wrong.sum() <= 1e-3 * labelled.sum()
    assert np.all(analysis.joint_space.component_of(joints[row][wrong]) < 0)
    for pocket in np.flatnonzero(analysis.aspect_signs == 1):
        mine = classified["aspect"] == pocket
        assert mine.sum() > 50
        assert labelled[mine].mean() >= 0.97, pocket
