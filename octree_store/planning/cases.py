"""The case of a start/goal pair, and the search, smoothing and verification of its path.

The labels are those of :meth:`Analysis.classify_arrays` (which gives a pose
in a boundary leaf point labels); a label still missing is taken from the
nearest labelled leaf.  Either way the reason says so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinematics import InputError
from kinematics.tracking import START_TOLERANCE

from ..answers import PoseInfo
from .crossing import crossing_paths, singular_crossing
from .direct import direct_joint_motion, pose_argument
from .events import characteristic_events
from .graph import AllowedSet, PlanningGraph, planning_graph
from .metric import near, pose_distance, wrap
from .search import entries, nearest, route
from .smoothing import (MAX_PATH_POINTS, MIN_STEP_FRACTION, Checker, PathTooLong, chord_pieces, discretise,
                        keep_inside, polyline, refine_near_singular, shortcut)
from .types import CrossingCondition, EventKind, Plan, PlanEvent, SingularCrossing
from .unchecked import joints_of, normalized_det
from .verify import SINGULAR, verify

__all__ = ["plan"]

_GOAL_TOLERANCE = 1e-6   # "equals the goal", times L


@dataclass(frozen=True)
class _PoseLabels:
    """Labels of one classified pose for the case decision (-1 where unknown).

    ``snapped``: a label comes from the point labels of a boundary leaf or
    from the nearest labelled leaf.
    """

    component: int
    aspect: int
    region: int
    domains: tuple[int, ...]
    snapped: bool


@dataclass(frozen=True)
class _Path:
    """A path found and verified: ``points`` (unwrapped) and ``joints`` of shape (m, 3).

    ``events`` are ``(index, kind)`` in path order; ``domain`` is the
    uniqueness domain it was searched in (None: the aspect); ``crossing``
    the singular crossing of a case-1 path.
    """

    points: np.ndarray
    joints: np.ndarray
    events: tuple[tuple[int, EventKind], ...]
    verified: bool
    why: str
    domain: int | None = None
    crossing: SingularCrossing | None = None


@dataclass(frozen=True)
class _Answer:
    """The case and path of a pair, before the poses' classification and the direct motion are added."""

    case: int
    reason: str
    connected: bool
    path: _Path | None = None

    def singularity(self):
        """The plan's ``singularity``: for case 1 the crossing (the condition alone without one), else None."""
        if self.case != 1:
            return None
        crossing = self.path.crossing if self.path is not None else None
        return crossing if crossing is not None else CrossingCondition()


def plan(analysis, start, goal, *, max_step=None) -> Plan:
    """Plan and verify a path from start to goal.

    Parameters
    ----------
    analysis : Analysis
    start, goal : array-like, shape (3,)
        Poses ``[x, y, phi]``.
    max_step : float, optional
        Largest distance between consecutive path points in the metric
        ``sqrt(dx^2 + dy^2 + (L dphi)^2)``; by default half the smallest edge
        of the finest leaves, in that metric.  At least ``1e-3 L``.

    Returns
    -------
    Plan
        Where the labels say case 2 but the straight joint motion arrives,
        or case 3 and it does not, the reason says so.

    Raises
    ------
    ValueError
        On a malformed pose or max_step.
    """
    start = pose_argument(start, "start")
    goal = pose_argument(goal, "goal")
    graph = planning_graph(analysis)
    step = _step(max_step, graph)
    arrays = analysis.classify_arrays(np.stack([start, goal]))
    direct = direct_joint_motion(analysis.geometry, arrays["pose"][0], arrays["pose"][1])
    answer = _plan_case(analysis, graph, arrays, step)
    reason = answer.reason
    arrives = direct.outcome == "arrives"
    if answer.case == 2 and arrives:
        reason += (" The straight joint motion IK(start) -> IK(goal) nevertheless arrives at the goal: "
                   "the labels separate the poses, the kinematics along that segment do not.")
    elif answer.case == 3 and not arrives:
        reason += (f" The straight joint motion IK(start) -> IK(goal) does not arrive (outcome "
                   f"{direct.outcome}): case 3 guarantees the returned path within the domain, "
                   "not the straight joint motion.")
    path = answer.path
    events: tuple[PlanEvent, ...] = ()
    if path is None:
        workspace_path, joint_path = np.zeros((0, 3)), np.zeros((0, 3))
    else:
        workspace_path = np.array(path.points, float)
        workspace_path[:, 2] = wrap(workspace_path[:, 2], graph.period)
        joint_path = np.asarray(path.joints, float)
        events = tuple(PlanEvent(index, kind, workspace_path[index].copy()) for index, kind in path.events)
    return Plan(case=answer.case, reason=reason,
                start=PoseInfo.from_arrays(arrays, 0), goal=PoseInfo.from_arrays(arrays, 1),
                connected=answer.connected, workspace_path=workspace_path, joint_path=joint_path, events=events,
                verified=bool(path is not None and path.verified), max_step=float(step),
                singularity=answer.singularity(), direct_joint_motion=direct)


def _step(value, graph):
    if value is None:
        return graph.default_step
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise InputError("max_step", "max_step must be a number")
    try:
        step = float(value)
    except (TypeError, ValueError):
        raise InputError("max_step", "max_step must be a number") from None
    if not math.isfinite(step) or step <= 0:
        raise InputError("max_step", "max_step must be a positive finite number")
    smallest = MIN_STEP_FRACTION * graph.length
    if step < smallest:
        raise InputError("max_step", f"max_step must be at least {smallest:.3g} ({MIN_STEP_FRACTION:g} L)")
    return step


def _labels(graph: PlanningGraph, arrays, i, leaf) -> _PoseLabels:
    """Labels of one classified pose; missing ones are taken from the nearest labelled leaf."""
    pose = arrays["pose"][i]
    component, aspect = int(arrays["component"][i]), int(arrays["aspect"][i])
    region, snapped = int(arrays["basic_region"][i]), bool(arrays["on_boundary"][i])
    if component < 0:
        found = nearest(graph, pose, leaf, graph.component_mask())
        component = int(graph.component[found]) if found >= 0 else -1
        snapped = True
    if aspect < 0:
        found = nearest(graph, pose, leaf, graph.sign_mask(int(np.sign(arrays["det_a"][i]))))
        aspect = int(graph.aspect[found]) if found >= 0 else -1
        snapped = True
    if region < 0 and aspect >= 0:
        found = nearest(graph, pose, leaf, graph.labelled_mask(aspect))
        region = int(graph.region[found]) if found >= 0 else -1
        snapped = True
    domains = (tuple(np.nonzero(graph.membership[:, region])[0].tolist())
               if region >= 0 and graph.membership.size else ())
    return _PoseLabels(component, aspect, region, domains, snapped)


def _outside_reason(geometry, joints, which):
    """Why a pose whose joint vector ``joints`` (3,) is outside the limits, or has none, is outside the workspace."""
    if np.isnan(joints).any():
        leg = int(np.nonzero(np.isnan(joints))[0][0])
        return (f"The {which} pose is outside the workspace: leg {leg + 1} cannot reach its platform point in "
                f"the working mode {list(geometry.working_mode)}.")
    lower, upper = geometry.joint_box()
    low = joints < lower
    leg = int(np.nonzero(low | (joints > upper))[0][0])
    bound = "below" if low[leg] else "above"
    return (f"The {which} pose is outside the workspace: leg {leg + 1} would need {geometry.joint_noun} "
            f"{joints[leg]:.4g}, {bound} its limits [{lower[leg]:g}, {upper[leg]:g}].")


def _same_aspect_siblings(geometry, arrays):
    """Whether the goal is a same-aspect FK sibling of the start: same joints, same det sign, another pose."""
    length = geometry.characteristic_length
    joints, signs = arrays["joints"], np.sign(arrays["det_a"])
    return bool(np.abs(joints[0] - joints[1]).max() <= START_TOLERANCE * length and signs[0] == signs[1] != 0
                and pose_distance(geometry, arrays["pose"][0], arrays["pose"][1]) > _GOAL_TOLERANCE * length)


def _plan_case(analysis, graph, arrays, step) -> _Answer:
    """The case, path and verification of a classified start/goal pair."""
    geometry = analysis.geometry
    start, goal = arrays["pose"][0].copy(), arrays["pose"][1].copy()
    for i, which in enumerate(("start", "goal")):
        if not arrays["in_workspace"][i]:
            return _Answer(0, _outside_reason(geometry, arrays["joints"][i], which), False)
    leaf = analysis.tree.locate(np.stack([start, goal]))
    lab = [_labels(graph, arrays, i, leaf[i]) for i in range(2)]
    snapped = [w for w, entry in zip(("start", "goal"), lab) if entry.snapped]
    note = ""
    if snapped:
        note = (f" ({' and '.join(snapped)} pose in an unlabelled boundary leaf: labels taken from the "
                "nearest labelled leaf)")
    singular = np.abs(normalized_det(geometry, np.stack([start, goal]))) <= SINGULAR
    if singular.any():
        which = " and ".join(w for w, flag in zip(("start", "goal"), singular) if flag)
        note += f" (the {which} pose is singular, so its assembly mode is not defined)"
    if min(lab[0].component, lab[1].component) < 0 or lab[0].component != lab[1].component:
        return _Answer(0, f"The poses lie in different workspace components ({lab[0].component} and "
                       f"{lab[1].component}), so no path joins them{note}.", False)
    aspects = (lab[0].aspect, lab[1].aspect)
    if min(aspects) < 0:
        signs = np.sign(arrays["det_a"])
        return _Answer(1 if signs[0] != signs[1] else 2,
                       f"The analysis gives no aspect to the {'start' if aspects[0] < 0 else 'goal'} pose, so no "
                       f"path was planned{note}.", True)
    # A pose and its same-aspect FK sibling are never in one uniqueness domain
    # (IK would not be one-to-one on it), whatever the labels say.
    siblings = _same_aspect_siblings(geometry, arrays)
    if aspects[0] != aspects[1]:
        case = 1
    else:
        case = 3 if set(lab[0].domains) & set(lab[1].domains) and not siblings else 2
    try:
        if case == 1:
            return _plan_singular(graph, start, goal, leaf, aspects, step, note)
        return _plan_regular(graph, start, goal, leaf, aspects[0], lab, step, note, siblings)
    except PathTooLong:
        return _Answer(case, f"The path would need more than {MAX_PATH_POINTS} points at max_step {step:g}{note}.",
                       True)


def _finish(points, start, goal, period):
    """Points with the exact start and goal at their ends (phi next to the path's)."""
    points = np.array(points, float)
    points[0] = near(start, points[0], period)
    points[-1] = near(goal, points[-1], period)
    return points


def _plan_within(graph, start, goal, leaves_se, allowed: AllowedSet, sign, step):
    """Cases 2 and 3: a discretised unwrapped path within an allowed set, or None."""
    checker = Checker(graph, allowed, sign)
    a, b = start, near(goal, start, graph.period)
    if checker.segments(a[None], b[None], chord_pieces(a, b, step, graph.length)[None])[0]:
        vertices = np.array([a, b])
    else:
        ends = entries(graph, allowed, (start, goal), leaves_se)
        if ends is None:
            return None
        leaves = route(graph, allowed, *ends)
        if leaves is None:
            return None
        vertices = shortcut(polyline(graph, leaves, start, goal), checker, step, graph.length)
    points = discretise(vertices, step, graph.length)
    points = refine_near_singular(graph, points, step)
    return keep_inside(graph.geometry, points, step, graph.length)


def _regular_head(aspect, lab, note, siblings):
    """The reason's opening for case 2."""
    orphans = [w for w, entry in zip(("start", "goal"), lab) if entry.region >= 0 and not entry.domains]
    gap = (f"; the analysis puts the {' and '.join(orphans)} pose's basic region in no uniqueness domain"
           if orphans else "")
    domains = f"start in {list(lab[0].domains)}, goal in {list(lab[1].domains)}"
    if siblings:
        clash = (f"; the labels ({domains}) share a domain, which this overrides"
                 if set(lab[0].domains) & set(lab[1].domains) else f" ({domains})")
        return (f"The goal is a same-aspect FK sibling of the start (the same joint values, another pose, "
                f"in aspect {aspect}): no uniqueness domain holds both, since IK is one-to-one on a "
                f"domain{clash}, so a non-singular change of assembly mode is needed, around a cusp"
                f"{note}{gap}")
    return (f"Both poses lie in aspect {aspect} but no uniqueness domain holds both ({domains}): a "
            f"non-singular change of assembly mode is needed, crossing characteristic surfaces{note}{gap}")


def _plan_regular(graph, start, goal, leaf, aspect, lab, step, note, siblings) -> _Answer:
    common = [] if siblings else sorted(set(lab[0].domains) & set(lab[1].domains))
    sign = int(graph.aspect_sign[aspect])
    if common:
        case = 3
        # The domain's leaves, then with the limit band, then (leaving the domain) the aspect.
        attempts = [AllowedSet(aspect, d) for d in common[:2]]
        attempts += [AllowedSet(aspect, d, limit_band=True) for d in common[:2]]
        attempts += [AllowedSet(aspect, limit_band=True)]
    else:
        case = 2
        head = _regular_head(aspect, lab, note, siblings)
        attempts = [AllowedSet(aspect), AllowedSet(aspect, limit_band=True)]
    best = None
    for allowed in attempts:
        points = _plan_within(graph, start, goal, leaf, allowed, sign, step)
        if points is None:
            continue
        points, event_idx, _ = characteristic_events(graph, points, None)
        points = _finish(points, start, goal, graph.period)
        joints = joints_of(graph.geometry, points)
        ok, why = verify(graph, points, joints, sign)
        if best is None or ok:
            best = _Path(points, joints, tuple((k, "characteristic_surface") for k in event_idx), ok, why,
                         allowed.domain)
        if ok:
            break
    if case == 3:
        if best is not None and best.domain is None:
            head = (f"Both poses lie in uniqueness domain {common[0]} of aspect {aspect}, but no path was "
                    f"found within the domain's leaves, so the path leaves the domain through the aspect{note}")
        else:
            domain = best.domain if best is not None else common[0]
            head = (f"Both poses lie in uniqueness domain {domain} of aspect {aspect}: the robot keeps its "
                    f"assembly mode along a path within the domain{note}")
    if best is None:
        return _Answer(case, f"{head}; no path was found within the allowed leaves.", True)
    reason = f"{head}." if best.verified else f"{head}; the path found failed verification ({best.why})."
    return _Answer(case, reason, True, best)


def _plan_singular(graph, start, goal, leaf, aspects, step, note) -> _Answer:
    signs = (int(graph.aspect_sign[aspects[0]]), int(graph.aspect_sign[aspects[1]]))
    head = (f"The poses lie in different aspects ({aspects[0]} and {aspects[1]}, det A of opposite "
            f"signs): a singular change of assembly mode is needed, and the path crosses det A = 0 once{note}")
    if signs[0] != -signs[1]:
        return _Answer(1, f"{head}; the two aspects have the same det A sign, so no single crossing "
                       "joins them.", True)
    best = None
    for limit_band in (False, True):
        for points, c, along, alignment in crossing_paths(graph, start, goal, leaf, aspects, signs, step, limit_band):
            points, event_idx, old_to_new = characteristic_events(graph, points, (c - 1, c + 1))
            c = int(old_to_new[c])
            points = _finish(points, start, goal, graph.period)
            joints = joints_of(graph.geometry, points)
            ok, why = verify(graph, points, joints, signs[0], crossing=c)
            if best is None or ok:
                crossings: list[tuple[int, EventKind]] = [(k, "characteristic_surface") for k in event_idx if k != c]
                events = sorted([*crossings, (c, "singularity")], key=lambda event: event[0])
                best = _Path(points, joints, tuple(events), ok, why,
                             crossing=singular_crossing(graph, points, joints, c, signs, along, alignment))
            if ok:
                break
        if best is not None and best.verified:
            break
    if best is None:
        return _Answer(1, f"{head}; no crossing path was found.", True)
    reason = f"{head}." if best.verified else f"{head}; the path found failed verification ({best.why})."
    return _Answer(1, reason, True, best)
