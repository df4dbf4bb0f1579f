"""Verification of an analysis against the kinematics, independently of its construction.

Every figure here is measured on samples and checked against the forward
kinematics or against an independent labelling, never against the
construction that produced the analysis:

- **aspects**: the regions of one sign of ``det A`` are labelled again on a
  dense ``(x, y, phi)`` grid restricted to the workspace by IK
  (``scipy.ndimage.label``, the phi seam wrapped); the number of aspects
  above the speck share must be the octree's, sign by sign;
- **injectivity** of each uniqueness domain: no sampled pose of the domain
  has an FK sibling (another solution of its own joint vector, in the same
  aspect) that the classification also puts in the domain;
- **covering** of each domain: every joint vector sampled uniformly in the
  part of the joint box that can hold FK solutions with one in the domain's
  aspect (the aspect's whole joint image, not only the domain's own
  components) has exactly one FK solution in a domain said complete; a
  partial domain must have one for the joint vectors over the components it
  holds, and its measured share of the image is reported beside the joint
  coverage it claims.  A domain fails when its error rate is above the
  limit at 95 % confidence (:func:`rate_exceeds`);
- **unassigned share**: workspace poses that lie in no uniqueness domain;
- **sibling pairs**: workspace poses sharing a domain with a same-aspect FK
  sibling, in all and between two labelled (not boundary) leaves;
- **label quality**: the labels of workspace poses certified by their leaf
  or, for a point label, confirmed by an independent segment test (a
  straight workspace segment to a leaf of the region along which ``n(X)``
  and the sign of ``det A`` stay constant, :mod:`octree_store.label_quality`).

One uniform sample of the workspace, its classification and one FK solve of
its joint vectors serve injectivity, the unassigned share, the sibling
pairs and the label quality: they are different counts over the same pose–sibling table.  The
covering check keeps joint vectors uniform in the joint space (poses would
weight it by workspace volume, heavily near the singular image); their
solutions are classified once for every domain.  Both tables
take a solution's aspect from the classification, not from the sign of
``det A``, so that two aspects of one sign are not confused.

A domain failure is *attributable to the boundary* when the octree's
resolution, not the labelling, explains it: for injectivity, the pose or
its sibling is on a boundary leaf or point-labelled (``on_boundary``); for
covering, a same-aspect solution has no region or the joint vector lies on
the marked singular image.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage, stats
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from kinematics import forward_kinematics, inverse_kinematics, within_limits, wrap_angle

from .answers import Check, Covering, DomainVerification, Injectivity, Verification
from .label_quality import confirmed_by_segments
from .sampling import points_in_leaves, sample_leaves
from .workspace import INSIDE, workspace_status

__all__ = ["ASPECT_GRID", "COVERING_LIMIT", "DOMAIN_RATE_LIMIT", "JOINT_SAMPLES", "LABEL_QUALITY_LIMIT",
           "LABEL_QUALITY_SAMPLES", "SIBLING_PAIR_LIMIT", "SIGNIFICANCE", "UNASSIGNED_LIMIT",
           "WORKSPACE_SAMPLES",
           "grid_aspects", "label_periodic", "rate_exceeds", "verify_analysis"]

WORKSPACE_SAMPLES = 12_000
"""Uniform workspace poses shared by the sampled checks."""
JOINT_SAMPLES = 20_000
"""Joint vectors of the covering check, shared by the domains: uniform over the part of the joint box
that can hold FK solutions (the marked set and the basic components with some), a superset of every
aspect's joint image, so that a domain over a small part of the box still gets its share."""
SIGNIFICANCE = 0.05
"""A domain fails covering when its sampled errors show its rate above the limit at this significance, shared
by the domains (:func:`rate_exceeds`).  The point estimate alone, over the few dozen joint vectors a small domain gets,
flips with the sample about a rate near the limit."""
ASPECT_GRID = 128
"""Grid points per axis of the independent aspect labelling: the default depth's cells (2**7).

A coarser grid cannot see a neck that the octree resolves: at 96 the 3-RRR
example's det A > 0 region, joined by a thin neck where det A = 0 runs
along a leg's reach boundary, fell into two pieces (one at 128, 160 and 192).
"""
DOMAIN_RATE_LIMIT = 0.01
"""Largest injectivity violation rate of a domain."""
COVERING_LIMIT = 0.005
"""Largest covering error rate of a domain: of its aspect's joint image for a complete domain, of its own
components' for a partial one."""
UNASSIGNED_LIMIT = 0.01
"""Largest share of workspace poses in no uniqueness domain."""
SIBLING_PAIR_LIMIT = 0.002
"""Largest share of workspace poses sharing a domain with a same-aspect FK sibling."""
LABEL_QUALITY_LIMIT = 0.995
"""Smallest share of the sampled labels certified by their leaf or confirmed by the segment test.

Calibrated at version 7 (docs/analysis.md), whose thinner joint image certifies more labels: the seed
gives 99.18 % at depth 5 and 99.41 % at depth 6 (fail), 99.87 % at depth 7 (passes); the second and
third geometries at depth 7 give 99.93 % and 99.89 %."""
LABEL_QUALITY_SAMPLES = 2000
"""Most point-labelled poses of the pose table given the segment test."""
_SIX_CONNECTED = ndimage.generate_binary_structure(3, 1)
_SELF_DISTANCE = 1e-6


def verify_analysis(analysis, *, rng, speck_share, samples=WORKSPACE_SAMPLES, grid=ASPECT_GRID):
    """Checks of an analysis, and the verification figures of each uniqueness domain.

    Parameters
    ----------
    analysis : Analysis
        With its labels, regions and membership set.
    rng : numpy.random.Generator
    speck_share : float
        Share of the workspace below which a grid aspect is a speck (the
        octree's own threshold).
    samples : int
        Uniform workspace poses drawn for the sampled checks.
    grid : int
        Grid points per axis of the aspect labelling.

    Returns
    -------
    Verification
        The checks, and one :class:`DomainVerification` per domain.
    """
    table = _sibling_table(analysis, rng, samples)
    # Its own stream (spawning leaves rng's as it was), so that the checks after it draw as before.
    joints = _joint_table(analysis, rng.spawn(1)[0], JOINT_SAMPLES)
    by_domain = _by_domain(table, joints)
    domains = tuple(_domain_figures(analysis, table, joints, by_domain, d) for d in range(len(analysis.membership)))
    checks = (_aspect_check(analysis, speck_share, grid),
              _domain_check("injectivity", [entry.injectivity for entry in domains], "violation_rate", "violations",
                            DOMAIN_RATE_LIMIT),
              _domain_check("covering", [entry.covering for entry in domains], "error_rate", "errors",
                            COVERING_LIMIT, complete=analysis.domain_coverage.complete,
                            exceeds=lambda entry: _covering_exceeds(entry, len(domains))),
              _unassigned_check(table),
              *_sibling_pair_checks(table),
              _label_quality_check(analysis, table, rng))
    return Verification(checks=checks, domains=domains)


def label_periodic(mask):
    """Face-connected components of a boolean grid, periodic along axis 2.

    Parameters
    ----------
    mask : array of bool, shape (nx, ny, nz)

    Returns
    -------
    labels : array of int, shape (nx, ny, nz)
        0 off the mask, 1..count on it.
    count : int
    """
    labels, count = ndimage.label(mask, structure=_SIX_CONNECTED)
    last, first = labels[:, :, -1].ravel(), labels[:, :, 0].ravel()
    across = (last > 0) & (first > 0)
    seam = coo_matrix((np.ones(int(across.sum())), (last[across], first[across])), shape=(count + 1, count + 1))
    count, merged = connected_components(seam, directed=False)
    # The background is one of the merged components: it takes 0, the others 1..count-1.
    background = merged[0]
    relabel = np.zeros(count, dtype=labels.dtype)
    relabel[np.arange(count) != background] = np.arange(1, count)
    return relabel[merged][labels], count - 1


def grid_aspects(geometry, lower, upper, grid, speck_share):
    """Aspects of a geometry on a dense grid: the number above the speck share, by sign.

    Parameters
    ----------
    geometry : Manipulator
    lower, upper : array, shape (3,)
        The box ``(x, y, phi)``; phi spans one period.
    grid : int
        Points per axis (cell centres).
    speck_share : float

    Returns
    -------
    dict ``{1: count, -1: count}``
    """
    axes = [lower[a] + (np.arange(grid) + 0.5) * (upper[a] - lower[a]) / grid for a in range(3)]
    poses = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # The octree's cell kernels on cells of size 0: within_limits of the inverse kinematics, and the
    # sign of det A, on both cores and without numpy's temporaries of a million poses.
    inside = workspace_status(geometry, poses, np.zeros_like(poses)) == INSIDE
    # Only the signs inside the workspace are labelled: those outside are not evaluated.
    sign = np.zeros(len(poses), np.int8)
    sign[inside] = geometry.det_signs(poses[inside])
    inside, sign = inside.reshape((grid,) * 3), sign.reshape((grid,) * 3)
    total = max(int(inside.sum()), 1)
    counts = {}
    for s in (1, -1):
        labels, count = label_periodic(inside & (sign == s))
        sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
        counts[s] = int((sizes >= speck_share * total).sum())
    return counts


def _check(name, value, limit, passed, detail):
    return Check(name=name, value=value, limit=limit, passed=bool(passed), detail=detail)


def _aspect_check(analysis, speck_share, grid):
    signs = analysis.aspect_signs
    octree = {s: int((signs == s).sum()) for s in (1, -1)}
    dense = grid_aspects(analysis.geometry, analysis.tree.lower, analysis.tree.upper, grid, speck_share)
    return _check(
        "aspects", sum(octree.values()), sum(dense.values()), octree == dense,
        f"The octree has {octree[1]} aspect(s) with det A > 0 and {octree[-1]} with det A < 0; "
        f"a {grid}³ grid labelling of the sign of det A over the workspace has {dense[1]} and {dense[-1]} "
        f"above {speck_share:.1%} of the workspace.")


def _sibling_table(analysis, rng, samples):
    """Uniform workspace poses, their same-aspect FK siblings and the labels of both.

    Returns
    -------
    dict of arrays: per pose ``pose (n, 3)``, and (n,) ``aspect``, ``region``, ``on_boundary``,
    ``labelled_leaf``, ``domains (n, d)``; per sibling
    slot (n, 6) ``sibling`` (a same-aspect sibling is there), ``sibling_region``,
    ``sibling_on_boundary``, ``sibling_labelled_leaf``, and
    ``sibling_domains (n, 6, d)``; ``self_found``.
    """
    geometry, tree, labels = analysis.geometry, analysis.tree, analysis.labels
    candidate = np.nonzero(labels.workspace != 0)[0]
    poses = sample_leaves(tree, candidate, samples, rng) if len(candidate) else np.zeros((0, 3))
    joints = inverse_kinematics(geometry, poses)
    inside = within_limits(geometry, joints)
    poses, joints = poses[inside], joints[inside]
    # One FK solve serves the pose and every sibling: they share the joint vector.
    fk = forward_kinematics(geometry, joints)
    own = analysis.classify_arrays(poses, fk=fk)
    delta = fk.poses - poses[:, None, :]
    delta[..., 2] = wrap_angle(delta[..., 2]) * geometry.characteristic_length
    distance = np.where(fk.valid, np.linalg.norm(np.nan_to_num(delta, nan=np.inf), axis=2), np.inf)
    rows = np.arange(len(poses))
    itself = np.argmin(distance, axis=1) if len(poses) else np.zeros(0, np.int64)
    other = fk.valid.copy()
    other[rows, itself] = False
    # The siblings that can share an aspect with the pose: those of its det A sign.
    same_sign = other & (np.sign(np.nan_to_num(fk.det_a)) == np.sign(own["det_a"])[:, None])
    theirs = analysis.classify_arrays(fk.poses[same_sign], fk=fk.take(np.nonzero(same_sign)[0]))

    sibling_aspect = _scatter(same_sign, theirs["aspect"], -1)
    sibling = same_sign & (sibling_aspect == own["aspect"][:, None]) & (own["aspect"][:, None] >= 0)
    return {
        "pose": poses,
        "aspect": own["aspect"], "region": own["basic_region"], "on_boundary": own["on_boundary"],
        "labelled_leaf": _on_labelled_leaf(analysis, poses),
        "domains": own["domains"],
        "sibling": sibling,
        "sibling_region": _scatter(same_sign, theirs["basic_region"], -1),
        "sibling_on_boundary": _scatter(same_sign, theirs["on_boundary"], False),
        "sibling_labelled_leaf": _scatter(same_sign, _on_labelled_leaf(analysis, fk.poses[same_sign]), False),
        "sibling_domains": _scatter(same_sign, theirs["domains"], False),
        "self_found": bool(np.all(distance[rows, itself] < _SELF_DISTANCE)),
    }


def _scatter(mask, values, fill):
    """``values`` of the true entries of ``mask`` (shape (n, k)) at their places, ``fill`` elsewhere."""
    out = np.full(mask.shape + values.shape[1:], fill, dtype=values.dtype)
    out[mask] = values
    return out


def _on_labelled_leaf(analysis, poses):
    """Whether each pose lies in a leaf that carries a basic region label, shape (n,)."""
    leaf = analysis.tree.locate(poses)
    return (leaf >= 0) & (analysis.labels.basic_region[np.maximum(leaf, 0)] >= 0)


def _joint_table(analysis, rng, samples):
    """Joint vectors (:data:`JOINT_SAMPLES`), the classification of their FK solutions and their basic component.

    Returns
    -------
    dict of arrays: per joint vector (n,) ``component`` (-1 where unknown) and
    ``on_image``; per solution slot (n, 6) ``valid``, ``aspect``, ``region``
    and ``domains (n, 6, d)``.
    """
    geometry, space = analysis.geometry, analysis.joint_space
    volumes = space.tree.volumes()
    # The components with no solution are left out: no aspect's image reaches them.
    leaves = np.flatnonzero((space.component < 0) | (space.solutions[np.maximum(space.component, 0)] > 0))
    chosen = leaves[rng.choice(len(leaves), samples, p=volumes[leaves] / volumes[leaves].sum())]
    joints = points_in_leaves(space.tree, chosen, rng)
    fk = forward_kinematics(geometry, joints)
    valid = fk.valid
    solutions = analysis.classify_arrays(fk.poses[valid], fk=fk.take(np.nonzero(valid)[0]))

    region = _scatter(valid, solutions["basic_region"], -1)
    joint_component = analysis.joint_space.component_of(joints)
    # On the marked image (the marking is thick) the joint octree has no label: there the
    # component is that of the regions the solutions lie in, when they agree.
    region_component = np.where(region >= 0, analysis.regions.basic_component[np.maximum(region, 0)], -1)
    highest = region_component.max(axis=1)
    lowest = np.where(region >= 0, region_component, np.iinfo(np.int64).max).min(axis=1)
    agreed = (region >= 0).any(axis=1) & (highest == lowest)
    return {
        "component": np.where(joint_component >= 0, joint_component, np.where(agreed, highest, -1)),
        "on_image": joint_component < 0,
        "valid": valid, "aspect": _scatter(valid, solutions["aspect"], -1), "region": region,
        "domains": _scatter(valid, solutions["domains"], False),
    }


def _by_domain(table, joints):
    """The domain columns of the two tables, domain first: one domain's are contiguous.

    Returns
    -------
    dict of arrays of bool: ``pose_in`` (d, n), ``sibling_in`` (d, n, 6) (a
    same-aspect sibling in the domain) and ``joint_in`` (d, k, 6) (an FK
    solution of a joint vector in the domain).
    """
    sibling_in = table["sibling"][:, :, None] & table["sibling_domains"]
    return {"pose_in": np.ascontiguousarray(table["domains"].T),
            "sibling_in": np.ascontiguousarray(np.moveaxis(sibling_in, 2, 0)),
            "joint_in": np.ascontiguousarray(np.moveaxis(joints["domains"], 2, 0))}


def _domain_figures(analysis, table, joints, by_domain, d):
    """Injectivity (from the pose–sibling table) and covering (from the joint table) of domain ``d``.

    ``by_domain`` holds the tables' domain columns (:func:`_by_domain`): a
    column of a table (n, d) is strided, and a build has dozens of domains.
    """
    members = analysis.membership[d]
    region_aspect = analysis.regions.aspect
    aspect = int(region_aspect[members][0]) if members.any() else -1
    components = np.unique(analysis.regions.basic_component[members])

    pose_in = by_domain["pose_in"][d]
    sibling_in = by_domain["sibling_in"][d]
    violation = pose_in & sibling_in.any(axis=1)
    boundary = table["on_boundary"] | (sibling_in & table["sibling_on_boundary"]).any(axis=1)
    n_in = int(pose_in.sum())
    injectivity = Injectivity(
        samples=n_in,
        violations=int(violation.sum()),
        violation_rate=float(violation.sum() / max(n_in, 1)),
        unresolved_siblings=int((pose_in & (table["sibling"] & (table["sibling_region"] < 0)).any(axis=1)).sum()),
        unexplained=int((violation & ~boundary).sum()),
        self_found=table["self_found"],
    )

    same_aspect = joints["valid"] & (joints["aspect"] == aspect)
    # The aspect's joint image: every joint vector with an FK solution in the aspect.
    image = same_aspect.any(axis=1)
    count = (same_aspect & by_domain["joint_in"][d]).sum(axis=1)
    # A complete domain must cover the whole image once; a partial one the components it holds.
    complete = bool(analysis.domain_coverage.complete[d])
    checked = image if complete else image & np.isin(joints["component"], components)
    error = checked & (count != 1)
    attributable = (same_aspect & (joints["region"] < 0)).any(axis=1) | joints["on_image"]
    n_checked, n_image = int(checked.sum()), int(image.sum())
    covering = Covering(
        samples=n_checked,
        errors=int(error.sum()),
        error_rate=float(error.sum() / max(n_checked, 1)),
        unexplained=int((error & ~attributable).sum()),
        image_samples=n_image,
        sampled_coverage=float((image & (count >= 1)).sum() / max(n_image, 1)),
    )
    passed = (injectivity.violation_rate <= DOMAIN_RATE_LIMIT and injectivity.unexplained == 0
              and not _covering_exceeds(covering, len(analysis.membership)) and covering.unexplained == 0)
    return DomainVerification(injectivity=injectivity, covering=covering, passed=bool(passed))


def _domain_check(name, figures, rate, events, limit, complete=None, exceeds=None):
    """The check ``name`` over every domain's ``figures`` (its Injectivity or Covering), by their ``rate``.

    ``complete`` (bool, shape (d,)), for covering: which domains were checked over their aspect's whole
    joint image, which the detail counts.  ``exceeds(entry)`` says whether a domain's rate is above the
    limit; by default its sampled rate is.
    """
    rates = [getattr(entry, rate) for entry in figures]
    unexplained = sum(entry.unexplained for entry in figures)
    above = exceeds or (lambda entry: getattr(entry, rate) > limit)
    failing = [d for d, entry in enumerate(figures) if above(entry) or entry.unexplained > 0]
    worst = max(rates, default=0.0)
    if not figures:
        detail = "There is no uniqueness domain to check."
    else:
        scope = ("" if complete is None else
                 f"{int(np.sum(complete))} complete domains checked over their aspect's whole joint image, "
                 f"{len(figures) - int(np.sum(complete))} partial ones over their own basic components; ")
        confidence = "" if exceeds is None else " (a domain fails above the limit at 95 % confidence, over all domains)"
        detail = (f"{scope}the worst of {len(figures)} domains has {worst:.2%} {events}{confidence}; "
                  f"{unexplained} {events} involve no boundary leaf; "
                  + (f"domains {', '.join(map(str, failing))} fail." if failing else "every domain passes."))
    return _check(name, worst, limit, bool(figures) and not failing, detail)


def rate_exceeds(events, samples, limit, tests=1):
    """Whether ``events`` in ``samples`` show a rate above ``limit`` at 95 % confidence.

    The one-sided exact binomial test: at a rate of ``limit``, as many
    events or more would come with probability under :data:`SIGNIFICANCE`,
    divided among ``tests`` domains tested at once (Bonferroni), so that an
    analysis whose every domain is within the limit fails one in twenty
    times at most.  Exact, because a small domain has a handful of events in
    a few dozen samples, where the normal approximations call one miss in 29
    significant.
    """
    return samples > 0 and bool(stats.binom.sf(events - 1, samples, limit) < SIGNIFICANCE / max(tests, 1))


def _covering_exceeds(covering, domains):
    """Whether a domain's Covering shows its error rate above ``COVERING_LIMIT``, among ``domains`` tested."""
    return rate_exceeds(covering.errors, covering.samples, COVERING_LIMIT, domains)

def _unassigned_check(table):
    n = len(table["aspect"])
    share = float((~table["domains"].any(axis=1)).sum() / max(n, 1))
    return _check("unassigned_share", share, UNASSIGNED_LIMIT, n > 0 and share <= UNASSIGNED_LIMIT,
                  f"{share:.2%} of {n} uniform workspace poses lie in no uniqueness domain.")


def _sibling_pair_checks(table):
    """Workspace poses that share a domain with a same-aspect FK sibling: in all, and off boundary leaves."""
    common = table["sibling"] & (table["sibling_domains"] & table["domains"][:, None, :]).any(axis=2)
    paired = common.any(axis=1)
    off_boundary = (common & table["labelled_leaf"][:, None] & table["sibling_labelled_leaf"]).any(axis=1)
    n = len(paired)
    share = float(paired.sum() / max(n, 1))
    return [
        _check("sibling_pairs", share, SIBLING_PAIR_LIMIT, share <= SIBLING_PAIR_LIMIT,
               f"{int(paired.sum())} of {n} uniform workspace poses share a uniqueness domain with a "
               "same-aspect FK solution of their own joint vector."),
        _check("sibling_pairs_off_boundary", int(off_boundary.sum()), 0, not off_boundary.any(),
               f"{int(off_boundary.sum())} of those pairs lie on two labelled leaves, where the octree "
               "resolution does not explain them."),
    ]


def _label_quality_check(analysis, table, rng):
    """The share of the pose table's labels certified by their leaf or confirmed by the segment test.

    A labelled pose on a boundary leaf (``on_boundary``) carries a point label; up to
    ``LABEL_QUALITY_SAMPLES`` of them are given the segment test, and the share it confirms stands
    for every point label of the table.  The share of point labels alone does not tell the depths
    apart across geometries (95 % on the seed at depth 5, 95 % on the third geometry at depth 7):
    a finer octree has fewer point labels, which is what the share of all labels counts.
    """
    labelled = table["region"] >= 0
    point = np.nonzero(labelled & table["on_boundary"])[0]
    tested = rng.choice(point, min(len(point), LABEL_QUALITY_SAMPLES), replace=False) if len(point) else point
    confirmed = confirmed_by_segments(analysis, table["pose"][tested], table["region"][tested])
    point_share = float(confirmed.mean()) if len(tested) else 1.0
    n_labelled = int(labelled.sum())
    share = 1.0 - len(point) / max(n_labelled, 1) * (1.0 - point_share)
    return _check(
        "label_quality", share, LABEL_QUALITY_LIMIT, n_labelled > 0 and share >= LABEL_QUALITY_LIMIT,
        f"{len(point)} of {n_labelled} labelled uniform workspace poses take a point label; a straight workspace "
        f"segment to a leaf of their region along which n(X) and the sign of det A stay constant confirms "
        f"{int(confirmed.sum())} of the {len(tested)} tested ({point_share:.1%}); with the other "
        f"{n_labelled - len(point)}, certified by their leaf, {share:.2%} of the labels are certified or confirmed.")
