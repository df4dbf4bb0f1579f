"""Compiled kernels (numba) of the hot loops: continuation, det A signs, leg-length bounds.

Each kernel computes exactly what a numpy function of this package
computes, one pose or one cell at a time, without the temporaries and the
per-call overhead of numpy on small arrays; the numpy functions stay the
reference the tests compare against.  ``cache=True`` keeps the compiled
code on disk, so only the first import on a machine pays the compilation.
The kernels release the GIL (``nogil``): large batches run over chunks of
rows on all cores (:func:`in_row_chunks`), small ones on the calling thread.
"""
from __future__ import annotations

import functools
import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

__all__ = ["geometry_arrays", "in_row_chunks", "track_paths", "det_signs", "cell_det_signs", "straddling_children",
           "workspace_status", "root_counts"]

# Rows per chunk of a kernel call run on threads: below twice this a call
# stays on the calling thread, so a request's few poses never wake the pool.
_CHUNK_ROWS = 2**13
# Continuation tracks cost about 30 us each, a hundred times a row of the
# other kernels: fewer rows make a chunk.
_TRACK_ROWS = 2**8

# The constants of ``forward._newton``, repeated here because a kernel cannot
# read module globals of another module at run time; the continuation tests
# compare both paths.
_POLISH_TARGET = 1e-13
_WELL_CONDITIONED = 1e-2
_NOISE_FLOOR = 1e3

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@functools.cache
def _pool():
    """The threads the chunks run on, one per core, started at the first large call."""
    return ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="kernel-chunks")


# A forked child inherits the pool without its threads: it starts its own.
os.register_at_fork(after_in_child=_pool.cache_clear)


def in_row_chunks(compute, n, rows=_CHUNK_ROWS):
    """``compute(start, stop)`` over chunks of ``n`` rows on all cores, the results concatenated.

    Parameters
    ----------
    compute : callable
        ``compute(start, stop)`` returns an array, or a tuple of arrays, of
        ``stop - start`` rows: a ``nogil`` kernel on rows ``start:stop``.
    n : int
        Rows in all.
    rows : int
        Rows per chunk at least; fewer than ``2 * rows`` run in one call on
        the calling thread.

    Returns
    -------
    array or tuple of arrays, shape (n, ...)
        What one call ``compute(0, n)`` returns.
    """
    workers = os.cpu_count() or 1
    if n < 2 * rows or workers == 1:
        return compute(0, n)
    # A multiple of the workers, in equal chunks: no core waits for a long last chunk.
    n_chunks = workers * -(-n // (workers * rows))
    bounds = np.linspace(0, n, n_chunks + 1).astype(np.int64)
    parts = list(_pool().map(compute, bounds[:-1], bounds[1:]))
    if isinstance(parts[0], tuple):
        return tuple(np.concatenate(column) for column in zip(*parts))
    return np.concatenate(parts)


@njit(**_JIT)
def _arm(platform, i, c, s):
    """``R(phi) p_i`` from ``cos phi`` and ``sin phi``."""
    return c * platform[i, 0] - s * platform[i, 1], s * platform[i, 0] + c * platform[i, 1]


@njit(**_JIT)
def _newton_one(base, platform, length_scale, pose, rho, iterations):
    """``forward._newton`` on one pose: the polished ``(x, y, phi)`` and the leg-length residual."""
    x, y, phi = pose[0], pose[1], pose[2]
    c, s = math.cos(phi), math.sin(phi)
    rho0, rho1, rho2 = rho[0], rho[1], rho[2]
    target = _POLISH_TARGET * max(max(rho0, max(rho1, rho2)), 1.0)
    before = 0.0
    saved_x = saved_y = saved_phi = saved_c = saved_s = 0.0
    resync = False
    residual = 0.0
    for iteration in range(iterations + 1):
        # Legs d_i = B_i - A_i and moments R p_i x d_i, unrolled (no arrays).
        arm_x0, arm_y0 = _arm(platform, 0, c, s)
        arm_x1, arm_y1 = _arm(platform, 1, c, s)
        arm_x2, arm_y2 = _arm(platform, 2, c, s)
        a0, b0 = x + arm_x0 - base[0, 0], y + arm_y0 - base[0, 1]
        a1, b1 = x + arm_x1 - base[1, 0], y + arm_y1 - base[1, 1]
        a2, b2 = x + arm_x2 - base[2, 0], y + arm_y2 - base[2, 1]
        c0, c1, c2 = arm_x0 * b0 - arm_y0 * a0, arm_x1 * b1 - arm_y1 * a1, arm_x2 * b2 - arm_y2 * a2
        n0, n1, n2 = a0 * a0 + b0 * b0, a1 * a1 + b1 * b1, a2 * a2 + b2 * b2
        res = max(abs(math.sqrt(n0) - rho0), max(abs(math.sqrt(n1) - rho1), abs(math.sqrt(n2) - rho2)))
        k00, k01, k02 = b1 * c2 - b2 * c1, a2 * c1 - a1 * c2, a1 * b2 - a2 * b1
        det = a0 * k00 + b0 * k01 + c0 * k02
        conditioning = min(abs(det) / (math.sqrt(n0 * n1 * n2) * length_scale
                                       * _WELL_CONDITIONED), 1.0)
        stepping = res > target * conditioning
        if iteration > 0 and res >= before and before <= _NOISE_FLOOR * target:
            # A step that did not lower an already small residual reached
            # the rounding floor: undo it and stop there.
            x, y, phi, c, s = saved_x, saved_y, saved_phi, saved_c, saved_s
            res = before
            stepping = False
        residual = res
        if iteration == iterations or not stepping:
            break
        before = res
        saved_x, saved_y, saved_phi, saved_c, saved_s = x, y, phi, c, s
        g0, g1, g2 = 0.5 * (n0 - rho0 * rho0), 0.5 * (n1 - rho1 * rho1), 0.5 * (n2 - rho2 * rho2)
        inv = 1.0 / det if abs(det) > 1e-300 else 0.0
        step_x = (k00 * g0 + (b2 * c0 - b0 * c2) * g1 + (b0 * c1 - b1 * c0) * g2) * inv
        step_y = (k01 * g0 + (a0 * c2 - a2 * c0) * g1 + (a1 * c0 - a0 * c1) * g2) * inv
        step_phi = (k02 * g0 + (a2 * b0 - a0 * b2) * g1 + (a0 * b1 - a1 * b0) * g2) * inv
        if abs(step_phi) > 1e-2:
            cos_step, sin_step = math.cos(step_phi), math.sin(step_phi)
            resync = True
        else:
            d2 = step_phi * step_phi
            cos_step = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
            sin_step = step_phi * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
        x, y, phi = x - step_x, y - step_y, phi - step_phi
        c, s = c * cos_step + s * sin_step, s * cos_step - c * sin_step
    if resync:
        phi = math.atan2(s, c)
    return x, y, phi, residual


@njit(**_JIT)
def _det_sign(base, platform, x, y, phi):
    """Sign of ``det[B_i - A_i, A_i x B_i]`` at one pose (``jacobian._det_and_legs``)."""
    c, s = math.cos(phi), math.sin(phi)
    arm_x0, arm_y0 = _arm(platform, 0, c, s)
    arm_x1, arm_y1 = _arm(platform, 1, c, s)
    arm_x2, arm_y2 = _arm(platform, 2, c, s)
    bx0, by0 = x + arm_x0, y + arm_y0
    bx1, by1 = x + arm_x1, y + arm_y1
    bx2, by2 = x + arm_x2, y + arm_y2
    a1, a2, a3 = bx0 - base[0, 0], bx1 - base[1, 0], bx2 - base[2, 0]
    b1, b2, b3 = by0 - base[0, 1], by1 - base[1, 1], by2 - base[2, 1]
    c1, c2, c3 = (base[0, 0] * by0 - base[0, 1] * bx0, base[1, 0] * by1 - base[1, 1] * bx1,
                  base[2, 0] * by2 - base[2, 1] * bx2)
    det = a1 * (b2 * c3 - b3 * c2) - b1 * (a2 * c3 - a3 * c2) + c1 * (a2 * b3 - a3 * b2)
    # normalized_det_a is 0 where a leg has zero length; det is then 0 too.
    if det > 0.0:
        return 1
    if det < 0.0:
        return -1
    return 0


@njit(**_JIT)
def _offset_sign(base, platform, centres, half_sizes, cell, offset, scale):
    """Sign of ``det A`` at ``centre + offset * (half_size * scale)`` of one cell."""
    return _det_sign(base, platform, centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * scale),
                     centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * scale),
                     centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * scale))


@njit(**_JIT)
def _track_one(base, platform, length_scale, start, path, tol, sign, check_sign, max_jump, iterations,
               out):
    """Follow one track; fills ``out`` (s, 3), NaN from the step where it was lost, and returns that step."""
    steps = path.shape[0]
    out[0, 0], out[0, 1], out[0, 2] = start[0], start[1], start[2]
    # Element by element, not start.copy() and np.full: the same values,
    # and less to compile.
    previous = np.empty(3)
    previous[0], previous[1], previous[2] = start[0], start[1], start[2]
    lost = steps
    for step in range(1, steps):
        x, y, phi, residual = _newton_one(base, platform, length_scale, previous, path[step], iterations)
        # Unwrap against the previous pose, as np.angle(exp(1j * d)) does.
        turn = phi - previous[2]
        phi = previous[2] + math.atan2(math.sin(turn), math.cos(turn))
        jx, jy, jphi = x - previous[0], y - previous[1], (phi - previous[2]) * length_scale
        good = residual <= tol and math.sqrt(jx * jx + jy * jy + jphi * jphi) <= max_jump
        if good and check_sign:
            good = _det_sign(base, platform, x, y, phi) == sign
        if not good:
            lost = step
            break
        previous[0], previous[1], previous[2] = x, y, phi
        out[step, 0], out[step, 1], out[step, 2] = x, y, phi
    for step in range(lost, steps):
        out[step, 0] = out[step, 1] = out[step, 2] = np.nan
    return lost


def track_paths(base, platform, length_scale, starts, paths, tol, signs, check_sign, max_jump, iterations):
    """FK continuation of many tracks (``continuation.track_assembly_mode``'s loop).

    Parameters
    ----------
    base, platform : array, shape (3, 2)
    length_scale : float
    starts : array, shape (k, 3)
    paths : array, shape (k, s, 3)
    tol, max_jump : float
    signs : array, shape (k,)
        Sign of ``det A`` at each start.
    check_sign : bool
        Lose a track where ``det A`` changes sign.
    iterations : int
        Newton steps per joint point.

    Returns
    -------
    poses : array, shape (k, s, 3)
        Phi unwrapped along each track; NaN after the loss.
    lost_at : array of int, shape (k,)
    """
    return in_row_chunks(lambda start, stop: _track_paths(base, platform, length_scale, starts[start:stop],
                                                          paths[start:stop], tol, signs[start:stop], check_sign,
                                                          max_jump, iterations), len(starts), _TRACK_ROWS)


@njit(**_JIT)
def _track_paths(base, platform, length_scale, starts, paths, tol, signs, check_sign, max_jump, iterations):
    """:func:`track_paths` on one chunk of tracks."""
    k, steps = paths.shape[0], paths.shape[1]
    poses = np.empty((k, steps, 3))
    lost_at = np.empty(k, dtype=np.int64)
    for track in range(k):
        lost_at[track] = _track_one(base, platform, length_scale, starts[track], paths[track], tol,
                                    signs[track], check_sign, max_jump, iterations, poses[track])
    return poses, lost_at


@njit(**_JIT)
def det_signs(base, platform, poses):
    """Sign of ``det A`` at each pose, int8 shape (n,)."""
    n = poses.shape[0]
    out = np.empty(n, dtype=np.int8)
    for i in range(n):
        out[i] = _det_sign(base, platform, poses[i, 0], poses[i, 1], poses[i, 2])
    return out


def cell_det_signs(base, platform, centres, half_sizes, corner_signs):
    """``octree_store.workspace.det_sign_over_cells``: the common sign at centre and corners, else 0, int8 (m,)."""
    return in_row_chunks(lambda start, stop: _cell_det_signs(base, platform, centres[start:stop],
                                                             half_sizes[start:stop], corner_signs), len(centres))


@njit(**_JIT)
def _cell_det_signs(base, platform, centres, half_sizes, corner_signs):
    """:func:`cell_det_signs` on one chunk of cells."""
    m = centres.shape[0]
    out = np.empty(m, dtype=np.int8)
    for cell in range(m):
        sign = _det_sign(base, platform, centres[cell, 0], centres[cell, 1], centres[cell, 2])
        for corner in range(corner_signs.shape[0]):
            if _offset_sign(base, platform, centres, half_sizes, cell, corner_signs[corner], 1.0) != sign:
                sign = 0
                break
        out[cell] = sign
    return out


def straddling_children(base, platform, centres, half_sizes, lattice, child_corners, corner_signs):
    """Which of the eight children of each cell may hold a change of sign of ``det A``.

    The signs are evaluated once on each cell's 3x3x3 ``lattice`` (offsets in
    units of the cell's half-size) and at the children's centres;
    ``child_corners[k]`` indexes child k's corners in the lattice.  Returns
    bool (m, 8).
    """
    return in_row_chunks(lambda start, stop: _straddling_children(
        base, platform, centres[start:stop], half_sizes[start:stop], lattice, child_corners, corner_signs),
        len(centres))


@njit(**_JIT)
def _straddling_children(base, platform, centres, half_sizes, lattice, child_corners, corner_signs):
    """:func:`straddling_children` on one chunk of cells."""
    m = centres.shape[0]
    out = np.empty((m, 8), dtype=np.bool_)
    lattice_signs = np.empty((m, lattice.shape[0]), dtype=np.int8)
    for cell in range(m):
        for j in range(lattice.shape[0]):
            lattice_signs[cell, j] = _offset_sign(base, platform, centres, half_sizes, cell, lattice[j], 1.0)
        for child in range(8):
            sign = _offset_sign(base, platform, centres, half_sizes, cell, corner_signs[child], 0.5)
            straddle = False
            for corner in range(8):
                if lattice_signs[cell, child_corners[child, corner]] != sign:
                    straddle = True
                    break
            out[cell, child] = straddle
    return out


def workspace_status(base, platform, radii, rho_min, rho_max, centres, half_sizes):
    """Leg-limit status of cells (0 outside, 1 inside, 2 straddling), int8 (m,).

    The inverse kinematics at each centre and the rigorous bound of
    ``joint_space.leg_variation``: leg i moves by at most
    ``hypot(h_x, h_y) + |p_i| h_phi`` over the cell.
    """
    return in_row_chunks(lambda start, stop: _workspace_status(base, platform, radii, rho_min, rho_max,
                                                               centres[start:stop], half_sizes[start:stop]),
                         len(centres))


@njit(**_JIT)
def _workspace_status(base, platform, radii, rho_min, rho_max, centres, half_sizes):
    """:func:`workspace_status` on one chunk of cells."""
    m = centres.shape[0]
    out = np.empty(m, dtype=np.int8)
    for cell in range(m):
        x, y, phi = centres[cell, 0], centres[cell, 1], centres[cell, 2]
        c, s = math.cos(phi), math.sin(phi)
        planar = math.hypot(half_sizes[cell, 0], half_sizes[cell, 1])
        inside = True
        outside = False
        for i in range(3):
            lx = x + c * platform[i, 0] - s * platform[i, 1] - base[i, 0]
            ly = y + s * platform[i, 0] + c * platform[i, 1] - base[i, 1]
            rho = math.hypot(lx, ly)
            delta = planar + radii[i] * half_sizes[cell, 2]
            inside = inside and rho - delta >= rho_min[i] and rho + delta <= rho_max[i]
            outside = outside or rho + delta < rho_min[i] or rho - delta > rho_max[i]
        out[cell] = 1 if inside else (0 if outside else 2)
    return out


def geometry_arrays(geometry):
    """``(base, platform)`` as the kernels take them: writable copies, one compiled signature."""
    return np.array(geometry.base, dtype=float), np.array(geometry.platform, dtype=float)


# Certified root counting (``forward._isolate_roots`` without the roots):
# intervals still undecided at this many halvings, or holding a root at
# more halvings than _NARROW_LEVEL (two roots closer than about 1e-3 rad, a
# near double root where FK would merge or polish poses with care), send
# their joint vector to the full solver.
_COUNT_LEVELS = 12
_NARROW_LEVEL = 10
_MAX_INTERVALS = 256


@njit(**_JIT)
def _interval_roots(b, margin):
    """0 or 1 certified roots in a Bernstein interval, or -1 when undecided."""
    changes = 0
    for i in range(7):
        if abs(b[i]) <= margin:
            return -1
        if i and (b[i] > 0.0) != (b[i - 1] > 0.0):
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
                                                          charts, max_solutions), len(real))


@njit(**_JIT)
def _root_counts(real, margin, to_bernstein, charts, max_solutions):
    """:func:`root_counts` on one chunk of rows."""
    n = real.shape[0]
    count = np.zeros(n, dtype=np.int64)
    undecided = np.zeros(n, dtype=np.bool_)
    stack = np.empty((2 * _COUNT_LEVELS + 2, 7))
    levels = np.empty(2 * _COUNT_LEVELS + 2, dtype=np.int64)
    b = np.empty(7)
    for row in range(n):
        roots = 0
        visited = 0
        bad = False
        for chart in range(charts):
            for i in range(7):
                total = 0.0
                for k in range(7):
                    total += to_bernstein[i * charts + chart, k] * real[row, k]
                stack[0, i] = total
            levels[0] = 0
            top = 1
            while top and not bad:
                top -= 1
                level = levels[top]
                for i in range(7):
                    b[i] = stack[top, i]
                visited += 1
                found = _interval_roots(b, margin[row])
                if found == 1:
                    roots += 1
                    bad = level > _NARROW_LEVEL
                elif found == -1:
                    if level == _COUNT_LEVELS or visited > _MAX_INTERVALS:
                        bad = True
                        break
                    # De Casteljau at the midpoint, as forward._split.
                    left, right = stack[top], stack[top + 1]
                    left[0], right[6] = b[0], b[6]
                    for step in range(1, 7):
                        for i in range(7 - step):
                            b[i] = 0.5 * (b[i] + b[i + 1])
                        left[step], right[6 - step] = b[0], b[6 - step]
                    levels[top] = levels[top + 1] = level + 1
                    top += 2
            if bad:
                break
        count[row] = roots
        undecided[row] = bad or roots % 2 == 1 or roots > max_solutions
    return count, undecided
