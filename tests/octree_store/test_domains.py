"""Uniqueness domains as maximal connected transversals, against a brute-force oracle."""
import itertools

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from octree_store.domains import uniqueness_domains


def _connected(nodes, glue):
    nodes = sorted(nodes)
    index = {n: i for i, n in enumerate(nodes)}
    edges = [(index[a], index[b]) for a, b in glue if a in index and b in index]
    if not edges:
        return len(nodes) == 1
    rows, cols = zip(*edges)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(nodes),) * 2)
    return connected_components(graph, directed=False)[0] == 1


def _oracle(aspect, component, glue, sheet, partial):
    """Every subset of the eligible regions of an aspect with distinct components, connected, and
    contained in no larger such subset."""
    found = set()
    for a in np.unique(aspect):
        eligible = [r for r in range(len(aspect)) if aspect[r] == a and sheet[r] and not partial[r]]
        optional = [r for r in range(len(aspect)) if aspect[r] == a and sheet[r] and partial[r]]
        candidates = [frozenset(choice) for size in range(1, len(eligible) + 1)
                      for choice in itertools.combinations(eligible, size)
                      if len({component[r] for r in choice}) == size and _connected(choice, glue)]
        for choice in candidates:
            if any(choice < other for other in candidates):
                continue
            attached = {r for r in optional if any({r, c} == set(e) for e in glue for c in choice)}
            found.add(choice | attached)
    return found


@pytest.mark.parametrize("seed", range(20))
def test_domains_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 10))
    aspect = rng.integers(0, 2, n)
    component = rng.integers(0, 3, n)
    sheet = rng.random(n) < 0.85
    partial = rng.random(n) < 0.2
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.4], np.int64)
    glue = pairs.reshape(-1, 2)
    domains = uniqueness_domains(aspect, component, glue, sheet=sheet, partial=partial)
    got = [frozenset(np.nonzero(row)[0].tolist()) for row in domains.membership]
    expected = _oracle(aspect, component, [tuple(e) for e in glue.tolist()], sheet, partial)
    assert set(got) == expected
    assert len(got) == len(expected)
    for row, a in zip(domains.membership, domains.aspect):
        assert set(aspect[row]) == {a}
    assert got == _in_product_order(expected, aspect, component, sheet, partial)


def _in_product_order(domains, aspect, component, sheet, partial):
    """The domains by aspect, each aspect's in the order of itertools.product over its components' regions
    (none first): the order their ids have always had."""
    ordered = []
    for a in np.unique(aspect):
        eligible = [r for r in range(len(aspect)) if aspect[r] == a and sheet[r] and not partial[r]]
        groups = [[None] + [r for r in eligible if component[r] == c] for c in sorted({component[r] for r in eligible})]
        for choice in itertools.product(*groups):
            chosen = {r for r in choice if r is not None}
            ordered += [d for d in domains if chosen and d & set(eligible) == chosen]
    return ordered


def test_an_aspect_of_many_components_has_its_domains():
    # The crank-limited 3-RRR's det A < 0 aspect, in shape: 16 components, two regions over three of them,
    # so that the product of the choices (2**13 * 3**3 = 221 184) exceeds the cap an enumeration of it had.
    # Regions 0-15 form a glued chain, one per component; 16-18 are second regions over components 3, 7
    # and 11, glued to the chain's neighbours of their component's region.
    component = np.array(list(range(16)) + [3, 7, 11])
    aspect = np.zeros(19, np.int64)
    chain = [(i, i + 1) for i in range(15)]
    glue = np.array(chain + [(2, 16), (16, 4), (6, 17), (10, 18)])
    domains = uniqueness_domains(aspect, component, glue)
    got = sorted(np.nonzero(row)[0].tolist() for row in domains.membership)
    # Region 16 stands for 3 and keeps the chain whole; 17 and 18 end it after 6 and after 10.
    with_3, with_16 = [0, 1, 2, 3], [0, 1, 2, 16]
    assert got == sorted(sorted(domain) for domain in (
        with_3 + list(range(4, 16)), with_16 + list(range(4, 16)), with_3 + list(range(4, 11)) + [18],
        with_16 + list(range(4, 11)) + [18], with_3 + [4, 5, 6, 17], with_16 + [4, 5, 6, 17]))
    assert not domains.report["capped"]


def test_a_fragment_never_stands_for_its_component():
    # Regions 0 and 1 are sheets over components 0 and 1; region 2, a
    # fragment over component 1 glued to 0, must not replace region 1.
    aspect = np.zeros(3, np.int64)
    component = np.array([0, 1, 1])
    glue = np.array([[0, 1], [0, 2]])
    domains = uniqueness_domains(aspect, component, glue, sheet=np.array([True, True, False]))
    assert [np.nonzero(r)[0].tolist() for r in domains.membership] == [[0, 1]]


def test_a_sheet_that_dies_at_every_fold_has_its_own_domain():
    # Issue 11's second geometry: over component 1 (two sheets, regions 1
    # and 2) only region 1 continues into component 2's region 3.  Region 2
    # still makes a domain with region 0, one-to-one onto components 0 and 1.
    aspect = np.zeros(4, np.int64)
    component = np.array([0, 1, 1, 2])
    glue = np.array([[0, 1], [0, 2], [1, 3]])
    domains = uniqueness_domains(aspect, component, glue)
    assert sorted(np.nonzero(r)[0].tolist() for r in domains.membership) == [[0, 1, 3], [0, 2]]


def test_single_fold_votes_glue_a_small_patch_and_strays_do_not():
    from octree_store.domains import _accepted_votes

    # Region 0 continues into both sheets (2 and 3) of component 1: 18 votes for 3, 2 for 2 (a small patch).
    # Region 4 has 18 votes for 3 and 2 for 2 as well, but those 2 paths crossed several folds (strays).
    # Regions 5 and 6 have one single-fold vote each way: two for the pair.
    votes = np.array([[0, 3]] * 18 + [[0, 2]] * 2 + [[4, 3]] * 18 + [[4, 2]] * 2 + [[5, 6], [6, 5]])
    one_fold = np.array([True] * 20 + [True] * 18 + [False] * 2 + [True, True])
    component = np.array([0, 0, 1, 1, 0, 2, 3])
    edges, rejected = _accepted_votes(votes, 7, component, one_fold)
    assert sorted(map(tuple, edges.tolist())) == [(0, 2), (0, 3), (4, 3), (5, 6), (6, 5)]
    assert rejected == 2
