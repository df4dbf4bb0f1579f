"""The deepening rule: build at the smallest depth, from a starting one, whose analysis verifies.

The design's default depth (docs/design.md) is the smallest one at which an analysis passes
its own verification.  A geometry registered without an explicit depth is
therefore built at the starting depth (the default), and again one level
deeper for as long as the analysis fails a check, up to a maximum depth.  Every
check counts, ``label_quality`` among them: a coarse depth whose other checks
pass by construction (the seed at depth 5) fails it, and the rule goes on.
When none verifies, the attempt that fails the fewest checks is served
(the deeper one of a tie) as unverified (``summary.verified`` is false and
its failed checks say why): a deeper octree is not always the better one
(the wide 3-RRR of the tests fails one check at depth 7 and four at 8).

Identities
----------
An analysis is content-addressed by :func:`~octree_store.analysis.analysis_key`
of ``(geometry, built depth, algorithm version)``, however it was asked for.
A *request* for an exact depth is addressed by that same key; a request
that deepens is addressed by :func:`deepening_key` of ``(geometry, starting
depth, maximum depth, algorithm version)``, and is served by whichever
analysis the rule chose.  When the two depths are equal there is nothing to
deepen and both keys coincide.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable

from kinematics import InputError, Manipulator

from .analysis import ALGORITHM_VERSION, Analysis, analysis_key, check_depth
from .answers import Deepening
from .build import Progress, build_analysis

__all__ = ["build_verified_analysis", "deepening_key"]

Build = Callable[[Manipulator, int, Progress], Analysis]


def _depth_range(min_depth, max_depth):
    low, high = check_depth(min_depth), check_depth(max_depth)
    if low > high:
        raise InputError("max_depth", "min_depth must not exceed max_depth")
    return low, high


def deepening_key(geometry: Manipulator, min_depth: int, max_depth: int) -> str:
    """Content hash of a request built by the deepening rule from ``min_depth`` to ``max_depth``.

    Equal to ``analysis_key(geometry, min_depth)`` when the depths are equal.
    """
    low, high = _depth_range(min_depth, max_depth)
    if low == high:
        return analysis_key(geometry, low)
    text = json.dumps([geometry.fingerprint(), "deepening", low, high, ALGORITHM_VERSION])
    return hashlib.sha256(text.encode()).hexdigest()


def build_verified_analysis(geometry: Manipulator, min_depth: int, max_depth: int,
                            progress: Progress | None = None, *, build: Build = build_analysis
                            ) -> tuple[Analysis, list[int]]:
    """The analysis at the smallest depth in ``[min_depth, max_depth]`` that verifies.

    Parameters
    ----------
    geometry : Manipulator
    min_depth, max_depth : int
        The depths tried, in order; equal for an exact depth.
    progress : callable(fraction, stage), optional
        Reported across the attempts: attempt ``k`` of at most ``n`` covers
        ``[k / n, (k + 1) / n]``, its stage prefixed with the depth.
    build : callable(geometry, depth, progress) -> Analysis, optional
        One attempt; :func:`~octree_store.build.build_analysis` by
        default (a caller may load a stored analysis instead of building it).

    Returns
    -------
    analysis : Analysis
        The first that verifies, else the one built with the fewest failed
        checks (the deepest of those).  When the depths
        differ its summary gains ``deepening``: ``min_depth``, ``max_depth``
        and ``depths_tried`` (an exact depth's summary is the build's own).
    depths_tried : list of int

    Raises
    ------
    ValueError
        For invalid depths, or the error of the deepest attempt when no
        depth could be built at all (too coarse up to ``max_depth``).
    """
    low, high = _depth_range(min_depth, max_depth)
    report = progress or (lambda fraction, stage: None)
    attempts = high - low + 1
    tried: list[int] = []
    analysis: Analysis | None = None
    fewest_failed: int | None = None
    failures: list[ValueError] = []
    for k, depth in enumerate(range(low, high + 1)):
        def attempt_progress(fraction, stage, k=k, depth=depth):
            report((k + fraction) / attempts, f"depth {depth}: {stage}")

        tried.append(depth)
        try:
            attempt = build(geometry, depth, attempt_progress)
        except ValueError as failure:
            # Too coarse to build at all counts as not verified: go deeper.
            failures.append(failure)
            continue
        failed = len(attempt.built_summary.failed_checks)
        if fewest_failed is None or failed <= fewest_failed:
            analysis, fewest_failed = attempt, failed
        if attempt.built_summary.verified:
            break
    if analysis is None:
        raise failures[-1]
    if high > low:
        # A new Analysis, not an edit: the attempt may be shared (loaded from a store or a cache).
        analysis = dataclasses.replace(analysis, summary=dataclasses.replace(
            analysis.built_summary, deepening=Deepening(min_depth=low, max_depth=high, depths_tried=tuple(tried))))
    report(1.0, "ready")
    return analysis, tried
