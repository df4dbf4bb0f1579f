"""Which regions standing for fewer sheets than their count are one sheet: probes made by hand.

The probes here are what :class:`octree_store.sheets.SiblingProbes` holds
(each FK solution's joint vector, that joint vector's component and the
solution's leaf), written out so that every case is known: the build's
own use is checked on the skew-rail 3-PRR at depth 8
(``tests/octree_store/test_correctness_targets.py``, ``prr_skew_at_8``).
"""
import numpy as np

from octree_store.analysis import RegionTable
from octree_store.sheets import SINGLE_SHEET_JOINTS, SiblingProbes, single_sheets

# Aspect 0: component 0 and component 1 have two solutions there, one region each; component 2 one solution and
# one region.  Aspect 1: component 0 has none.
COUNTS = np.array([[2, 0], [2, 0], [1, 0]])
REGIONS = RegionTable.of(np.array([0, 0, 0]), np.array([0, 1, 2]), np.array([1.0, 1.0, 1.0]), COUNTS)
# Leaf i carries region i; leaf 3 is a boundary leaf.
BASIC_REGION = np.array([0, 1, 2, -1])


def probes(solutions):
    """Probes of these (joint vector, its component, the solution's leaf) rows."""
    made = SiblingProbes.__new__(SiblingProbes)
    rows = np.array(solutions, dtype=np.int64).reshape(-1, 3)
    made.sample, made.joint_component, made.leaf = rows[:, 0], rows[:, 1], rows[:, 2]
    return made


def joint_vectors(first, n, component, leaves):
    """``n`` joint vectors numbered from ``first``, of ``component``, with one solution in each of ``leaves``."""
    return [(first + j, component, leaf) for j in range(n) for leaf in leaves]


def test_the_candidates_are_the_regions_alone_over_a_component_of_two():
    np.testing.assert_array_equal(REGIONS.several_sheets, [True, True, False])


def test_a_region_met_once_by_every_joint_vector_whose_sibling_is_hidden_is_one_sheet():
    n = SINGLE_SHEET_JOINTS
    made = probes(joint_vectors(0, n, 0, [0, 3]) + joint_vectors(n, n, 1, [1, 3]) + joint_vectors(2 * n, n, 2, [2]))
    np.testing.assert_array_equal(single_sheets(BASIC_REGION, REGIONS, made), [True, True, False])


def test_a_region_holding_both_solutions_of_one_joint_vector_is_not():
    n = SINGLE_SHEET_JOINTS
    # Component 1's last joint vector has both its solutions in region 1.
    made = probes(joint_vectors(0, n, 0, [0, 3]) + joint_vectors(n, n - 1, 1, [1, 3]) + [(2 * n, 1, 1), (2 * n, 1, 1)])
    np.testing.assert_array_equal(single_sheets(BASIC_REGION, REGIONS, made), [True, False, False])


def test_too_few_joint_vectors_or_another_components_prove_nothing():
    n = SINGLE_SHEET_JOINTS
    # Region 0 met by one joint vector too few; region 1 by joint vectors of component 2 (on the marked image of
    # its own, their solutions in region 1's leaves are a neighbouring component's) and of none (-1).
    made = probes(joint_vectors(0, n - 1, 0, [0, 3]) + joint_vectors(n, n, 2, [1]) + joint_vectors(2 * n, n, -1, [1]))
    np.testing.assert_array_equal(single_sheets(BASIC_REGION, REGIONS, made), [False, False, False])
