"""Compiled kernels of the roots of E, the 3-RPR's sextic in ``tan(phi / 2)``: counts, certified box counts, FK.

- :func:`root_counts`: the number of real roots of E for each joint vector,
  certified by Bernstein subdivision on the charts of the circle (or
  undecided);
- :func:`box_root_counts`: the same count for every joint vector of a box
  of leg lengths, by interval arithmetic on the Bernstein coefficients;
- :func:`fast_solutions`: the forward kinematics' fast path, the roots
  isolated, refined and turned into poses, with :func:`own_solutions`.

The elbow families' forward kinematics (:mod:`kinematics._elbow_kernels`)
runs the same isolation on E of their elbows.  The shared machinery (chunks
of rows on all cores, Newton's method on the legs) is
:mod:`kinematics._kernels`'.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ._kernels import FK_ROWS, JIT_OPTIONS, POLISH_TARGET, in_row_chunks, newton_from, rotated_arms

__all__ = ["root_counts", "box_root_counts", "fast_solutions", "own_solutions"]


# Certified root counting (the isolation of :func:`fast_solutions` without the roots):
# intervals still undecided at this many halvings, or holding a root at
# more halvings than _NARROW_LEVEL (two roots closer than about 1e-3 rad, a
# near double root where FK would merge or polish poses with care), send
# their joint vector to the full solver.
_COUNT_LEVELS = 12
_NARROW_LEVEL = 10
_MAX_INTERVALS = 256


@njit(**JIT_OPTIONS)
def _chart_bernstein(real, row, to_bernstein, charts, chart, out, slot):
    """Bernstein coefficients of one chart's ``P(t)``, from row ``row`` of E's real coefficients, into ``out[slot]``.

    Arrays and indices rather than row views: a view is reference counted.
    """
    for i in range(7):
        total = 0.0
        for k in range(7):
            total += to_bernstein[i * charts + chart, k] * real[row, k]
        out[slot, i] = total


@njit(**JIT_OPTIONS)
def _halve(b, k, out, left, right):
    """De Casteljau at the midpoint: the halves of interval ``b[k]`` into ``out[left]`` and ``out[right]``.

    ``b[k]`` is spent.
    """
    out[left, 0], out[right, 6] = b[k, 0], b[k, 6]
    for step in range(1, 7):
        for i in range(7 - step):
            b[k, i] = 0.5 * (b[k, i] + b[k, i + 1])
        out[left, step], out[right, 6 - step] = b[k, 0], b[k, 6 - step]


@njit(**JIT_OPTIONS)
def _interval_roots(b, k, margin):
    """0 or 1 certified roots in the Bernstein interval ``b[k]``, or -1 when undecided."""
    changes = 0
    for i in range(7):
        if abs(b[k, i]) <= margin:
            return -1
        if i and (b[k, i] > 0.0) != (b[k, i - 1] > 0.0):
            changes += 1
    return changes if changes <= 1 else -1


def root_counts(real, margin, to_bernstein, charts, max_solutions):
    """Certified number of roots of E on the circle per joint vector, and whether it is undecided.

    Parameters
    ----------
    real : array, shape (n, 7)
        Real coefficients ``[c0, alpha1, beta1, ...]`` of E.
    margin : array, shape (n,)
        Rounding margin of the Bernstein coefficients.
    to_bernstein : array, shape (7 * charts, 7)
        ``forward._TO_BERNSTEIN``.

    Returns
    -------
    count : array of int, shape (n,)
    undecided : array of bool, shape (n,)
        Rows whose count this kernel does not certify (the full solver decides).
    """
    return in_row_chunks(lambda start, stop: _root_counts(real[start:stop], margin[start:stop], to_bernstein,
                                                          charts, max_solutions), len(real), FK_ROWS)


@njit(**JIT_OPTIONS)
def _root_counts(real, margin, to_bernstein, charts, max_solutions):
    """:func:`root_counts` on one chunk of rows."""
    n = real.shape[0]
    count = np.zeros(n, dtype=np.int64)
    undecided = np.zeros(n, dtype=np.bool_)
    stack = np.empty((2 * _COUNT_LEVELS + 2, 7))
    levels = np.empty(2 * _COUNT_LEVELS + 2, dtype=np.int64)
    b = np.empty((1, 7))
    # Indices passed to the shared callees are int64, never literals: numba
    # compiles a callee again for each literal argument (here and below).
    first = np.int64(0)
    for row in range(n):
        roots = 0
        visited = 0
        bad = False
        for chart in range(charts):
            _chart_bernstein(real, row, to_bernstein, charts, chart, stack, first)
            levels[0] = 0
            top = 1
            while top and not bad:
                top -= 1
                level = levels[top]
                for i in range(7):
                    b[0, i] = stack[top, i]
                visited += 1
                found = _interval_roots(b, first, margin[row])
                if found == 1:
                    roots += 1
                    bad = level > _NARROW_LEVEL
                elif found == -1:
                    if level == _COUNT_LEVELS or visited > _MAX_INTERVALS:
                        bad = True
                        break
                    _halve(b, first, stack, top, top + 1)
                    levels[top] = levels[top + 1] = level + 1
                    top += 2
            if bad:
                break
        count[row] = roots
        undecided[row] = bad or roots % 2 == 1 or roots > max_solutions
    return count, undecided


# Certified root counts over joint boxes (``forward.fixed_base_box_counts``): the
# Bernstein test on the coefficients of every polynomial of a box.  Halvings of
# an arc and intervals tried per chart set; the split points tried, in order,
# until the polynomials' value there has a certain sign (a root that the box
# spreads over a fixed split point would leave both halves undecided for ever).
_BOX_LEVELS = 7
_BOX_INTERVALS = 40
_SPLITS = np.array([0.5, 0.375, 0.625, 0.25, 0.75, 0.4375, 0.5625, 0.3125, 0.6875, 0.125, 0.875, 0.1875, 0.8125,
                    0.0625, 0.9375])
# The Bernstein basis of degree 6 at each split point: the value there is one weighted sum.
_SPLIT_BASIS = np.array([[math.comb(6, k) * s**k * (1.0 - s) ** (6 - k) for k in range(7)] for s in _SPLITS])
# Parts of a coefficient: its value at the box's centre, its gradient in r
# (3), the coefficients of dw2^2, dw2 dw3 and dw3^2 (w_i = r_i - r_1): the
# coefficient is exactly this quadratic in the offset from the centre.
_PARTS = 7


@njit(**JIT_OPTIONS)
def _box_radius(c, k, sign, other, half, reach, margin):
    """Bound of |coefficient k (minus ``other`` when ``sign``) - its centre value| over the box, rounding included."""
    total = margin
    for j in range(1, 4):
        total += abs(c[k, j] - sign * c[other, j]) * half[j - 1]
    total += abs(c[k, 4] - sign * c[other, 4]) * reach[0] * reach[0]
    total += abs(c[k, 5] - sign * c[other, 5]) * reach[0] * reach[1]
    total += abs(c[k, 6] - sign * c[other, 6]) * reach[1] * reach[1]
    return total


@njit(**JIT_OPTIONS)
def _certain_sign(c, k, sign, other, half, reach, margin):
    """+1 or -1: the sign of coefficient k (minus ``other`` when ``sign``) on the whole box, 0 when uncertain."""
    value = c[k, 0] - sign * c[other, 0]
    if abs(value) <= _box_radius(c, k, sign, other, half, reach, margin):
        return 0
    return 1 if value > 0.0 else -1


@njit(**JIT_OPTIONS)
def _box_interval_roots(c, half, reach, margin):
    """0 or 1 roots for every polynomial of the box in the Bernstein interval ``c`` (7, parts), -1 undecided
    (-2 when a value at an end is of uncertain sign).

    The values at the ends (the end coefficients) must have a certain sign.
    Ends of one sign: no root when every coefficient has that sign.  Ends
    of opposite signs: one root when the differences of consecutive
    coefficients all have one certain sign (the polynomial is monotone),
    or by Descartes' rule when the certain signs change once and an
    uncertain coefficient lies only between two of opposite signs (it adds
    no change whatever its sign).
    """
    zero = np.int64(0)
    sign = np.empty(7, dtype=np.int64)
    changes = 0
    for k in range(7):
        sign[k] = _certain_sign(c, np.int64(k), 0.0, zero, half, reach, margin)
        if k and sign[k] * sign[k - 1] < 0:
            changes += 1
    first, last = sign[0], sign[6]
    if first == 0 or last == 0:
        return -2
    if changes <= 1 and (sign != 0).all():
        return changes
    if first == last:
        # Two roots or none: only the splits tell.
        return -1
    # The derivative's Bernstein coefficients are the differences, times 6.
    slope = _certain_sign(c, np.int64(1), 1.0, zero, half, reach, 2.0 * margin)
    monotone = slope != 0
    k = np.int64(2)
    while monotone and k < 7:
        monotone = _certain_sign(c, k, 1.0, k - 1, half, reach, 2.0 * margin) == slope
        k += 1
    if monotone:
        return 1
    changes = 0
    previous = first
    for k in range(1, 7):
        if sign[k] == 0:
            if sign[k + 1] == 0 or sign[k + 1] == previous:
                return -1
            continue
        if sign[k] != previous:
            changes += 1
        previous = sign[k]
    return changes if changes <= 1 else -1


@njit(**JIT_OPTIONS)
def _box_split_point(c, half, reach, margin, work):
    """The first of ``_SPLITS`` where the polynomials' value has a certain sign (else 0.5)."""
    zero = np.int64(0)
    for option in range(_SPLITS.shape[0]):
        for j in range(_PARTS):
            total = 0.0
            for k in range(7):
                total += _SPLIT_BASIS[option, k] * c[k, j]
            work[0, j] = total
        if _certain_sign(work, zero, 0.0, zero, half, reach, margin) != 0:
            return _SPLITS[option]
    return 0.5


@njit(**JIT_OPTIONS)
def _box_halve(c, s, stack, left, right):
    """De Casteljau at ``s`` on every part of ``c`` (7, parts) into ``stack[left]`` and ``stack[right]``.

    ``c`` is spent."""
    for j in range(_PARTS):
        stack[left, 0, j], stack[right, 6, j] = c[0, j], c[6, j]
    for step in range(1, 7):
        for k in range(7 - step):
            for j in range(_PARTS):
                c[k, j] = (1.0 - s) * c[k, j] + s * c[k + 1, j]
        for j in range(_PARTS):
            stack[left, step, j], stack[right, 6 - step, j] = c[0, j], c[6 - step, j]


def box_root_counts(tables, centre, half, margin):
    """Certified number of roots of E on the circle for every joint vector of each box, or -1.

    Parameters
    ----------
    tables : array, shape (sets, 7 * charts, 7)
        Per set of charts, the map from the seven monomials of ``rho^2``
        (``forward._monomials``) to the Bernstein coefficients of each
        chart (row ``i * charts + j``: coefficient i of chart j).
    centre, half : array, shape (m, 3)
        Boxes in ``r = rho^2``: centres and half-widths.
    margin : array, shape (m,)
        Rounding margin of the Bernstein coefficients over each box.

    Returns
    -------
    count : array of int, shape (m,)
        The number of roots, the same for every joint vector of the box;
        -1 where the test does not certify one (no set of charts decides
        every arc).
    """
    return in_row_chunks(lambda start, stop: _box_root_counts(tables, centre[start:stop], half[start:stop],
                                                              margin[start:stop]), len(centre), FK_ROWS)


@njit(**JIT_OPTIONS)
def _box_root_counts(tables, centre, half, margin):
    """:func:`box_root_counts` on one chunk of boxes."""
    n = centre.shape[0]
    sets, rows = tables.shape[0], tables.shape[1]
    charts = rows // 7
    count = np.full(n, -1, dtype=np.int64)
    stack = np.empty((2 * _BOX_LEVELS + 2, 7, _PARTS))
    levels = np.empty(2 * _BOX_LEVELS + 2, dtype=np.int64)
    c = np.empty((7, _PARTS))
    work = np.empty((7, _PARTS))
    h = np.empty(3)
    reach = np.empty(2)
    for box in range(n):
        r1, r2, r3 = centre[box, 0], centre[box, 1], centre[box, 2]
        h[0], h[1], h[2] = half[box, 0], half[box, 1], half[box, 2]
        w2, w3 = r2 - r1, r3 - r1
        # w2 = r2 - r1 and w3 = r3 - r1 move by at most these over the box.
        reach[0], reach[1] = h[0] + h[1], h[0] + h[2]
        for chart_set in range(sets):
            roots = 0
            visited = 0
            ok = True
            at_an_end = False
            for chart in range(charts):
                for i in range(7):
                    t = tables[chart_set, i * charts + chart]
                    # Monomials [1, w2, w3, w2^2, w2 w3, w3^2, r1].
                    stack[0, i, 0] = (t[0] + t[1] * w2 + t[2] * w3 + t[3] * w2 * w2 + t[4] * w2 * w3
                                      + t[5] * w3 * w3 + t[6] * r1)
                    d2 = t[1] + 2.0 * t[3] * w2 + t[4] * w3
                    d3 = t[2] + t[4] * w2 + 2.0 * t[5] * w3
                    stack[0, i, 1] = t[6] - d2 - d3
                    stack[0, i, 2] = d2
                    stack[0, i, 3] = d3
                    stack[0, i, 4], stack[0, i, 5], stack[0, i, 6] = t[3], t[4], t[5]
                levels[0] = 0
                top = 1
                while top:
                    top -= 1
                    level = levels[top]
                    for i in range(7):
                        for j in range(_PARTS):
                            c[i, j] = stack[top, i, j]
                    visited += 1
                    found = _box_interval_roots(c, h, reach, margin[box])
                    if found >= 0:
                        roots += found
                        continue
                    # A root the box spreads over an end of the arc: the next set of charts has it mid-arc.
                    at_an_end = at_an_end or (found == -2 and level == 0)
                    if level == _BOX_LEVELS or visited > _BOX_INTERVALS:
                        ok = False
                        break
                    s = _box_split_point(c, h, reach, margin[box], work)
                    _box_halve(c, s, stack, top, top + 1)
                    levels[top] = levels[top + 1] = level + 1
                    top += 2
                if not ok:
                    break
            if ok:
                count[box] = roots
                break
            if not at_an_end:
                break
    return count


# The forward-kinematics fast path (``forward.forward_kinematics``): the certified
# isolation of the roots of E, their refinement, and the poses.
# Split levels, and undecided intervals allowed per joint vector and level:
# beyond either the joint vector goes to the eigenvalue fallback.
_LEVELS = 40
_MAX_PENDING = 8
# Root refinement: plain Newton iterations on every interval and their
# convergence test, then safeguarded iterations on the rest.
_PLAIN_ITERATIONS = 5
_PLAIN_TOLERANCE = 1e-8
_ROOT_ITERATIONS = 60
_ROOT_TOLERANCE = 4e-15
# When |D| is below this share of the larger squared row norm of the linear
# system the Cramer step is ill-conditioned and skipped; below LINE_CIRCLE
# the line-circle candidates are added.
CRAMER_TOLERANCE = 1e-9
LINE_CIRCLE = 1e-3
# Newton steps on the fast path's candidates.
NEWTON_ITERATIONS = 8
# Two poses closer than this share of the platform's size (phi weighted by
# the size) are one pose.
MERGE_RADIUS = 1e-6
# Candidates per root: Cramer's rule and two line-circle intersections.
_PER_ROOT = 3
# What numpy.nan_to_num makes of an infinity.
_LARGEST = float(np.finfo(np.float64).max)


@njit(**JIT_OPTIONS)
def wrap_phi(phi):
    """``geometry.wrap_angle`` of one angle: into ``[-pi, pi)``."""
    if -math.pi <= phi < math.pi:
        return phi
    wrapped = (phi + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if wrapped >= math.pi else wrapped


@njit(**JIT_OPTIONS)
def _finite(value):
    """``numpy.nan_to_num(value, nan=1e9)`` of one value: infinities to the largest floats."""
    if math.isnan(value):
        return 1e9
    if math.isinf(value):
        return _LARGEST if value > 0 else -_LARGEST
    return value


def own_solutions(solutions, valid, poses):
    """Slot of each pose itself among the FK solutions of its joint vector: the nearest valid one.

    Bit for bit the numpy formulation of ``growth.same_aspect_siblings``:
    the distance over x, y and the wrapped phi gap, each gap's NaN taken
    as 1e9 (``numpy.nan_to_num``), and the first slot of the smallest distance.

    Parameters
    ----------
    solutions : array, shape (k, s, 3)
        FK solutions, NaN where invalid.
    valid : array of bool, shape (k, s)
    poses : array, shape (k, 3)

    Returns
    -------
    slot : array of int64, shape (k,)
        0 where no solution is valid.
    """
    return in_row_chunks(lambda start, stop: _own_solutions(solutions[start:stop], valid[start:stop],
                                                            poses[start:stop]), len(poses))


@njit(**JIT_OPTIONS)
def _own_solutions(solutions, valid, poses):
    """:func:`own_solutions` on one chunk of rows, int64 (k,)."""
    slot = np.zeros(len(poses), np.int64)
    for i in range(len(poses)):
        nearest = np.inf
        for j in range(solutions.shape[1]):
            if valid[i, j]:
                dx = _finite(solutions[i, j, 0] - poses[i, 0])
                dy = _finite(solutions[i, j, 1] - poses[i, 1])
                dphi = wrap_phi(_finite(solutions[i, j, 2] - poses[i, 2]))
                distance = math.sqrt(dx * dx + dy * dy + dphi * dphi)
                if distance < nearest:
                    nearest, slot[i] = distance, j
    return slot


@njit(**JIT_OPTIONS)
def _horner(p, k, u):
    """P and P' at u; ``p[k]`` (7,) ascending powers."""
    value, slope = p[k, 6] * u + p[k, 5], p[k, 6]
    for i in range(4, -1, -1):
        slope = slope * u + value
        value = value * u + p[k, i]
    return value, slope


@njit(**JIT_OPTIONS)
def refine_roots(b, roots, to_centred, p, work):
    """The root of P in each one-root interval, in the centred variable u in ``[-1, 1]``.

    ``b[:roots]`` (roots, 7) holds the intervals' Bernstein coefficients;
    ``p`` (roots, 7) and ``work`` (3, roots) are work space, and the roots
    come back in ``work[0]``.  Plain Newton's method from the zero of the
    Bernstein control polygon, on all intervals in lockstep (independent
    chains the processor overlaps); an iterate that did not settle inside
    its interval starts over with Newton's method safeguarded by bisection.
    """
    u, start, newton = work[0], work[1], work[2]
    for k in range(roots):
        for i in range(7):
            total = 0.0
            for j in range(7):
                total += to_centred[i, j] * b[k, j]
            p[k, i] = total
        # The signs run + ... + - ... - (or the reverse): the polygon crosses
        # zero after the run of b_0's sign.
        cross = -1
        for i in range(7):
            if (b[k, i] > 0.0) == (b[k, 0] > 0.0):
                cross += 1
        left, right = b[k, cross], b[k, cross + 1]
        begin = (cross + left / (left - right)) / 3.0 - 1.0
        start[k] = u[k] = begin if abs(begin) <= 1.0 else 0.0
    for _ in range(_PLAIN_ITERATIONS):
        for k in range(roots):
            value, slope = _horner(p, k, u[k])
            newton[k] = value / slope
            u[k] = u[k] - newton[k]
    for k in range(roots):
        if not (abs(newton[k]) <= _PLAIN_TOLERANCE and abs(u[k]) <= 1.0):
            u[k] = _safeguarded(p, k, b[k, 0] < 0.0, start[k])


@njit(**JIT_OPTIONS)
def _safeguarded(p, k, negative_lo, u):
    """Newton's method safeguarded by bisection on ``[-1, 1]`` from u, on ``p[k]``."""
    lo, hi = -1.0, 1.0
    for _ in range(_ROOT_ITERATIONS):
        value, slope = _horner(p, k, u)
        # Shrink the bracket on the side where P has the sign of P(lo).
        if (value < 0.0) == negative_lo:
            lo = u
        else:
            hi = u
        newton = value / slope
        step = u - newton
        inside = lo <= step <= hi
        u = step if inside else 0.5 * (lo + hi)
        if (inside and abs(newton) <= _ROOT_TOLERANCE) or value == 0.0:
            break
    return u


@njit(**JIT_OPTIONS)
def _copy_row(source, k, target, slot):
    """``target[slot] = source[k]`` for rows of seven, without views."""
    for i in range(7):
        target[slot, i] = source[k, i]


@njit(**JIT_OPTIONS)
def isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, pending, pending_lo, pending_chart,
                 split, split_lo, split_chart, found, found_lo, found_width, found_chart):
    """Certified one-root intervals of E for joint vector ``row``; -1 when it needs the fallback.

    Breadth first over the halvings, each level's left halves before its
    right ones: the order of ``forward``'s batched isolation.  Fills
    ``found`` (k, 7) with the intervals' Bernstein coefficients, and their
    left ends, widths and charts; returns k.  ``pending`` and ``split``
    are work space of ``2 * max(charts, _MAX_PENDING)`` intervals.
    """
    roots = np.int64(0)
    waiting = np.int64(0)
    for chart in range(charts):
        _chart_bernstein(real, row, to_bernstein, charts, chart, pending, waiting)
        pending_lo[waiting], pending_chart[waiting] = -tau, chart
        found_here = _interval_roots(pending, waiting, margin[row])
        if found_here == 1:
            if roots == max_solutions:
                return -1
            _copy_row(pending, waiting, found, roots)
            found_lo[roots], found_width[roots], found_chart[roots] = -tau, 2.0 * tau, chart
            roots += 1
        elif found_here == -1:
            waiting += 1
    width = 2.0 * tau
    for _ in range(_LEVELS):
        if not waiting:
            break
        width *= 0.5
        for k in range(waiting):
            _halve(pending, k, split, k, waiting + k)
            split_lo[k], split_lo[waiting + k] = pending_lo[k], pending_lo[k] + width
            split_chart[k] = split_chart[waiting + k] = pending_chart[k]
        halves, waiting = 2 * waiting, np.int64(0)
        for k in range(halves):
            found_here = _interval_roots(split, k, margin[row])
            if found_here == 1:
                if roots == max_solutions:
                    return -1
                _copy_row(split, k, found, roots)
                found_lo[roots], found_width[roots], found_chart[roots] = split_lo[k], width, split_chart[k]
                roots += 1
            elif found_here == -1:
                # A joint vector with many undecided intervals is no longer
                # worth splitting (E nearly vanishes on a whole arc).
                if waiting == _MAX_PENDING:
                    return -1
                _copy_row(split, k, pending, waiting)
                pending_lo[waiting], pending_chart[waiting] = split_lo[k], split_chart[k]
                waiting += 1
    # Undecided at the last level (a near double root), or an odd count
    # (E is periodic: its sign changes come in pairs).
    if waiting or roots % 2 == 1:
        return -1
    return roots


@njit(**JIT_OPTIONS)
def _candidates(a, u, rho0, rho1, rho2, c, s, usable_length, out):
    """Positions ``Q = B_1 - A_1`` at one angle (``forward._candidate_positions``), into ``out`` (3, 2).

    Returns how many: the Cramer position unless ill-conditioned, then,
    where the two lines are nearly parallel, the better conditioned line's
    two intersections with the leg-1 circle; and whether those are there.
    """
    vx0, vx1 = c * u[0, 0] - s * u[0, 1] - a[0, 0], c * u[1, 0] - s * u[1, 1] - a[1, 0]
    vy0, vy1 = s * u[0, 0] + c * u[0, 1] - a[0, 1], s * u[1, 0] + c * u[1, 1] - a[1, 1]
    sq0 = rho0 * rho0
    norm0, norm1 = vx0 * vx0 + vy0 * vy0, vx1 * vx1 + vy1 * vy1
    r0, r1 = 0.5 * (rho1 * rho1 - sq0 - norm0), 0.5 * (rho2 * rho2 - sq0 - norm1)
    det = vx0 * vy1 - vy0 * vx1
    larger = max(norm0, norm1)
    conditioning = det * det / max(larger * larger, 1e-300)
    k = 0
    if conditioning > CRAMER_TOLERANCE**2:
        out[0, 0], out[0, 1] = (r0 * vy1 - vy0 * r1) / det, (vx0 * r1 - r0 * vx1) / det
        k = 1
    if not conditioning <= LINE_CIRCLE**2:
        return k, False
    vx, vy, r, norm = (vx0, vy0, r0, norm0) if norm0 >= norm1 else (vx1, vy1, r1, norm1)
    length = math.sqrt(norm)
    if not length > usable_length:
        return k, False
    unit_x, unit_y, offset = vx / length, vy / length, r / length
    half = sq0 - offset * offset
    half = math.sqrt(0.0 if half < 0.0 else half)
    out[1, 0], out[1, 1] = offset * unit_x - half * unit_y, offset * unit_y + half * unit_x
    out[2, 0], out[2, 1] = offset * unit_x + half * unit_y, offset * unit_y - half * unit_x
    return k, True


@njit(**JIT_OPTIONS)
def _duplicates(keys, poses, k, length_scale, dropped):
    """Mark in ``dropped`` the candidates equal to an earlier one (``forward._keep_distinct``, one row).

    ``poses`` (k, 3) are sorted by phi.  Only a row with two candidates
    close in phi (the first and last across phi = +-pi) is compared pairwise.
    """
    radius = MERGE_RADIUS * max(length_scale, 1.0)
    phi_radius = radius / max(length_scale, 1e-300)
    close = k > 1 and 2.0 * math.pi - (poses[keys[k - 1], 2] - poses[keys[0], 2]) < phi_radius
    for j in range(1, k):
        close = close or poses[keys[j], 2] - poses[keys[j - 1], 2] < phi_radius
    for j in range(k):
        dropped[j] = False
        if not close:
            continue
        for i in range(j):
            dx = poses[keys[j], 0] - poses[keys[i], 0]
            dy = poses[keys[j], 1] - poses[keys[i], 1]
            dphi = wrap_phi(poses[keys[j], 2] - poses[keys[i], 2]) * length_scale
            if math.sqrt(dx * dx + dy * dy + dphi * dphi) < radius:
                dropped[j] = True
                break


def fast_solutions(real, margin, joints, tol, tables, model_arrays, length_scale, max_solutions):
    """The fast path of ``forward.forward_kinematics``: every real assembly mode from the certified roots of E.

    Parameters
    ----------
    real : array, shape (n, 7)
        Real coefficients ``[c0, alpha1, beta1, ...]`` of E.
    margin : array, shape (n,)
        Rounding margin of the Bernstein coefficients.
    joints : array, shape (n, 3)
    tol : float
        Largest leg-length error of an accepted solution.
    tables : tuple
        ``forward``'s chart tables: to Bernstein form (7 * charts, 7), to
        the centred monomials (7, 7), the charts' centres, their cosines
        and sines (charts,), ``tau = tan(h / 4)``.
    model_arrays : tuple
        ``base``, ``platform`` (3, 2), ``a = A_i - A_1``, ``u = p_i - p_1``
        (2, 2), and the length below which a line's row is unusable.
    length_scale : float
    max_solutions : int

    Returns
    -------
    poses : array, shape (n, max_solutions, 3)
        Sorted by phi, padded with NaN.
    count : array of int, shape (n,)
    det_a, residual : array, shape (n, max_solutions)
    fallback : array of bool, shape (n,)
        Rows this path does not answer (no certified isolation, a root
        without an accepted pose, a pose short of the polishing target);
        their other outputs are to be replaced.
    """
    return in_row_chunks(lambda start, stop: _fast_solutions(real[start:stop], margin[start:stop],
                                                             joints[start:stop], tol, *tables, *model_arrays,
                                                             length_scale, max_solutions), len(real), FK_ROWS)


@njit(**JIT_OPTIONS)
def _fast_solutions(real, margin, joints, tol, to_bernstein, to_centred, centres, centre_cos, centre_sin, tau,
                    base, platform, a, u, usable_length, length_scale, max_solutions):
    """:func:`fast_solutions` on one chunk of rows."""
    n, charts = real.shape[0], centres.shape[0]
    poses = np.full((n, max_solutions, 3), np.nan)
    count = np.zeros(n, dtype=np.int64)
    det_a = np.full((n, max_solutions), np.nan)
    residual = np.full((n, max_solutions), np.nan)
    fallback = np.zeros(n, dtype=np.bool_)
    work = row_work(charts, max_solutions)
    for row in range(n):
        roots = isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, work.pending,
                             work.pending_lo, work.pending_chart, work.split, work.split_lo, work.split_chart,
                             work.found, work.found_lo, work.found_width, work.found_chart)
        if roots < 0:
            fallback[row] = True
            continue
        rho0, rho1, rho2 = joints[row, 0], joints[row, 1], joints[row, 2]
        target = min(POLISH_TARGET * max(max(max(rho0, rho1), rho2), 1.0), tol)
        refine_roots(work.found, roots, to_centred, work.p, work.roots)
        root_angles(work, roots, centres, centre_cos, centre_sin)
        slot, short = poses_of_angles(work, roots, base, platform, a, u, usable_length, length_scale, rho0, rho1,
                                       rho2, np.int64(NEWTON_ITERATIONS), target, tol, max_solutions, poses,
                                       det_a, residual, row)
        count[row] = slot
        # A certified root without an accepted pose, or one that Newton's
        # method left short of its target (a near double root): fallback.
        fallback[row] = slot < roots or short
    return poses, count, det_a, residual, fallback


_RowWork = namedtuple("_RowWork", [
    "pending", "split", "pending_lo", "split_lo", "pending_chart", "split_chart", "found", "found_lo", "found_width",
    "found_chart", "p", "roots", "angles", "positions", "extra", "has_extra", "accepted", "keys", "phi_keys",
    "dropped", "companion"])
"""The work space of one joint vector's solve, allocated once per chunk of rows (:func:`row_work`).

The isolation's intervals (``pending``, ``split``: twice as many as the
charts or ``_MAX_PENDING``), the one-root intervals ``found`` and their
refinement (``p``, ``roots``: the roots come back in ``roots[0]``), the
angles ``[phi, cos, sin]`` of the roots, the candidates' positions, the
accepted poses ``[x, y, phi, det A, residual]`` and their order, and a
companion matrix for the eigenvalue fallback.
"""


@njit(**JIT_OPTIONS)
def row_work(charts, max_solutions):
    """A fresh :data:`_RowWork`."""
    width = 2 * max(charts, _MAX_PENDING)
    candidates = _PER_ROOT * max_solutions
    return _RowWork(np.empty((width, 7)), np.empty((width, 7)), np.empty(width), np.empty(width),
                    np.empty(width, dtype=np.int64), np.empty(width, dtype=np.int64), np.empty((max_solutions, 7)),
                    np.empty(max_solutions), np.empty(max_solutions), np.empty(max_solutions, dtype=np.int64),
                    np.empty((max_solutions, 7)), np.empty((3, max_solutions)), np.empty((max_solutions, 3)),
                    np.empty((_PER_ROOT, 2)), np.empty((max_solutions, 2, 2)), np.empty(max_solutions, dtype=np.bool_),
                    np.empty((candidates, 5)), np.empty(candidates, dtype=np.int64),
                    np.empty(candidates, dtype=np.int64), np.empty(candidates, dtype=np.bool_),
                    np.zeros((6, 6), dtype=np.complex128))


@njit(**JIT_OPTIONS)
def root_angles(work, roots, centres, centre_cos, centre_sin):
    """``work.angles[k] = [phi, cos phi, sin phi]`` of the refined root of each one-root interval k < roots."""
    for root in range(roots):
        lo, step = work.found_lo[root], work.found_width[root]
        t = (lo + 0.5 * step) + 0.5 * step * work.roots[0, root]
        tt = t * t
        cos_half, sin_half = (1.0 - tt) / (1.0 + tt), 2.0 * t / (1.0 + tt)
        chart = work.found_chart[root]
        cm, sm = centre_cos[chart], centre_sin[chart]
        work.angles[root, 0] = wrap_phi(centres[chart] + 2.0 * math.atan(t))
        work.angles[root, 1] = cm * cos_half - sm * sin_half
        work.angles[root, 2] = sm * cos_half + cm * sin_half


@njit(**JIT_OPTIONS)
def poses_of_angles(work, roots, base, platform, a, u, usable_length, length_scale, rho0, rho1, rho2, iterations,
                     target, tol, max_solutions, poses, det_a, residual, row):
    """The accepted poses at the candidate angles ``work.angles[:roots]``, sorted and merged, into row ``row``.

    Every Cramer candidate first, then the line-circle ones (the order that
    breaks ties of phi), each polished by ``iterations`` Newton steps to
    ``target`` and accepted when its residual is within ``tol``.  Returns
    the number of poses written and whether one of them fell short of the target.
    """
    kept = np.int64(0)
    short = False
    for stage in range(_PER_ROOT):
        for root in range(roots):
            if stage == 0:
                cramer, work.has_extra[root] = _candidates(a, u, rho0, rho1, rho2, work.angles[root, 1],
                                                           work.angles[root, 2], usable_length, work.positions)
                work.extra[root, 0, 0], work.extra[root, 0, 1] = work.positions[1, 0], work.positions[1, 1]
                work.extra[root, 1, 0], work.extra[root, 1, 1] = work.positions[2, 0], work.positions[2, 1]
                if not cramer:
                    continue
                qx, qy = work.positions[0, 0], work.positions[0, 1]
            elif work.has_extra[root]:
                qx, qy = work.extra[root, stage - 1, 0], work.extra[root, stage - 1, 1]
            else:
                continue
            c, s = work.angles[root, 1], work.angles[root, 2]
            arm_x, arm_y = rotated_arms(platform, c, s)[:2]
            x, y, phi, res, det, converged = newton_from(
                base, platform, length_scale, base[0, 0] + qx - arm_x, base[0, 1] + qy - arm_y,
                work.angles[root, 0], c, s, rho0, rho1, rho2, iterations, target)
            if res <= tol:
                short = short or not converged
                accepted = work.accepted
                accepted[kept, 0], accepted[kept, 1], accepted[kept, 2] = x, y, wrap_phi(phi)
                accepted[kept, 3], accepted[kept, 4] = det, res
                kept += 1
    # Sorted by phi to 2 pi / 2^40 (forward._table's key), stable.
    keys, accepted = work.keys, work.accepted
    for j in range(kept):
        key = int((accepted[j, 2] + math.pi) * (2.0**40 / (2 * math.pi)))
        work.phi_keys[j] = min(max(key, 0), 2**40 - 1)
        i = j
        while i > 0 and work.phi_keys[keys[i - 1]] > work.phi_keys[j]:
            keys[i] = keys[i - 1]
            i -= 1
        keys[i] = j
    _duplicates(keys, accepted, kept, length_scale, work.dropped)
    slot = 0
    for j in range(kept):
        # Six is the proven bound; anything beyond would be numerical noise.
        if work.dropped[j] or slot == max_solutions:
            continue
        k = keys[j]
        poses[row, slot, 0], poses[row, slot, 1], poses[row, slot, 2] = accepted[k, 0], accepted[k, 1], accepted[k, 2]
        det_a[row, slot], residual[row, slot] = accepted[k, 3], accepted[k, 4]
        slot += 1
    return slot, short
