"""The singular crossing of a case-1 path.

The crossing is built along the kernel of ``A`` at the singular pose
(Nenchev et al.'s singularity-consistent condition): the path reaches the
singular pose and leaves it along ``ker A``.  Where that is not possible
(near a cusp the kernel is tangent to the surface) the path crosses along
its own direction, and the answer says so.  The crossing leaf minimises
the sum of the two (coarse) graph distances.
"""
from __future__ import annotations

import numpy as np

from kinematics import det_a, jacobian_matrices

from .graph import AllowedSet
from .metric import near, unwrap
from .search import candidates, corridor_route, crossing_route
from .smoothing import Checker, discretise, keep_inside, polyline, refine_near_singular, shortcut
from .types import NENCHEV, SingularCrossing
from .unchecked import det_signs, joints_of

__all__ = ["crossing_paths", "singular_crossing"]

_CROSSING_TRIES = 3


def _kernel(geometry, pose, length):
    """Kernel direction of A at a pose, as (dx, dy, dphi), unit in the metric."""
    a, _ = jacobian_matrices(geometry, pose[None])
    scaled = a[0] / np.array([1.0, 1.0, length])  # A for the coordinates (x, y, L phi)
    _, _, vt = np.linalg.svd(scaled)
    return vt[-1] / np.array([1.0, 1.0, length])


def _bisect_singular(geometry, lo, hi, sign_lo):
    """A pose on the segment lo -> hi where det A vanishes (det A has sign sign_lo at lo)."""
    for _ in range(4):
        t = np.linspace(0.0, 1.0, 33)
        points = lo + t[:, None] * (hi - lo)
        signs = det_signs(geometry, points)
        if np.any(signs == 0):
            return points[int(np.nonzero(signs == 0)[0][0])]
        k = int(np.nonzero(signs != sign_lo)[0][0])
        lo, hi = points[k - 1], points[k]
    return 0.5 * (lo + hi)


def _crossing(graph, chain, sign_before, step):
    """Singular pose along a short unwrapped chain of points, and the points either side.

    Returns (q_before, singular, q_after, along_kernel, alignment) or None.
    """
    geometry, length = graph.geometry, graph.length
    samples = discretise(chain, 0.125 * graph.finest_edge, length)
    signs = det_signs(geometry, samples)
    if signs[0] != sign_before or not np.any(signs == -sign_before):
        return None
    k = int(np.nonzero(signs != sign_before)[0][0])
    singular = samples[k] if signs[k] == 0 else _bisect_singular(geometry, samples[k - 1], samples[k],
                                                                   sign_before)
    direction = samples[min(k + 1, len(samples) - 1)] - samples[k - 1]
    scale = np.array([1.0, 1.0, length])
    epsilon = min(0.5 * step, 0.25 * graph.finest_edge)
    kernel = _kernel(geometry, singular, length)
    norm = np.linalg.norm(direction * scale)
    alignment = float(abs((direction * scale) @ (kernel * scale)) / norm) if norm > 0 else 0.0
    if (kernel * scale) @ (direction * scale) < 0:
        kernel = -kernel
    unit = direction / max(norm, 1e-300)
    candidates = [(singular - e * kernel, singular + e * kernel, True)
                  for e in (epsilon, 0.5 * epsilon, 0.25 * epsilon)]
    candidates.append((singular - epsilon * unit, singular + epsilon * unit, False))
    both = np.array([p for qa, qb, _ in candidates for p in (qa, qb)])
    signs = det_signs(geometry, both).reshape(-1, 2)
    inside = geometry.within_limits(joints_of(geometry, both)).reshape(-1, 2)
    for (qa, qb, along), s, ins in zip(candidates, signs, inside):
        if s[0] == sign_before and s[1] == -sign_before and ins.all():
            return qa, singular, qb, along, (1.0 if along else alignment)
    return None



def crossing_paths(graph, start, goal, leaves_se, aspects, signs, step, limit_band=False):
    """Case 1: paths through the cheapest crossings, one after another.

    Yields (unwrapped points, crossing index, along_kernel, alignment) for
    each of the ``_CROSSING_TRIES`` cheapest crossings (by their coarse
    route) where a crossing point is found: the caller takes the first that
    verifies, and a path that fails verification (one that runs along the
    singular surface, where continuation loses its branch) gives way to
    the next crossing.
    """
    key_a, key_b = AllowedSet(aspects[0], limit_band=limit_band), AllowedSet(aspects[1], limit_band=limit_band)
    crossable, near_a, near_b = graph.crossable(aspects[0], aspects[1])
    if not len(crossable):
        return
    # Each side starts in the piece of its aspect that holds the most crossable leaves' neighbours.
    ends = []
    for key, pose, leaf, neighbours in ((key_a, start, leaves_se[0], near_a), (key_b, goal, leaves_se[1], near_b)):
        piece, sizes = graph.pieces(key)
        found = candidates(graph, pose, int(leaf), graph.mask(key))
        if not len(found):
            return
        near_piece = piece[graph.coarse.node[neighbours]]
        reach = np.bincount(near_piece[near_piece >= 0], minlength=len(sizes))
        labels = piece[graph.coarse.node[found]]
        score = np.where(labels >= 0, reach[np.maximum(labels, 0)], -1)
        ends.append(int(found[np.argmax(score)]) if score.max() > 0 else int(found[0]))
    source, target = ends
    off = np.zeros(len(crossable), bool)
    for _ in range(_CROSSING_TRIES):
        chosen = crossing_route(graph, key_a, key_b, source, target, off)
        if chosen is None:
            return
        k, corridor_a, corridor_b = chosen
        off[k] = True
        first = corridor_route(graph, corridor_a, source, near_a[k])
        second = corridor_route(graph, corridor_b, near_b[k], target)
        if first is None or second is None:  # pragma: no cover - a corridor is connected
            continue
        centre = graph.centres_of([crossable[k]])[0]
        va = polyline(graph, first, start, centre)[:-1]
        vb = polyline(graph, second, centre, goal)[1:]
        chain = unwrap([va[-1], centre, vb[0]], graph.period)
        found = _crossing(graph, chain, signs[0], step)
        if found is None:
            continue
        qa, ps, qb, along, alignment = found
        va = np.vstack([va, near(qa, va[-1], graph.period)])
        ps = near(ps, va[-1], graph.period)
        vb = unwrap(np.vstack([near(qb, ps, graph.period), vb]), graph.period)
        va = shortcut(va, Checker(graph, key_a, signs[0]), step, graph.length)
        vb = shortcut(vb, Checker(graph, key_b, signs[1]), step, graph.length)
        pa = refine_near_singular(graph, discretise(va, step, graph.length), step)
        pb = refine_near_singular(graph, discretise(vb, step, graph.length), step)
        pa = keep_inside(graph.geometry, pa, step, graph.length)
        pb = keep_inside(graph.geometry, pb, step, graph.length)
        pb = unwrap(np.vstack([ps, pb]), graph.period)[1:]
        yield np.vstack([pa, ps[None], pb]), len(pa), along, alignment


def singular_crossing(graph, points, joints, index, signs, along, alignment) -> SingularCrossing:
    """The crossing at ``points[index]`` of a case-1 path (points unwrapped, shape (m, 3))."""
    return SingularCrossing(
        index=int(index), pose=near(points[index], np.zeros(3), graph.period), joints=joints[index].copy(),
        det_a=float(det_a(graph.geometry, points[index:index + 1])[0]),
        det_sign_before=int(signs[0]), det_sign_after=int(signs[1]),
        kernel=_kernel(graph.geometry, points[index], graph.length),
        along_kernel=bool(along), kernel_alignment=float(alignment),
        note=NENCHEV + (" The planned path crosses along the kernel of A." if along else
                        " Here the path could not cross along the kernel (near a cusp the kernel is "
                        "tangent to the surface), so this crossing is not singularity-consistent."))
