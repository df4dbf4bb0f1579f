"""The analysis' own checks (octree_store.verify) and the deepening rule (octree_store.deepening).

The checks are tested against oracles that share no code with them: a
breadth-first flood fill for the periodic labelling, rejection sampling of
the workspace box for the unassigned share, analyses whose domains are
corrupted on purpose (every check that should notice must fail), and the
second geometry at depth 6, whose octree splits an aspect.
"""
from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
import pytest
from scipy import stats

from kinematics import WENGER_CHABLAT, inverse_kinematics, within_limits
from octree_store import build_analysis, build_verified_analysis, deepening_key, workspace
from octree_store.analysis import analysis_key
from octree_store.joint_space import SPECK_SHARE
from octree_store.workspace import workspace_box
from octree_store.answers import Deepening
from octree_store.verify import (ASPECT_GRID, COVERING_LIMIT, DOMAIN_RATE_LIMIT, UNASSIGNED_LIMIT, grid_aspects,
                                 label_periodic, rate_exceeds, verify_analysis)
from other_geometries import NEW_FAMILIES, SECOND, THREE_ASPECTS

CHECK_NAMES = ["aspects", "injectivity", "covering", "unassigned_share", "sibling_pairs",
               "sibling_pairs_off_boundary", "label_quality"]


@pytest.fixture(scope="module")
def second_depth6(shared_analysis):
    return shared_analysis(SECOND, 6)


@pytest.fixture(scope="module")
def second_depth5():
    """Too coarse for the aspect pinches before issue 23: the octree splits one sign region of det A, and a
    tenth of the workspace is in no domain.

    Built with those pinches (the same count of face steps at every level below the depth), so that
    the checks meet a split aspect; today's pinches join it
    (``test_the_pinches_join_the_second_geometrys_neck_at_depth_5``).
    """
    fixed = workspace.WorkspaceRefinement._aspect_pinches
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(workspace.WorkspaceRefinement, "_aspect_pinches",
                      lambda self, hops: fixed(self, workspace._PINCH_HOPS))
        return build_analysis(SECOND, 5)


@pytest.fixture(scope="module")
def third_depth6():
    return build_analysis(THREE_ASPECTS, 6)


def _checks(analysis):
    return {check.name: check for check in analysis.summary.checks}


def _flood_fill_partition(mask):
    """Components of a mask, periodic along axis 2, by breadth-first search: a set of frozensets."""
    shape = mask.shape
    seen = np.zeros(shape, bool)
    parts = set()
    for start in zip(*np.nonzero(mask)):
        if seen[start]:
            continue
        seen[start] = True
        queue, part = deque([start]), []
        while queue:
            cell = queue.popleft()
            part.append(cell)
            for axis in range(3):
                for step in (-1, 1):
                    other = list(cell)
                    other[axis] += step
                    if axis == 2:
                        other[2] %= shape[2]
                    elif not 0 <= other[axis] < shape[axis]:
                        continue
                    other = tuple(other)
                    if mask[other] and not seen[other]:
                        seen[other] = True
                        queue.append(other)
        parts.add(frozenset(part))
    return parts


@pytest.mark.parametrize("density", [0.3, 0.5, 0.7])
def test_label_periodic_matches_flood_fill(density):
    rng = np.random.default_rng(11)
    mask = rng.random((6, 5, 7)) < density
    labels, count = label_periodic(mask)
    assert (labels > 0).sum() == mask.sum() and (labels[~mask] == 0).all()
    assert set(np.unique(labels[mask])) == set(range(1, count + 1))
    ours = {frozenset(zip(*np.nonzero(labels == k))) for k in range(1, count + 1)}
    assert ours == _flood_fill_partition(mask)


def test_label_periodic_joins_across_the_seam_only_along_phi():
    mask = np.zeros((4, 4, 6), bool)
    mask[1, 1, 0] = mask[1, 1, 5] = True  # neighbours through the phi seam
    mask[0, 1, 2] = mask[3, 1, 2] = True  # x is not periodic
    labels, count = label_periodic(mask)
    assert count == 3 and labels[1, 1, 0] == labels[1, 1, 5] and labels[0, 1, 2] != labels[3, 1, 2]


@pytest.mark.parametrize("geometry, expected", [(WENGER_CHABLAT, {1: 1, -1: 1}), (SECOND, {1: 1, -1: 1}),
                                                (THREE_ASPECTS, {1: 2, -1: 1})])
@pytest.mark.slow
def test_grid_aspects_stable_under_resolution(geometry, expected):
    # The paper's two aspects on the seed; the counts must not depend on the grid once it resolves them.
    lower, upper = workspace_box(geometry)
    assert grid_aspects(geometry, lower, upper, 64, SPECK_SHARE) == expected
    assert grid_aspects(geometry, lower, upper, 96, SPECK_SHARE) == expected
    assert grid_aspects(geometry, lower, upper, ASPECT_GRID, SPECK_SHARE) == expected


@pytest.mark.parametrize("name, expected, coarse", [("prr_example", {1: 4, -1: 1}, {1: 4, -1: 1}),
                                                    ("rrr_example", {1: 1, -1: 1}, {1: 2, -1: 1})])
@pytest.mark.slow
def test_grid_aspects_of_the_families_from_the_check_grid_on(name, expected, coarse):
    """Issue 23's examples: the check's grid and finer ones agree; 96 points cut the 3-RRR's neck."""
    geometry = NEW_FAMILIES[name]
    lower, upper = workspace_box(geometry)
    assert grid_aspects(geometry, lower, upper, 96, SPECK_SHARE) == coarse
    for grid in (ASPECT_GRID, 160):
        assert grid_aspects(geometry, lower, upper, grid, SPECK_SHARE) == expected


def test_the_pinches_join_the_second_geometrys_neck_at_depth_5(second_analysis_depth5):
    """The det A < 0 region narrows where the singular surface runs along the workspace boundary; split
    once, the neck is twice as many face steps across, and the doubled count reaches it (issue 23)."""
    checks = _checks(second_analysis_depth5)
    assert sorted(a.det_sign for a in second_analysis_depth5.summary.aspects) == [-1, 1]
    assert checks["aspects"].passed and checks["aspects"].value == checks["aspects"].limit == 2


def test_second_geometry_at_depth_5_is_not_verified(second_depth5):
    """The octree splits a sign region of det A there: the aspect check must fail, and with it ``verified``."""
    checks = _checks(second_depth5)
    assert len(second_depth5.summary.aspects) == 3
    assert checks["aspects"].value == 3 and checks["aspects"].limit == 2
    assert not checks["aspects"].passed and "grid labelling" in checks["aspects"].detail
    assert second_depth5.summary.verified is False


@pytest.mark.parametrize("fixture", ["second_depth6", "third_depth6"])
@pytest.mark.slow
def test_checks_shape_and_verdict(fixture, request):
    summary = request.getfixturevalue(fixture).summary
    assert [check.name for check in summary.checks] == CHECK_NAMES
    for check in summary.checks:
        assert set(check.to_dict()) == {"name", "value", "limit", "passed", "detail"}
        assert isinstance(check.passed, bool) and check.detail.endswith(".")
    assert summary.verified == all(check.passed for check in summary.checks)
    domains_passed = [domain.verification.passed for domain in summary.uniqueness_domains]
    assert _checks_of(summary)["injectivity"].passed or not all(domains_passed)


def _checks_of(summary):
    return {check.name: check for check in summary.checks}


def test_unassigned_share_matches_rejection_sampling(second_depth5):
    """The share of the workspace in no domain, measured again from uniform poses of the whole box."""
    rng = np.random.default_rng(5)
    lower, upper = workspace_box(SECOND)
    poses = lower + rng.random((40_000, 3)) * (upper - lower)
    poses = poses[within_limits(SECOND, inverse_kinematics(SECOND, poses))][:8000]
    oracle = float((~second_depth5.classify_arrays(poses)["domains"].any(axis=1)).mean())
    measured = _checks(second_depth5)["unassigned_share"].value
    # Two independent estimates of one share from about 8 000 and 10 000 poses: a few standard errors apart.
    assert abs(measured - oracle) < 4 * np.sqrt(oracle * (1 - oracle) * (1 / 8000 + 1 / 10_000)) + 1e-3
    # The issue measured 19 % at depth 7 before version 3; at depth 5 the split-off aspect is in no domain.
    assert measured > UNASSIGNED_LIMIT


def _recheck(analysis, membership):
    corrupted = dataclasses.replace(analysis, membership=membership)
    verification = verify_analysis(corrupted, rng=np.random.default_rng(3), speck_share=SPECK_SHARE, samples=4000)
    return {check.name: check for check in verification.checks}, verification.domains


@pytest.mark.slow
def test_the_third_geometry_is_checked_against_its_three_aspects(third_depth6):
    check = _checks(third_depth6)["aspects"]
    assert check.limit == 3  # the grid oracle's 2 + 1 (test_grid_aspects_stable_under_resolution)
    assert check.value == len(third_depth6.summary.aspects)
    assert check.passed == (sorted(a.det_sign for a in third_depth6.summary.aspects) == [-1, 1, 1])


@pytest.mark.slow
def test_a_domain_holding_two_sheets_fails_injectivity_and_sibling_pairs(second_depth6):
    """Every region of aspect 0 in one domain: poses over its 2-solution component share it with a sibling."""
    regions = second_depth6.regions
    assert (second_depth6.aspect_counts[regions.basic_component[regions.aspect == 0], 0] == 2).any()
    membership = (regions.aspect == 0)[None, :]
    checks, domains = _recheck(second_depth6, membership)
    assert domains[0].injectivity.violation_rate > 0.2 and not domains[0].passed
    assert not checks["injectivity"].passed and checks["injectivity"].value > DOMAIN_RATE_LIMIT
    assert not checks["sibling_pairs"].passed and checks["sibling_pairs"].value > 0.1
    assert not checks["sibling_pairs_off_boundary"].passed


@pytest.mark.slow
def test_a_domain_with_a_second_sheet_fails_covering(second_depth6):
    """A second sheet of one component added to a domain: its joint vectors have two solutions in it."""
    regions, counts = second_depth6.regions, second_depth6.aspect_counts
    domain = second_depth6.membership[0].copy()
    aspect = regions.aspect[domain][0]
    others = np.nonzero(~domain & (regions.aspect == aspect)
                        & np.isin(regions.basic_component, regions.basic_component[domain])
                        & (counts[regions.basic_component, aspect] >= 2))[0]
    assert len(others)
    domain[others[np.argmax(regions.volume[others])]] = True
    checks, domains = _recheck(second_depth6, np.vstack([domain, second_depth6.membership[1:]]))
    assert domains[0].covering.error_rate > DOMAIN_RATE_LIMIT and not domains[0].passed
    assert not checks["covering"].passed and "domains 0" in checks["covering"].detail


@pytest.mark.slow
def test_no_domains_fails_unassigned_share(second_depth6):
    checks, domains = _recheck(second_depth6, np.zeros((0, len(second_depth6.regions.volume)), bool))
    assert domains == () and checks["unassigned_share"].value == 1.0
    assert not checks["unassigned_share"].passed and not checks["injectivity"].passed


# -- the deepening rule ------------------------------------------------------

class _Builds:
    """A stand-in for build_analysis: real analyses whose verdict (and number of failed checks) is set per depth."""

    def __init__(self, analysis, verified_from=None, too_coarse_below=None, failed_checks=None):
        self.analysis, self.verified_from, self.too_coarse_below = analysis, verified_from, too_coarse_below
        self.failed_checks = failed_checks or {}
        self.calls = []

    def __call__(self, geometry, depth, progress):
        self.calls.append(depth)
        if self.too_coarse_below is not None and depth < self.too_coarse_below:
            raise ValueError(f"depth {depth} is too coarse")
        for fraction in (0.0, 0.5, 1.0):
            progress(fraction, "stage")
        verified = self.verified_from is not None and depth >= self.verified_from
        summary = self.analysis.summary
        failing = self.failed_checks.get(depth, 0 if verified else 1)
        checks = tuple(dataclasses.replace(check, passed=k >= failing) for k, check in enumerate(summary.checks))
        return dataclasses.replace(self.analysis, depth=depth,
                                   summary=dataclasses.replace(summary, verified=verified, checks=checks))


@pytest.mark.slow
def test_deepening_stops_at_the_first_depth_that_verifies(second_depth6):
    builds = _Builds(second_depth6, verified_from=6)
    reports = []
    analysis, tried = build_verified_analysis(SECOND, 5, 8, lambda f, s: reports.append((f, s)),
                                              build=builds)
    assert tried == builds.calls == [5, 6] and analysis.depth == 6 and analysis.summary.verified
    assert analysis.summary.deepening == Deepening(min_depth=5, max_depth=8, depths_tried=(5, 6))
    fractions = [f for f, _ in reports]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and 0 <= fractions[0]
    assert reports[1] == (0.5 / 4, "depth 5: stage") and ("depth 6: stage" in {s for _, s in reports})
    assert second_depth6.summary.deepening is None  # the attempt itself is left as it was


@pytest.mark.slow
def test_deepening_serves_the_deepest_when_none_verifies(second_depth6):
    builds = _Builds(second_depth6, too_coarse_below=6)
    analysis, tried = build_verified_analysis(SECOND, 5, 7, build=builds)
    assert tried == [5, 6, 7] and analysis.depth == 7 and analysis.summary.verified is False


@pytest.mark.slow
@pytest.mark.parametrize("failed_checks, served", [({5: 1, 6: 3, 7: 2}, 5), ({5: 2, 6: 1, 7: 1}, 7),
                                                   ({5: 3, 6: 1, 7: 2}, 6)])
def test_deepening_serves_the_attempt_failing_fewest_checks_when_none_verifies(second_depth6, failed_checks, served):
    builds = _Builds(second_depth6, failed_checks=failed_checks)
    analysis, tried = build_verified_analysis(SECOND, 5, 7, build=builds)
    assert tried == [5, 6, 7] and analysis.depth == served and analysis.summary.verified is False
    assert len(analysis.summary.failed_checks) == failed_checks[served]
    assert analysis.summary.deepening == Deepening(min_depth=5, max_depth=7, depths_tried=(5, 6, 7))


@pytest.mark.slow
def test_an_exact_depth_is_one_attempt(second_depth6):
    builds = _Builds(second_depth6)
    analysis, tried = build_verified_analysis(SECOND, 6, 6, build=builds)
    assert tried == [6] and analysis.summary.verified is False and analysis.summary.deepening is None
    with pytest.raises(ValueError, match="too coarse"):
        build_verified_analysis(SECOND, 5, 5, build=_Builds(second_depth6, too_coarse_below=6))


@pytest.mark.parametrize("low, high, message", [(7, 6, "min_depth must not exceed max_depth"),
                                                (3, 6, "depth must be between"), (5, 9, "depth must be between"),
                                                (5.0, 6, "depth must be an integer")])
def test_deepening_rejects_bad_depths(low, high, message):
    with pytest.raises(ValueError, match=message):
        build_verified_analysis(WENGER_CHABLAT, low, high, build=_Builds(None))
    with pytest.raises(ValueError, match=message):
        deepening_key(WENGER_CHABLAT, low, high)


def test_a_version_bump_keys_a_new_analysis_from_the_same_samples(monkeypatch):
    from octree_store import analysis

    key, seed = analysis_key(WENGER_CHABLAT, 7), analysis.sampling_seed(WENGER_CHABLAT, 7)
    monkeypatch.setattr(analysis, "ALGORITHM_VERSION", analysis.ALGORITHM_VERSION + "-next")
    assert analysis_key(WENGER_CHABLAT, 7) != key
    assert analysis.sampling_seed(WENGER_CHABLAT, 7) == seed
    # The seed still tells geometries and depths apart.
    assert len({seed, analysis.sampling_seed(WENGER_CHABLAT, 6), analysis.sampling_seed(SECOND, 7)}) == 3
    monkeypatch.setattr(analysis, "SAMPLING_VERSION", analysis.SAMPLING_VERSION + "-next")
    assert analysis.sampling_seed(WENGER_CHABLAT, 7) != seed


def test_deepening_key():
    assert deepening_key(WENGER_CHABLAT, 7, 7) == analysis_key(WENGER_CHABLAT, 7)
    keys = {deepening_key(WENGER_CHABLAT, 7, 8), deepening_key(WENGER_CHABLAT, 6, 8),
            deepening_key(SECOND, 7, 8), analysis_key(WENGER_CHABLAT, 7), analysis_key(WENGER_CHABLAT, 8)}
    assert len(keys) == 5


@pytest.mark.slow
def test_real_deepening_on_the_second_geometry(second_depth5, second_depth6):
    """Depth 5 fails on the second geometry and depth 6 verifies: the rule stops at 6."""
    def build(geometry, depth, progress):
        return {5: second_depth5, 6: second_depth6}[depth]

    assert second_depth5.summary.verified is False
    analysis, tried = build_verified_analysis(SECOND, 5, 7, build=build)
    assert tried == [5, 6] and analysis.depth == 6 and analysis.key == second_depth6.key
    assert analysis.summary.verified is True


def test_a_covering_rate_exceeds_its_limit_where_the_clopper_pearson_bound_does():
    # The exact one-sided 95 % lower bound of a binomial rate, from the beta distribution.
    rng = np.random.default_rng(31)
    for samples in (1, 7, 29, 108, 675, 25_000):
        for events in np.unique(rng.integers(0, samples + 1, 12).tolist() + [0, min(2, samples), samples]):
            lower = stats.beta.ppf(0.05, events, samples - events + 1) if events else 0.0
            for limit in (0.005, 0.01, 0.05):
                if abs(lower - limit) > 1e-9:
                    assert rate_exceeds(int(events), samples, limit) == (lower > limit), (events, samples, limit)
    # A small domain's single miss is no evidence; a few percent over dozens is.
    assert not rate_exceeds(1, 29, COVERING_LIMIT) and not rate_exceeds(0, 0, COVERING_LIMIT)
    assert rate_exceeds(5, 74, COVERING_LIMIT) and rate_exceeds(4, 108, COVERING_LIMIT)
    # Among 19 domains, each tested at a nineteenth of the significance (Bonferroni).
    assert rate_exceeds(3, 163, COVERING_LIMIT) and not rate_exceeds(3, 163, COVERING_LIMIT, tests=19)
    assert rate_exceeds(5, 74, COVERING_LIMIT, tests=19)
