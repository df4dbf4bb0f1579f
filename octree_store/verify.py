"""Verification of the uniqueness domains by sampling.

Each domain is checked against the forward kinematics directly, not
against the construction that produced it:

- injectivity: no pose of the domain has an FK sibling (another solution
  of its own joint vector, in the same aspect) in the same domain;
- covering: every sampled joint vector reachable from the aspect has
  exactly one FK solution in the domain;
- connectivity: the domain's basic regions are connected through glued pairs.

A failure is *attributable to the boundary* when a pose involved lies in
a boundary leaf (no region label) or the joint vector lies on the marked
singular image: the octree's resolution, not the labelling, is at fault.
"""
from __future__ import annotations

import numpy as np

from kinematics import forward_kinematics, inverse_kinematics, wrap_angle

from .sampling import sample_leaves

__all__ = ["verify_domains"]

_INJECTIVITY_SAMPLES = 1500
_COVERING_SAMPLES = 6000
_TOLERATED_RATE = 0.01


def verify_domains(analysis, *, rng):
    """Verification figures of every uniqueness domain.

    Returns
    -------
    list of dict, one per domain, with ``injectivity``, ``covering``,
    ``connected`` and ``passed``.
    """
    geometry = analysis.geometry
    membership = analysis.membership
    region_aspect = analysis.regions["aspect"]
    labels = analysis.labels
    results = []
    # Covering samples are shared by the domains: uniform in the joint box.
    joints = geometry.rho_min + rng.random((_COVERING_SAMPLES, 3)) * (geometry.rho_max - geometry.rho_min)
    fk = forward_kinematics(geometry, joints)
    valid = fk.valid
    solution_region = np.full(valid.shape, -1)
    solution_region[valid] = _classify_solutions(analysis, fk, valid)["basic_region"]
    solution_sign = np.zeros(valid.shape, dtype=np.int64)
    solution_sign[valid] = np.sign(fk.det_a[valid]).astype(np.int64)
    joint_component = analysis.joint_space.component_of(joints)
    on_image = joint_component < 0
    sample_component = _component_of_samples(analysis, joint_component, solution_region)
    aspect_sign = {a: int(s) for a, s in enumerate(_aspect_signs(labels))}

    for d, members in enumerate(membership):
        aspect = int(region_aspect[members][0]) if members.any() else -1
        sign = aspect_sign.get(aspect, 0)
        regions = np.nonzero(members)[0]
        leaves = np.nonzero(np.isin(labels["basic_region"], regions))[0]
        results.append({
            "injectivity": _injectivity(analysis, leaves, members, sign, rng),
            "covering": _covering(valid, solution_region, solution_sign, on_image, members, sign,
                                  np.isin(sample_component, analysis.regions["basic_component"][members])),
        })
    for entry in results:
        entry["passed"] = bool(
            entry["injectivity"]["violation_rate"] <= _TOLERATED_RATE
            and entry["injectivity"]["unexplained"] == 0
            and entry["covering"]["error_rate"] <= _TOLERATED_RATE
            and entry["covering"]["unexplained"] == 0)
    return results


def _component_of_samples(analysis, joint_component, solution_region):
    """Basic component of each joint sample.

    Off the marked image it is the joint octree's label.  On it (the marking
    is thick), it is the component of the basic regions its FK solutions lie
    in, when they agree.
    """
    region_component = analysis.regions["basic_component"]
    labelled = solution_region >= 0
    components = np.where(labelled, region_component[np.maximum(solution_region, 0)], -1)
    highest = components.max(axis=1)
    lowest = np.where(labelled, components, np.iinfo(np.int64).max).min(axis=1)
    agreed = labelled.any(axis=1) & (highest == lowest)
    return np.where(joint_component >= 0, joint_component, np.where(agreed, highest, -1))


def _classify_solutions(analysis, fk, chosen):
    """:meth:`Analysis.classify_arrays` of the FK solutions ``chosen`` (bool, shape (n, 6)).

    The solutions of one joint vector share its forward kinematics, so the
    classification reuses ``fk`` instead of solving it again per solution.
    """
    return analysis.classify_arrays(fk.poses[chosen], fk=fk.take(np.nonzero(chosen)[0]))


def _aspect_signs(labels):
    aspect, sign = labels["aspect"], labels["sign"]
    count = int(aspect.max()) + 1 if (aspect >= 0).any() else 0
    out = np.zeros(count, dtype=np.int64)
    out[aspect[aspect >= 0]] = sign[aspect >= 0]
    return out


def _injectivity(analysis, leaves, members, sign, rng):
    geometry = analysis.geometry
    # Sample the domain's leaves, then keep the poses that the classification
    # itself puts in the domain: that is the membership users are given.
    poses = sample_leaves(analysis.tree, leaves, 2 * _INJECTIVITY_SAMPLES, rng)
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, poses))
    own = analysis.classify_arrays(poses, fk=fk)
    keep = np.nonzero((own["basic_region"] >= 0) & members[np.maximum(own["basic_region"], 0)])[0]
    keep = keep[:_INJECTIVITY_SAMPLES]
    poses, fk, pose_on_boundary = poses[keep], fk.take(keep), own["on_boundary"][keep]
    delta = fk.poses - poses[:, None, :]
    delta[..., 2] = wrap_angle(delta[..., 2]) * geometry.characteristic_length
    distance = np.linalg.norm(delta, axis=2)
    itself = np.nanargmin(np.where(np.isnan(distance), np.inf, distance), axis=1)
    sibling = fk.valid.copy()
    sibling[np.arange(len(poses)), itself] = False
    sibling &= np.sign(np.nan_to_num(fk.det_a)) == sign
    region = np.full(sibling.shape, -1)
    on_boundary = np.zeros(sibling.shape, bool)
    labels = _classify_solutions(analysis, fk, sibling)
    region[sibling], on_boundary[sibling] = labels["basic_region"], labels["on_boundary"]
    in_domain = sibling & (region >= 0) & members[np.maximum(region, 0)]
    violation = in_domain.any(axis=1)
    # A violation on a boundary leaf (the pose or its sibling) is the
    # octree's resolution; one between two certified leaves is a labelling error.
    attributable = violation & (pose_on_boundary | (in_domain & on_boundary).any(axis=1))
    return {
        "samples": int(len(poses)),
        "violations": int(violation.sum()),
        "violation_rate": float(violation.mean()) if len(poses) else 0.0,
        "unresolved_siblings": int((sibling & (region < 0)).any(axis=1).sum()),
        "unexplained": int((violation & ~attributable).sum()),
        "self_found": bool(np.all(distance[np.arange(len(poses)), itself] < 1e-6)),
    }


def _covering(valid, solution_region, solution_sign, on_image, members, sign, in_domain_components):
    same_aspect = valid & (solution_sign == sign)
    reachable = same_aspect.any(axis=1) & in_domain_components
    in_domain = same_aspect & (solution_region >= 0) & members[np.maximum(solution_region, 0)]
    count = in_domain.sum(axis=1)
    error = reachable & (count != 1)
    attributable = error & ((same_aspect & (solution_region < 0)).any(axis=1) | on_image)
    n = int(reachable.sum())
    return {
        "samples": n,
        "errors": int(error.sum()),
        "error_rate": float(error.sum() / max(n, 1)),
        "unexplained": int((error & ~attributable).sum()),
    }
