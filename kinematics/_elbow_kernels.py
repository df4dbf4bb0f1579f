"""Compiled kernels of the elbow families (3-PRR, 3-RRR): inverse kinematics, cell bounds, forward kinematics.

Each takes the family as the tuple ``elbows`` of :mod:`kinematics._kernels`
(``kind, axis, distal, low, mode``):

- :func:`elbow_inverse`, :func:`elbow_corner_joints`: the joints of poses
  and of cells' corners in a working mode;
- :func:`elbow_cell_bounds`, :func:`elbow_cell_serial`: the rigorous status
  of workspace cells and the bounds of the joints over them;
  :func:`elbow_singular_bounds`: over the singular poses in them;
  :func:`elbow_det_definite`: where det A is proved nonzero over them;
- :func:`elbow_joint_elbows`, :func:`elbow_coefficients`,
  :func:`moving_base_solutions`, :func:`tagged_solutions`,
  :func:`elbow_polish`: the forward kinematics, the 3-RPR's on the elbows
  (:mod:`kinematics._root_kernels`), each solution tagged with its working
  mode.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import (FK_ROWS, JIT_OPTIONS, OUTWARD, POLISH_TARGET, PRISMATIC, cell_point, cell_reach_radius,
                       elbow_at, in_row_chunks, leg_ik, leg_reach, newton_one, platform_point, pose_modes,
                       serial_in)
from ._root_kernels import (CRAMER_TOLERANCE, NEWTON_ITERATIONS, isolate_row, poses_of_angles, refine_roots,
                            root_angles, row_work, wrap_phi)

__all__ = ["elbow_inverse", "elbow_corner_joints", "elbow_cell_bounds", "elbow_singular_bounds", "elbow_det_definite",
           "elbow_cell_serial", "elbow_joint_elbows", "tagged_solutions", "elbow_polish", "elbow_coefficients",
           "moving_base_solutions"]


# -- the elbow families' inverse kinematics, cell bounds and forward kinematics ----

def elbow_inverse(elbows, base, platform, poses, mode):
    """Joint vectors of poses (n, 3) in working mode ``mode`` (int64 (3,)), (n, 3); NaN where a leg is out of reach."""
    return in_row_chunks(lambda start, stop: _elbow_inverse(elbows, base, platform, poses[start:stop], mode),
                         len(poses))


@njit(**JIT_OPTIONS)
def _elbow_inverse(elbows, base, platform, poses, mode):
    """:func:`elbow_inverse` on one chunk of poses."""
    kind, axis, distal, low = elbows[0], elbows[1], elbows[2], elbows[3]
    out = np.empty((poses.shape[0], 3))
    for row in range(poses.shape[0]):
        c, s = math.cos(poses[row, 2]), math.sin(poses[row, 2])
        for i in range(3):
            bx, by = platform_point(platform, i, poses[row, 0], poses[row, 1], c, s)
            out[row, i] = leg_ik(kind, base, axis, distal, low, i, mode[i], bx, by)
    return out


def elbow_corner_joints(elbows, base, platform, centres, half_sizes, corner_signs):
    """Joint vectors at the centre and the corners of cells (m, 9, 3), in the elbows' working mode; NaN out of reach."""
    return in_row_chunks(lambda start, stop: _elbow_corner_joints(elbows, base, platform, centres[start:stop],
                                                                  half_sizes[start:stop], corner_signs), len(centres))


@njit(**JIT_OPTIONS)
def _elbow_corner_joints(elbows, base, platform, centres, half_sizes, corner_signs):
    """:func:`elbow_corner_joints` on one chunk of cells."""
    kind, axis, distal, low, mode = elbows
    m = centres.shape[0]
    out = np.empty((m, 9, 3))
    for cell in range(m):
        for point in range(9):
            x, y, phi = cell_point(centres, half_sizes, corner_signs, cell, point)
            c, s = math.cos(phi), math.sin(phi)
            for i in range(3):
                bx, by = platform_point(platform, i, x, y, c, s)
                out[cell, point, i] = leg_ik(kind, base, axis, distal, low, i, mode[i], bx, by)
    return out


def elbow_cell_bounds(elbows, base, platform, high, periodic, centres, half_sizes, with_bounds=True):
    """Rigorous status of cells against an elbow family's workspace, and the bounds of the joints over them.

    Over a cell the platform point ``B_i`` stays within
    ``delta_i = hypot(h_x, h_y) + |p_i| h_phi`` of its place at the centre.
    Interval arithmetic over that disc: the 3-PRR's joint
    ``s = u . (B - A) + w sqrt(b^2 - (n . (B - A))^2)`` from the intervals of
    both projections, the 3-RRR's ``theta = psi - w gamma`` from the interval
    of the direction ``psi`` of ``B - A`` and of ``gamma = acos((a^2 + r^2 -
    b^2) / (2 a r))`` over the interval of ``r = |B - A|`` (``acos`` of a
    function whose one critical point is ``r = sqrt(a^2 - b^2)``).  The
    inverse kinematics exists over the whole cell, over none of it, or the
    cell straddles its boundary (a serial singularity); the limits are
    tested on the interval of the joint over the part where it exists.

    Parameters
    ----------
    elbows : tuple
    base, platform : array, shape (3, 2)
    high : array, shape (3,)
        Upper joint limits (the lower ones are in ``elbows``).
    periodic : array of bool, shape (3,)
        Joints without limits (a crank turning freely).
    centres, half_sizes : array, shape (m, 3)
    with_bounds : bool
        False when only the statuses matter: a crank turning freely has no
        limit to test, and its angle's bounds are not computed (NaN).

    Returns
    -------
    status : array of int8, shape (m,)
        0 outside, 1 inside, 2 straddling.
    lower, upper : array, shape (m, 3)
        Bounds of each joint over the part of the cell where it exists;
        NaN where it exists nowhere.  A crank angle's interval starts in
        ``[low, low + 2 pi)`` and may end beyond it.
    serial : array of bool, shape (m,)
        The cell may hold a serial singularity: some leg's inverse
        kinematics exists over part of it only (:func:`elbow_cell_serial`).
    """
    return in_row_chunks(lambda start, stop: _elbow_cell_bounds(elbows, base, platform, high, periodic,
                                                                centres[start:stop], half_sizes[start:stop],
                                                                with_bounds), len(centres))


@njit(**JIT_OPTIONS)
def _elbow_cell_bounds(elbows, base, platform, high, periodic, centres, half_sizes, with_bounds):
    """:func:`elbow_cell_bounds` on one chunk of cells."""
    kind, axis, distal, low, mode = elbows
    m = centres.shape[0]
    status = np.empty(m, dtype=np.int8)
    lower, upper = np.empty((m, 3)), np.empty((m, 3))
    serial = np.zeros(m, dtype=np.bool_)
    two_pi = 2.0 * math.pi
    for cell in range(m):
        c, s = math.cos(centres[cell, 2]), math.sin(centres[cell, 2])
        planar = math.hypot(half_sizes[cell, 0], half_sizes[cell, 1])
        inside, outside = True, False
        for i in range(3):
            bx, by = platform_point(platform, i, centres[cell, 0], centres[cell, 1], c, s)
            dx, dy = bx - base[i, 0], by - base[i, 1]
            delta = cell_reach_radius(platform, i, planar, half_sizes[cell, 2], dx, dy, distal[i])
            everywhere, nowhere = leg_reach(kind, axis, distal[i], i, dx, dy, delta)
            if nowhere or not (with_bounds or not periodic[i]):
                lo = hi = np.nan
            else:
                lo, hi = _leg_interval(kind, axis, distal[i], mode[i], low[i], i, dx, dy, delta, False)
            limited = kind == PRISMATIC or not periodic[i]
            lower[cell, i], upper[cell, i] = lo, hi
            serial[cell] = serial[cell] or not (everywhere or nowhere)
            if nowhere:
                outside = True
                inside = False
                continue
            within = True
            if limited:
                if kind == PRISMATIC:
                    within = lo >= low[i] and hi <= high[i]
                    outside = outside or hi < low[i] or lo > high[i]
                else:
                    # lo lies in [low, low + 2 pi): the interval misses the limits when it ends before they come round.
                    within = hi <= high[i]
                    outside = outside or (lo > high[i] and hi < low[i] + two_pi)
            inside = inside and everywhere and within
        status[cell] = 1 if inside else (0 if outside else 2)
    return status, lower, upper, serial


@njit(**JIT_OPTIONS)
def _slider_root(across, delta, b):
    """The 3-PRR's ``n . (B - A)`` over ``[across - delta, across + delta]`` where the leg reaches, and the
    interval of ``sqrt(b^2 - (n . (B - A))^2)`` over it: ``near, far, root_lo, root_hi``."""
    near, far = max(across - delta, -b), min(across + delta, b)
    largest = max(near * near, far * far)
    smallest = 0.0 if near <= 0.0 <= far else min(near * near, far * far)
    return near, far, math.sqrt(max(b * b - largest, 0.0)), math.sqrt(max(b * b - smallest, 0.0))


@njit(**JIT_OPTIONS)
def _leg_interval(kind, axis, b, w, low, i, dx, dy, delta, on_surface):
    """Bounds of leg i's joint over the disc of radius ``delta`` about ``A_i + (dx, dy)``, where the leg reaches.

    With ``on_surface``, over the part of the disc on the leg's serial
    singularity only (its reach boundary, which the disc must cross): the
    3-PRR's ``sqrt`` term is 0 there and the 3-RRR's ``gamma`` is 0 or pi,
    so the bounds are as wide as the disc, where the whole disc's grow as the
    square root of its radius.  A crank angle's interval starts in
    ``[low, low + 2 pi)``.
    """
    if kind == PRISMATIC:
        ux, uy = axis[i, 0], axis[i, 1]
        along, across = ux * dx + uy * dy, ux * dy - uy * dx
        if on_surface:
            root_lo = root_hi = 0.0
        else:
            root_lo, root_hi = _slider_root(across, delta, b)[2:]
        if w > 0:
            lo, hi = along - delta + root_lo, along + delta + root_hi
        else:
            lo, hi = along - delta - root_hi, along + delta - root_lo
        if delta > 0.0:
            slack = OUTWARD * (1.0 + abs(along) + delta + b)
            lo, hi = lo - slack, hi + slack
        return lo, hi
    a = axis[i, 0]
    r = math.hypot(dx, dy)
    r_lo, r_hi = max(r - delta, 0.0), r + delta
    shortest, longest = abs(a - b), a + b
    if on_surface:
        # Stretched out (r = a + b) the crank points at B; folded (r = |a - b|) at B, or away from it when a < b.
        gamma_lo, gamma_hi = math.inf, -math.inf
        if r_lo <= longest <= r_hi:
            gamma_lo, gamma_hi = 0.0, 0.0
        if r_lo <= shortest <= r_hi:
            folded = 0.0 if a > b else (math.pi if a < b else 0.5 * math.pi)
            gamma_lo, gamma_hi = min(gamma_lo, folded), max(gamma_hi, folded)
    else:
        rr_lo, rr_hi = max(r_lo, shortest), min(r_hi, longest)
        f_lo = _cos_gamma(a, b, rr_lo)
        f_hi = _cos_gamma(a, b, rr_hi)
        f_min, f_max = min(f_lo, f_hi), max(f_lo, f_hi)
        if a > b:
            critical = math.sqrt(a * a - b * b)
            if rr_lo < critical < rr_hi:
                f_min = min(f_min, critical / a)
        gamma_lo = math.acos(min(max(f_max, -1.0), 1.0))
        gamma_hi = math.acos(min(max(f_min, -1.0), 1.0))
    psi = math.atan2(dy, dx)
    turn = math.asin(delta / r) if delta < r else math.pi
    if w > 0:
        lo, hi = psi - turn - gamma_hi, psi + turn - gamma_lo
    else:
        lo, hi = psi - turn + gamma_lo, psi + turn + gamma_hi
    if delta > 0.0:
        slack = OUTWARD * (1.0 + abs(psi) + math.pi)
        lo, hi = lo - slack, hi + slack
    # The interval starts where the inverse kinematics puts its angles.
    shift = low + (lo - low) % (2.0 * math.pi) - lo
    return lo + shift, hi + shift


def elbow_singular_bounds(elbows, base, platform, centres, half_sizes):
    """Bounds of the joints over the singular poses of cells (m, 3): ``lower, upper`` (m, 3).

    :func:`elbow_cell_bounds`'s bounds over the whole cell, except where
    one leg only may be at its serial singularity and interval arithmetic
    proves ``det A`` nonzero wherever the legs reach in the cell
    (:func:`_det_interval`): the singular poses are then that leg's serial
    ones, and its joint takes the bounds of :func:`_leg_interval` on the
    surface.  Near a reach boundary a joint moves as the square root of the
    distance to it, so the whole cell's image is far wider than the
    surface's.
    """
    return in_row_chunks(lambda start, stop: _elbow_singular_bounds(elbows, base, platform, centres[start:stop],
                                                                    half_sizes[start:stop]), len(centres))


@njit(**JIT_OPTIONS)
def _elbow_singular_bounds(elbows, base, platform, centres, half_sizes):
    """:func:`elbow_singular_bounds` on one chunk of cells."""
    kind, axis, distal, low, mode = elbows
    m = centres.shape[0]
    lower, upper = np.empty((m, 3)), np.empty((m, 3))
    # Scratch of the det A proof, allocated once per chunk, not per cell.
    points, radii, rows, cofactor = np.empty((3, 2)), np.empty(3), np.empty((3, 3, 2)), np.empty((3, 2))
    for cell in range(m):
        i, dx, dy, delta = _proved_serial_leg(elbows, base, platform, centres, half_sizes, cell, lower, upper, cell,
                                              points, radii, rows, cofactor)
        if i >= 0:
            lower[cell, i], upper[cell, i] = _leg_interval(kind, axis, distal[i], mode[i], low[i], i, dx, dy, delta,
                                                           True)
    return lower, upper


def elbow_det_definite(elbows, base, platform, centres, half_sizes):
    """Whether interval arithmetic proves ``det A`` nonzero over cells (m, 3) with one leg at its reach
    boundary, as :func:`elbow_singular_bounds` does: bool (m,)."""
    return in_row_chunks(lambda start, stop: _elbow_det_definite(elbows, base, platform, centres[start:stop],
                                                                 half_sizes[start:stop]), len(centres))


@njit(**JIT_OPTIONS)
def _elbow_det_definite(elbows, base, platform, centres, half_sizes):
    """:func:`elbow_det_definite` on one chunk of cells."""
    m = centres.shape[0]
    out = np.empty(m, dtype=np.bool_)
    lower, upper = np.empty((1, 3)), np.empty((1, 3))
    points, radii, rows, cofactor = np.empty((3, 2)), np.empty(3), np.empty((3, 3, 2)), np.empty((3, 2))
    for cell in range(m):
        out[cell] = _proved_serial_leg(elbows, base, platform, centres, half_sizes, cell, lower, upper, 0, points,
                                       radii, rows, cofactor)[0] >= 0
    return out


# Inlined: it is the body of two per-cell loops over millions of cells, as it was of the bounds' loop before.
@njit(inline="always", **JIT_OPTIONS)
def _proved_serial_leg(elbows, base, platform, centres, half_sizes, cell, lower, upper, row, points, radii, rows,
                       cofactor):
    """The joints' bounds over a cell into row ``row`` of ``lower, upper`` (k, 3), and the leg at its reach
    boundary where it is the only one and :func:`_det_interval_excludes_zero` proves det A nonzero over the cell.

    Returns
    -------
    leg : int
        -1 where nothing is proved.
    dx, dy, delta : float
        That leg's ``B - A`` at the centre and how far ``B`` moves over the cell.
    """
    kind, axis, distal, low, mode = elbows
    c, s = math.cos(centres[cell, 2]), math.sin(centres[cell, 2])
    planar = math.hypot(half_sizes[cell, 0], half_sizes[cell, 1])
    serial_legs, serial_leg, reached = 0, 0, True
    surface_dx = surface_dy = surface_delta = 0.0
    for i in range(3):
        bx, by = platform_point(platform, i, centres[cell, 0], centres[cell, 1], c, s)
        dx, dy = bx - base[i, 0], by - base[i, 1]
        delta = cell_reach_radius(platform, i, planar, half_sizes[cell, 2], dx, dy, distal[i])
        everywhere, nowhere = leg_reach(kind, axis, distal[i], i, dx, dy, delta)
        points[i, 0], points[i, 1], radii[i] = bx - centres[cell, 0], by - centres[cell, 1], delta
        if nowhere:
            lower[row, i] = upper[row, i] = np.nan
            reached = False
            continue
        lower[row, i], upper[row, i] = _leg_interval(kind, axis, distal[i], mode[i], low[i], i, dx, dy, delta, False)
        if not everywhere:
            serial_legs += 1
            serial_leg, surface_dx, surface_dy, surface_delta = i, dx, dy, delta
    if serial_legs != 1 or not reached or not _det_interval_excludes_zero(
            kind, base, axis, distal, mode, serial_leg, centres[cell, 0], centres[cell, 1], points, radii, lower[row],
            upper[row], rows, cofactor):
        return -1, 0.0, 0.0, 0.0
    return serial_leg, surface_dx, surface_dy, surface_delta


@njit(**JIT_OPTIONS)
def _det_interval_excludes_zero(kind, base, axis, distal, mode, serial, x, y, points, radii, lower, upper, rows,
                                cofactor):
    """Whether ``det A`` is nonzero over a cell wherever its legs reach, by interval arithmetic.

    ``points[i]`` is ``B_i`` at the cell's centre relative to ``(x, y)``,
    ``radii[i]`` how far it moves over the cell, ``lower, upper`` (3,) the
    joints' bounds over the cell and ``serial`` the leg at its reach
    boundary.  The rows of A are ``r_i = (d_i, B_i x d_i)`` with ``d_i = B_i -
    C_i`` the distal link and the moments taken about ``(x, y)`` (a column
    operation: det A is unchanged, the intervals narrow), so that
    ``det A = r_s . (r_j x r_k)`` is linear in the serial leg's link
    ``d_s``: with ``U, V`` the coefficients of its two coordinates, the 3-PRR's
    ``det A = across (U n_x + V n_y) - w root (U u_x + V u_y)``, where the
    square root ``root`` (the one wide interval near the boundary) appears
    once, and the 3-RRR's ``U (B - A - a cos theta)_x + V (B - A - a sin theta)_y``.
    Products are bounded as if their factors were independent, so the
    interval holds det A over the cell, widened by a rounding margin.
    ``rows`` (3, 3, 2) and ``cofactor`` (3, 2) are scratch: the interval
    rows of A and the serial row's cofactors.
    """
    size = 1.0
    for i in range(3):
        bx_lo, bx_hi = points[i, 0] - radii[i], points[i, 0] + radii[i]
        by_lo, by_hi = points[i, 1] - radii[i], points[i, 1] + radii[i]
        if i == serial:
            continue
        if kind == PRISMATIC:
            cx_lo, cx_hi = _scaled(axis[i, 0], lower[i], upper[i])
            cy_lo, cy_hi = _scaled(axis[i, 1], lower[i], upper[i])
        else:
            cx_lo, cx_hi = _scaled(axis[i, 0], *_cos_interval(lower[i], upper[i]))
            cy_lo, cy_hi = _scaled(axis[i, 0], *_cos_interval(lower[i] - 0.5 * math.pi, upper[i] - 0.5 * math.pi))
        # The link B - C, with B and C relative to (x, y).
        link_x_lo, link_x_hi = bx_lo - (cx_hi + base[i, 0] - x), bx_hi - (cx_lo + base[i, 0] - x)
        link_y_lo, link_y_hi = by_lo - (cy_hi + base[i, 1] - y), by_hi - (cy_lo + base[i, 1] - y)
        rows[i, 0, 0], rows[i, 0, 1] = link_x_lo, link_x_hi
        rows[i, 1, 0], rows[i, 1, 1] = link_y_lo, link_y_hi
        first_lo, first_hi = _times(bx_lo, bx_hi, link_y_lo, link_y_hi)
        second_lo, second_hi = _times(by_lo, by_hi, link_x_lo, link_x_hi)
        rows[i, 2, 0], rows[i, 2, 1] = first_lo - second_hi, first_hi - second_lo
        for k in range(3):
            size = max(size, abs(rows[i, k, 0]), abs(rows[i, k, 1]))
    j, k = (serial + 1) % 3, (serial + 2) % 3
    for axis_ in range(3):
        p, q = (axis_ + 1) % 3, (axis_ + 2) % 3
        one_lo, one_hi = _times(rows[j, p, 0], rows[j, p, 1], rows[k, q, 0], rows[k, q, 1])
        two_lo, two_hi = _times(rows[j, q, 0], rows[j, q, 1], rows[k, p, 0], rows[k, p, 1])
        cofactor[axis_, 0], cofactor[axis_, 1] = one_lo - two_hi, one_hi - two_lo
    # r_s . K = K_x d_x + K_y d_y + K_m (B_x d_y - B_y d_x) = U d_x + V d_y.
    bx_lo, bx_hi = points[serial, 0] - radii[serial], points[serial, 0] + radii[serial]
    by_lo, by_hi = points[serial, 1] - radii[serial], points[serial, 1] + radii[serial]
    moment_lo, moment_hi = _times(cofactor[2, 0], cofactor[2, 1], by_lo, by_hi)
    u_lo, u_hi = cofactor[0, 0] - moment_hi, cofactor[0, 1] - moment_lo
    moment_lo, moment_hi = _times(cofactor[2, 0], cofactor[2, 1], bx_lo, bx_hi)
    v_lo, v_hi = cofactor[1, 0] + moment_lo, cofactor[1, 1] + moment_hi
    dx, dy = points[serial, 0] + x - base[serial, 0], points[serial, 1] + y - base[serial, 1]
    delta = radii[serial]
    if kind == PRISMATIC:
        b, ux, uy = distal[serial], axis[serial, 0], axis[serial, 1]
        across = ux * dy - uy * dx
        near, far, root_lo, root_hi = _slider_root(across, delta, b)
        # d = across n - w root u, n = (-u_y, u_x).
        p_lo, p_hi = _plus(_scaled(-uy, u_lo, u_hi), _scaled(ux, v_lo, v_hi))
        q_lo, q_hi = _plus(_scaled(ux, u_lo, u_hi), _scaled(uy, v_lo, v_hi))
        first_lo, first_hi = _times(near, far, p_lo, p_hi)
        second_lo, second_hi = _scaled(-mode[serial], *_times(root_lo, root_hi, q_lo, q_hi))
        total_lo, total_hi = first_lo + second_lo, first_hi + second_hi
        size = max(size, b)
    else:
        a = axis[serial, 0]
        cos_lo, cos_hi = _scaled(a, *_cos_interval(lower[serial], upper[serial]))
        sin_lo, sin_hi = _scaled(a, *_cos_interval(lower[serial] - 0.5 * math.pi, upper[serial] - 0.5 * math.pi))
        first_lo, first_hi = _times(u_lo, u_hi, dx - delta - cos_hi, dx + delta - cos_lo)
        second_lo, second_hi = _times(v_lo, v_hi, dy - delta - sin_hi, dy + delta - sin_lo)
        total_lo, total_hi = first_lo + second_lo, first_hi + second_hi
        size = max(size, abs(dx) + delta + a, abs(dy) + delta + a)
    margin = 1e-12 * size**3
    return total_lo > margin or total_hi < -margin


@njit(**JIT_OPTIONS)
def _plus(first, second):
    """The interval of the sum of two intervals, each a pair."""
    return first[0] + second[0], first[1] + second[1]


@njit(**JIT_OPTIONS)
def _times(a_lo, a_hi, b_lo, b_hi):
    """The interval of the product of two intervals."""
    p, q, r, t = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    return min(min(p, q), min(r, t)), max(max(p, q), max(r, t))


@njit(**JIT_OPTIONS)
def _scaled(factor, lo, hi):
    """The interval ``factor * [lo, hi]``."""
    return (factor * lo, factor * hi) if factor >= 0.0 else (factor * hi, factor * lo)


@njit(**JIT_OPTIONS)
def _cos_interval(lo, hi):
    """The interval of ``cos`` over the angles ``[lo, hi]``."""
    two_pi = 2.0 * math.pi
    if hi - lo >= two_pi:
        return -1.0, 1.0
    smallest, largest = min(math.cos(lo), math.cos(hi)), max(math.cos(lo), math.cos(hi))
    if two_pi * math.ceil(lo / two_pi) <= hi:
        largest = 1.0
    if math.pi + two_pi * math.ceil((lo - math.pi) / two_pi) <= hi:
        smallest = -1.0
    return smallest, largest


def elbow_cell_serial(elbows, base, platform, centres, half_sizes):
    """Whether each cell (m, 3) may hold a serial singularity: some leg reaches part of it only, bool (m,).

    The reach test of :func:`elbow_cell_bounds` alone (the same floats), without the joints' bounds.
    """
    return in_row_chunks(lambda start, stop: _elbow_cell_serial(elbows, base, platform, centres[start:stop],
                                                                half_sizes[start:stop]), len(centres))


@njit(**JIT_OPTIONS)
def _elbow_cell_serial(elbows, base, platform, centres, half_sizes):
    """:func:`elbow_cell_serial` on one chunk of cells."""
    m = centres.shape[0]
    serial = np.empty(m, dtype=np.bool_)
    for cell in range(m):
        serial[cell] = serial_in(elbows, base, platform, centres[cell, 0], centres[cell, 1], centres[cell, 2],
                                  half_sizes[cell, 0], half_sizes[cell, 1], half_sizes[cell, 2])
    return serial


@njit(**JIT_OPTIONS)
def _cos_gamma(a, b, r):
    """``cos`` of the angle at A between A->B and A->C, for |AB| = r: ``(a^2 + r^2 - b^2) / (2 a r)``.

    At r = 0 its limit: +-inf (no triangle) unless a = b, where it is ``r / 2a``, 0.
    """
    if r == 0.0:
        return math.inf if a > b else (-math.inf if a < b else 0.0)
    return (a * a + r * r - b * b) / (2.0 * a * r)


def elbow_joint_elbows(elbows, base, joints):
    """The elbows ``C_i(q_i)`` and their derivatives ``T_i`` of joint vectors (n, 3): two arrays (n, 3, 2)."""
    return in_row_chunks(lambda start, stop: _elbow_joint_elbows(elbows, base, joints[start:stop]), len(joints))


@njit(**JIT_OPTIONS)
def _elbow_joint_elbows(elbows, base, joints):
    """:func:`elbow_joint_elbows` on one chunk of joint vectors."""
    kind, axis = elbows[0], elbows[1]
    n = joints.shape[0]
    points, tangents = np.empty((n, 3, 2)), np.empty((n, 3, 2))
    for row in range(n):
        for i in range(3):
            cx, cy, tx, ty = elbow_at(kind, base, axis, i, joints[row, i])
            points[row, i, 0], points[row, i, 1], tangents[row, i, 0], tangents[row, i, 1] = cx, cy, tx, ty
    return points, tangents


def tagged_solutions(elbows, base, platform, joints, poses, count, det_a, residual, every_working_mode):
    """FK solutions tagged with their working modes: all of them, or those in the elbows' working mode.

    Those kept are packed to the front of each row, in their order.

    Parameters
    ----------
    elbows : tuple
    base, platform : array, shape (3, 2)
    joints : array, shape (n, 3)
    poses : array, shape (n, s, 3)
    count : array of int, shape (n,)
    det_a, residual : array, shape (n, s)
    every_working_mode : bool

    Returns
    -------
    poses, count, det_a, residual, modes
        As ``forward.ForwardSolutions`` takes them; ``modes`` int8 (n, s, 3),
        0 in the padding and at a serial singularity.
    """
    return in_row_chunks(lambda start, stop: _tagged_solutions(
        elbows, base, platform, joints[start:stop], poses[start:stop], count[start:stop], det_a[start:stop],
        residual[start:stop], every_working_mode), len(joints))


@njit(**JIT_OPTIONS)
def _tagged_solutions(elbows, base, platform, joints, poses, count, det_a, residual, every_working_mode):
    """:func:`tagged_solutions` on one chunk of joint vectors."""
    kind, axis, mode = elbows[0], elbows[1], elbows[4]
    n, slots = poses.shape[0], poses.shape[1]
    kept_poses = np.full((n, slots, 3), np.nan)
    kept_count = np.zeros(n, dtype=np.int64)
    kept_det, kept_residual = np.full((n, slots), np.nan), np.full((n, slots), np.nan)
    modes = np.zeros((n, slots, 3), dtype=np.int8)
    tags = np.empty(3, dtype=np.int64)
    for row in range(n):
        slot = 0
        for k in range(count[row]):
            pose_modes(kind, base, axis, platform, poses[row, k, 0], poses[row, k, 1], poses[row, k, 2], joints[row],
                        tags)
            if not every_working_mode and (tags[0] != mode[0] or tags[1] != mode[1] or tags[2] != mode[2]):
                continue
            for i in range(3):
                kept_poses[row, slot, i] = poses[row, k, i]
                modes[row, slot, i] = tags[i]
            kept_det[row, slot], kept_residual[row, slot] = det_a[row, k], residual[row, k]
            slot += 1
        kept_count[row] = slot
    return kept_poses, kept_count, kept_det, kept_residual, modes


def elbow_polish(elbows, base, platform, length_scale, poses, joints, iterations):
    """Newton's method on ``|B_i - C_i(q_i)| = b_i`` from poses (k, 3) at joints (k, 3).

    Returns the poses (phi wrapped) and their residuals.
    """
    return in_row_chunks(lambda start, stop: _elbow_polish(elbows, base, platform, length_scale, poses[start:stop],
                                                           joints[start:stop], iterations), len(poses))


@njit(**JIT_OPTIONS)
def _elbow_polish(elbows, base, platform, length_scale, poses, joints, iterations):
    """:func:`elbow_polish` on one chunk of poses."""
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    k = poses.shape[0]
    out, residual = np.empty((k, 3)), np.empty(k)
    points = np.empty((3, 2))
    for row in range(k):
        for i in range(3):
            points[i, 0], points[i, 1] = elbow_at(kind, base, axis, i, joints[row, i])[:2]
        x, y, phi, res = newton_one(points, platform, length_scale, poses[row], distal, iterations)
        out[row, 0], out[row, 1], out[row, 2], residual[row] = x, y, wrap_phi(phi), res
    return out, residual


def elbow_coefficients(elbows, base, platform, joints):
    """The FK polynomial ``E(phi)`` of an elbow family at joint vectors (n, 3): the 3-RPR's with base points C_i(q).

    Returns
    -------
    real : array, shape (n, 7)
        Real coefficients ``[c0, alpha1, beta1, ...]`` of E.
    scale : array, shape (n,)
        A bound of every term that makes them (sets their rounding error).
    congruent : array of bool, shape (n,)
        The elbow triangle is congruent to the platform (with equal distal
        links, a continuum of solutions).
    """
    return in_row_chunks(lambda start, stop: _elbow_coefficients(elbows, base, platform, joints[start:stop]),
                         len(joints))


@njit(**JIT_OPTIONS)
def _trig_product(p, q, out):
    """Harmonics of the product of two trigonometric polynomials stored by harmonic, ``out`` wide enough."""
    for k in range(out.shape[0]):
        out[k] = 0.0
    for i in range(p.shape[0]):
        for j in range(q.shape[0]):
            out[i + j] += p[i] * q[j]


@njit(**JIT_OPTIONS)
def _elbow_coefficients(elbows, base, platform, joints):
    """:func:`elbow_coefficients` on one chunk of joint vectors.

    With ``v_i = R(phi) u_i - a_i`` (``u_i = p_i - p_1``, ``a_i = C_i - C_1``)
    and ``r_i = (b_i^2 - b_1^2 - |v_i|^2) / 2`` the Cramer step gives
    ``D = v_2 x v_3``, ``N = (r_2 v_3y - v_2y r_3, v_2x r_3 - r_2 v_3x)`` and
    ``E = |N|^2 - b_1^2 D^2``: products of harmonics -1..1, computed
    alongside a bound of the magnitudes that enter them.
    """
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    n = joints.shape[0]
    real, scale = np.empty((n, 7)), np.empty(n)
    congruent = np.zeros(n, dtype=np.bool_)
    sq = distal * distal
    ux = np.array([platform[1, 0] - platform[0, 0], platform[2, 0] - platform[0, 0]])
    uy = np.array([platform[1, 1] - platform[0, 1], platform[2, 1] - platform[0, 1]])
    vx, vy, rr = np.empty((2, 3), np.complex128), np.empty((2, 3), np.complex128), np.empty((2, 3), np.complex128)
    size_v, size_r = np.empty((2, 2)), np.empty(2)
    part, other = np.empty(5, np.complex128), np.empty(5, np.complex128)
    nx, ny, d = np.empty(5, np.complex128), np.empty(5, np.complex128), np.empty(5, np.complex128)
    e, square = np.empty(9, np.complex128), np.empty(9, np.complex128)
    points = np.empty((3, 2))
    for row in range(n):
        for i in range(3):
            points[i, 0], points[i, 1] = elbow_at(kind, base, axis, i, joints[row, i])[:2]
        size = 1.0
        for k in range(2):
            ax, ay = points[k + 1, 0] - points[0, 0], points[k + 1, 1] - points[0, 1]
            # R u = (c ux - s uy, s ux + c uy); cos = (z + 1/z) / 2, sin = (z - 1/z) / 2i: harmonics -1, 0, 1.
            vx[k, 0], vx[k, 1], vx[k, 2] = 0.5 * (ux[k] - 1j * uy[k]), -ax, 0.5 * (ux[k] + 1j * uy[k])
            vy[k, 0], vy[k, 1], vy[k, 2] = 0.5 * (uy[k] + 1j * ux[k]), -ay, 0.5 * (uy[k] - 1j * ux[k])
            # |v|^2 = |u|^2 + |a|^2 - 2 a . R u, with a . R u = (a . u) cos + (a x u) sin.
            dot, cross = ax * ux[k] + ay * uy[k], ax * uy[k] - ay * ux[k]
            # r = (b_i^2 - b_1^2 - |v|^2) / 2.
            rr[k, 0] = 0.5 * (dot - 1j * cross)
            rr[k, 1] = 0.5 * (sq[k + 1] - sq[0] - (ux[k] * ux[k] + uy[k] * uy[k] + ax * ax + ay * ay))
            rr[k, 2] = 0.5 * (dot + 1j * cross)
            size_v[k, 0] = abs(ax) + abs(ux[k]) + abs(uy[k])
            size_v[k, 1] = abs(ay) + abs(ux[k]) + abs(uy[k])
            size_r[k] = 0.5 * (abs(sq[k + 1]) + abs(sq[0]) + ux[k] * ux[k] + uy[k] * uy[k] + ax * ax + ay * ay) \
                + abs(dot) + abs(cross)
            size = max(size, max(abs(ax), abs(ay)))
        # N_x = r2 v3y - v2y r3, N_y = v2x r3 - r2 v3x, D = v2x v3y - v2y v3x.
        _trig_product(rr[0], vy[1], part)
        _trig_product(vy[0], rr[1], other)
        for k in range(5):
            nx[k] = part[k] - other[k]
        _trig_product(vx[0], rr[1], part)
        _trig_product(rr[0], vx[1], other)
        for k in range(5):
            ny[k] = part[k] - other[k]
        _trig_product(vx[0], vy[1], part)
        _trig_product(vy[0], vx[1], other)
        for k in range(5):
            d[k] = part[k] - other[k]
        _trig_product(nx, nx, e)
        _trig_product(ny, ny, square)
        for k in range(9):
            e[k] += square[k]
        _trig_product(d, d, square)
        for k in range(9):
            e[k] -= sq[0] * square[k]
        # Harmonics -3..3 (the degree-4 ones cancel), as [c0, alpha1, beta1, ...].
        real[row, 0] = e[4].real
        for k in range(1, 4):
            real[row, 2 * k - 1], real[row, 2 * k] = 2.0 * e[4 + k].real, -2.0 * e[4 + k].imag
        size_nx = size_r[0] * size_v[1, 1] + size_v[0, 1] * size_r[1]
        size_ny = size_v[0, 0] * size_r[1] + size_r[0] * size_v[1, 0]
        size_d = size_v[0, 0] * size_v[1, 1] + size_v[0, 1] * size_v[1, 0]
        scale[row] = size_nx * size_nx + size_ny * size_ny + sq[0] * size_d * size_d
        # Congruence: the rotation taking u_2 to a_2 takes u_3 to a_3 (both |u_2| = |a_2|).
        a2 = complex(points[1, 0] - points[0, 0], points[1, 1] - points[0, 1])
        a3 = complex(points[2, 0] - points[0, 0], points[2, 1] - points[0, 1])
        u2, u3 = complex(ux[0], uy[0]), complex(ux[1], uy[1])
        rotation = a2 / u2
        tolerance = _CONGRUENT * max(size, 1.0)
        congruent[row] = abs(abs(rotation) - 1.0) * abs(u2) <= tolerance and abs(rotation * u3 - a3) <= tolerance
    return real, scale, congruent


# Relative tolerance of the congruence of the elbow and platform triangles.
_CONGRUENT = 1e-9
# The eigenvalue fallback: a root this close to the unit circle is tried
# (the residual decides), Newton steps on its candidates, and the share of
# the coefficients' magnitude below which a polynomial's degree drops.
_CIRCLE_TOLERANCE = 1e-3
_FALLBACK_ITERATIONS = 40
_DEGREE_DROP = 1e-12


def moving_base_solutions(elbows, base, platform, joints, real, margin, tol, tables, length_scale, max_solutions):
    """Every real assembly mode of an elbow family's joint vectors: the fast path, and the eigenvalue fallback in place.

    The 3-RPR's fast path (:func:`kinematics._root_kernels.fast_solutions`) with the elbows
    ``C_i(q)`` of each joint vector as its base points and the distal links
    as its leg lengths; a joint vector it does not answer is solved again,
    in the same kernel, from the eigenvalues of the companion matrix of
    ``z^3 E(z)`` (the 3-RPR's numpy fallback, ``forward._fallback``).

    Parameters
    ----------
    elbows : tuple
    base, platform : array, shape (3, 2)
    joints : array, shape (n, 3)
    real : array, shape (n, 7)
        :func:`elbow_coefficients`.
    margin : array, shape (n,)
        Rounding margin of the Bernstein coefficients.
    tol : float
    tables : tuple
        ``forward``'s chart tables, as for :func:`fast_solutions`.
    length_scale : float
    max_solutions : int

    Returns
    -------
    poses : array, shape (n, max_solutions, 3)
    count : array of int, shape (n,)
    det_a, residual : array, shape (n, max_solutions)
    """
    return in_row_chunks(lambda start, stop: _moving_base_solutions(
        elbows, base, platform, joints[start:stop], real[start:stop], margin[start:stop], tol, *tables, length_scale,
        max_solutions), len(joints), FK_ROWS)


@njit(**JIT_OPTIONS)
def _moving_base_solutions(elbows, base, platform, joints, real, margin, tol, to_bernstein, to_centred, centres,
                           centre_cos, centre_sin, tau, length_scale, max_solutions):
    """:func:`moving_base_solutions` on one chunk of joint vectors."""
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    n, charts = real.shape[0], centres.shape[0]
    poses = np.full((n, max_solutions, 3), np.nan)
    count = np.zeros(n, dtype=np.int64)
    det_a = np.full((n, max_solutions), np.nan)
    residual = np.full((n, max_solutions), np.nan)
    work = row_work(charts, max_solutions)
    points, a = np.empty((3, 2)), np.empty((2, 2))
    u = np.empty((2, 2))
    for k in range(2):
        u[k, 0], u[k, 1] = platform[k + 1, 0] - platform[0, 0], platform[k + 1, 1] - platform[0, 1]
    rho0, rho1, rho2 = distal[0], distal[1], distal[2]
    target = min(POLISH_TARGET * max(max(max(rho0, rho1), rho2), 1.0), tol)
    for row in range(n):
        largest = 1.0
        for i in range(3):
            points[i, 0], points[i, 1] = elbow_at(kind, base, axis, i, joints[row, i])[:2]
            largest = max(largest, max(abs(points[i, 0]), abs(points[i, 1])))
        for k in range(2):
            a[k, 0], a[k, 1] = points[k + 1, 0] - points[0, 0], points[k + 1, 1] - points[0, 1]
        usable_length = CRAMER_TOLERANCE * largest
        roots = isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, work.pending,
                             work.pending_lo, work.pending_chart, work.split, work.split_lo, work.split_chart,
                             work.found, work.found_lo, work.found_width, work.found_chart)
        solved = False
        if roots >= 0:
            refine_roots(work.found, roots, to_centred, work.p, work.roots)
            root_angles(work, roots, centres, centre_cos, centre_sin)
            slot, short = poses_of_angles(work, roots, points, platform, a, u, usable_length, length_scale, rho0,
                                           rho1, rho2, np.int64(NEWTON_ITERATIONS), target, tol, max_solutions,
                                           poses, det_a, residual, row)
            solved = slot == roots and not short
        if not solved:
            for slot in range(max_solutions):
                poses[row, slot, 0] = poses[row, slot, 1] = poses[row, slot, 2] = np.nan
                det_a[row, slot] = residual[row, slot] = np.nan
            angles = _eigen_angles(real, row, work)
            slot, short = poses_of_angles(work, angles, points, platform, a, u, usable_length, length_scale, rho0,
                                           rho1, rho2, np.int64(_FALLBACK_ITERATIONS), target, tol, max_solutions,
                                           poses, det_a, residual, row)
        count[row] = slot
    return poses, count, det_a, residual


@njit(**JIT_OPTIONS)
def _eigen_angles(real, row, work):
    """The near-unit-circle roots of ``z^3 E(z)`` of row ``row``, as ``work.angles``; their number.

    The polynomial is self-reciprocal: its two end coefficients vanish
    together and the degree drops symmetrically.
    """
    coefficients = np.empty(7, np.complex128)
    coefficients[3] = real[row, 0]
    for k in range(1, 4):
        positive = 0.5 * (real[row, 2 * k - 1] - 1j * real[row, 2 * k])
        coefficients[3 + k], coefficients[3 - k] = positive, positive.conjugate()
    largest = 0.0
    for k in range(7):
        largest = max(largest, abs(coefficients[k]))
    found = 0
    for degree in range(3, 0, -1):
        lead = coefficients[3 + degree]
        if not abs(lead) > _DEGREE_DROP * largest:
            continue
        size = 2 * degree
        companion = work.companion[:size, :size]
        for i in range(size):
            for j in range(size):
                companion[i, j] = 0.0
        # Highest power first: c_degree, ..., c_-degree.
        for j in range(size):
            companion[0, j] = -coefficients[3 + degree - 1 - j] / lead
        for i in range(1, size):
            companion[i, i - 1] = 1.0
        values = np.linalg.eigvals(np.ascontiguousarray(companion))
        for value in values:
            magnitude = abs(value)
            if abs(magnitude - 1.0) < _CIRCLE_TOLERANCE and found < work.angles.shape[0]:
                unit = value / magnitude
                work.angles[found, 0] = wrap_phi(math.atan2(unit.imag, unit.real))
                work.angles[found, 1], work.angles[found, 2] = unit.real, unit.imag
                found += 1
        break
    return found
