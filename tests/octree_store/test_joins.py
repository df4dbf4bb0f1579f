"""Basic components that the marked image cut apart, joined again by paths the FK solutions follow.

The positive cases cut a true component with a slab of marked leaves where
no singular image lies (the marking's failure the joins exist for); the
negative ones are components that folds tell apart, which must stay apart.
"""
import numpy as np
import pytest

from kinematics import solution_counts
from octree_store import DEFAULT_DEPTH
from octree_store.joins import joined_components
from octree_store.labels import label_components

from other_geometries import PRR_EXAMPLE, SECOND

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def spaces(request, shared_analysis):
    """The joint space of each geometry's analysis at the default depth, with its face adjacency."""
    def space(name):
        analysis = (request.getfixturevalue("seed_analysis_depth7") if name == "seed"
                    else shared_analysis({"second": SECOND, "prr_example": PRR_EXAMPLE}[name], DEFAULT_DEPTH))
        joint_space = analysis.joint_space
        return analysis.geometry, joint_space, joint_space.tree.face_adjacency()[0]
    return space


@pytest.mark.parametrize("name", ["seed", "second", "prr_example"])
def test_components_that_folds_tell_apart_stay_apart(spaces, name):
    """The seed's four 4-solution components, the second geometry's two 2-solution ones, the 3-PRR's own."""
    geometry, space, pairs = spaces(name)
    counts, repeated = np.unique(space.solutions[space.solutions > 0], return_counts=True)
    assert name == "prr_example" or repeated.max() >= 2
    component, renumbered = joined_components(geometry, space.tree, space.component, space.solutions,
                                              image_faces(space.component, pairs), space.depth)
    np.testing.assert_array_equal(renumbered, np.arange(space.n_components))
    np.testing.assert_array_equal(component, space.component)


def image_faces(component, pairs):
    """The face pairs with one leaf on the marked image (component -1)."""
    marked = component < 0
    return pairs[marked[pairs[:, 0]] != marked[pairs[:, 1]]]


def cut(space, pairs, rng):
    """The joint space's largest component of a positive count cut in pieces by a slab of marked leaves.

    The slab is two voxels thick, across the component's longest axis at a random place of its middle
    half; the pieces get new numbers after the others.

    Returns
    -------
    component : array of int, shape (m,)
    solutions : array of int, shape (c + p - 1,)
    pieces : list of int
        The numbers of the pieces (the component's own first).
    """
    volumes = space.unmarked_volumes()
    largest = int(np.argmax(np.where(space.solutions > 0, volumes, -1.0)))
    leaves = np.flatnonzero(space.component == largest)
    centres = space.tree.centers(leaves)
    low, high = space.geometry.joint_box()
    spread = (np.quantile(centres, 0.75, axis=0) - np.quantile(centres, 0.25, axis=0)) / (high - low)
    axis = int(np.argmax(spread))
    middle = np.quantile(centres[:, axis], rng.uniform(0.3, 0.7))
    voxel = (high - low)[axis] / 2**space.depth
    component = space.component.copy()
    component[leaves[np.abs(centres[:, axis] - middle) < voxel]] = -1
    piece = label_components(space.tree.n_leaves, pairs, mask=component == largest)
    numbers = np.unique(piece[piece >= 0])
    assert len(numbers) >= 2, "the slab does not cut the component"
    new = {int(p): (largest if k == 0 else space.n_components + k - 1) for k, p in enumerate(numbers)}
    for p, number in new.items():
        component[piece == p] = number
    solutions = np.concatenate([space.solutions, np.full(len(numbers) - 1, space.solutions[largest])])
    return component, solutions, sorted(new.values())


@pytest.mark.parametrize("name", ["seed", "second", "prr_example"])
def test_a_component_cut_by_marked_leaves_is_joined_again(spaces, name):
    geometry, space, pairs = spaces(name)
    rng = np.random.default_rng(31)
    component, solutions, pieces = cut(space, pairs, rng)
    # The slab holds no singular image: the FK count across it is the component's.
    slab = np.flatnonzero((component < 0) & (space.component >= 0))
    assert np.all(solution_counts(geometry, space.tree.centers(slab[:: max(1, len(slab) // 500)]))
                  == solutions[pieces[0]])
    joined, renumbered = joined_components(geometry, space.tree, component, solutions, image_faces(component, pairs),
                                           space.depth)
    # Every piece back under the component's own number, the other components as they were.
    assert set(renumbered[pieces].tolist()) == {pieces[0]}
    kept = component >= 0
    np.testing.assert_array_equal(joined[kept], space.component[kept])
    np.testing.assert_array_equal(joined[~kept], -1)
