"""Compiled kernels (numba) of the hot loops: continuation, det A signs, leg-length bounds, workspace cells.

Each kernel computes exactly what a numpy function of this package
computes, one pose or one cell at a time, without the temporaries and the
per-call overhead of numpy on small arrays; the numpy functions stay the
reference the tests compare against.  ``cache=True`` keeps the compiled
code on disk, so only the first import on a machine pays the compilation.
The kernels release the GIL (``nogil``): large batches run over chunks of
rows on all cores (:func:`in_row_chunks`), small ones on the calling thread.

This module holds what every family shares (the options, the chunks, Newton's
method on the legs, the continuation, det A and the workspace cells' signs,
the elbows of a leg) and the 3-RPR's cell kernels.  The roots of E and the
forward kinematics' fast path are :mod:`kinematics._root_kernels`; the elbow
families' inverse kinematics, cell bounds and forward kinematics are
:mod:`kinematics._elbow_kernels`.
"""
from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import math
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from typing import Literal, TypedDict

import numpy as np
from numba import njit

__all__ = ["geometry_arrays", "in_row_chunks", "track_paths", "det_signs", "det_values", "cell_det_signs",
           "straddling_children", "leg_lengths", "corner_leg_lengths", "workspace_status"]

# Rows per chunk of a kernel call run on threads: below twice this a call
# stays on the calling thread, so a request's few poses never wake the pool.
_CHUNK_ROWS = 2**13
# A continuation track costs about half a microsecond per joint point (30 us for
# a track of 60), a hundred times a row of the other kernels: a chunk holds at
# least this many joint points, so that a batch of short tracks (a plan's
# verification: hundreds of tracks of five points) stays on the calling thread.
_TRACK_POINTS = 2**14
# A joint vector's FK or root count costs a few microseconds: the growth's
# rounds of a few thousand band cells are worth both cores too.
FK_ROWS = 2**9

# Newton's method (``forward._newton`` imports them): it stops once the
# residual is below POLISH_TARGET times the largest leg length, a target
# that shrinks in proportion to the normalized det A below
# WELL_CONDITIONED; below NOISE_FLOOR times the target, a step that does
# not lower the residual is rounding noise.
POLISH_TARGET = 1e-13
WELL_CONDITIONED = 1e-2
NOISE_FLOOR = 1e3

# The options of every kernel of the product, octree_store's too: numba compiles
# the numpy functions a kernel calls (np.empty, np.zeros) once per set of
# options, a tenth of a second each on a machine's first run.
class JitOptions(TypedDict):
    """``numba.njit``'s keyword arguments, typed so that ``@njit(**JIT_OPTIONS)`` type-checks."""

    cache: bool
    nogil: bool
    error_model: Literal["numpy"]


JIT_OPTIONS: JitOptions = {"cache": True, "nogil": True, "error_model": "numpy"}


def _load_blas_wrappers():
    """Load scipy's Cython BLAS and LAPACK wrappers without the rest of ``scipy.linalg``.

    The first kernel a process calls, even from numba's cache, makes numba
    import ``scipy.linalg.cython_blas`` to check that BLAS is there; the
    import runs ``scipy.linalg``'s ``__init__``, a fifth of a second of CPU
    (scipy's array-API layer, which imports ``numpy.f2py``), a quarter of
    ``assembly-modes fk``'s whole run (issue 24).  Loaded here by their file,
    the two extension modules are the very ones numba would get (it calls
    LAPACK through their function pointers, so every result is the same);
    ``import scipy.linalg`` later still runs its ``__init__`` (the package
    then lacks the two as attributes, which nothing reads: ``import
    scipy.linalg.cython_blas`` finds the module loaded).  Where scipy's layout
    is not the expected one, nothing is done and numba imports them its own way.
    """
    if "scipy.linalg" in sys.modules:
        return
    scipy = importlib.util.find_spec("scipy")
    if scipy is None or not scipy.submodule_search_locations:
        return
    folder = os.path.join(scipy.submodule_search_locations[0], "linalg")
    for name in ("cython_blas", "cython_lapack"):  # cython_lapack uses cython_blas
        module_name = f"scipy.linalg.{name}"
        paths = [os.path.join(folder, name + suffix) for suffix in importlib.machinery.EXTENSION_SUFFIXES]
        path = next((path for path in paths if os.path.isfile(path)), None)
        if path is None or module_name in sys.modules:
            return
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        try:
            spec.loader.exec_module(module)
        except ImportError:
            del sys.modules[module_name]
            return


_load_blas_wrappers()


# Read once: os.cpu_count() asks the system each time (about 10 us), and every kernel call asked.
_WORKERS = os.cpu_count() or 1


@functools.cache
def _pool():
    """The threads the chunks run on, one per core, started at the first large call."""
    return ThreadPoolExecutor(max_workers=_WORKERS, thread_name_prefix="kernel-chunks")


# A forked child inherits the pool without its threads: it starts its own.
os.register_at_fork(after_in_child=_pool.cache_clear)


def in_row_chunks(compute, n, rows=_CHUNK_ROWS):
    """``compute(start, stop)`` over chunks of ``n`` rows on all cores, the results concatenated.

    Parameters
    ----------
    compute : callable
        ``compute(start, stop)``, a ``nogil`` kernel on rows ``start:stop``,
        returns an array, or a tuple of arrays, joined along the first axis
        in the order of the chunks: most kernels give one row per row, some
        a varying number (the pieces of each box, the face pairs) or one per
        chunk (the voxels each chunk of boxes touches).
    n : int
        Rows in all.
    rows : int
        Rows per chunk at least; fewer than ``2 * rows`` run in one call on
        the calling thread.

    Returns
    -------
    array or tuple of arrays
        The chunks' results concatenated: what one call ``compute(0, n)``
        returns, where each chunk gives one row per row.
    """
    if n < 2 * rows or _WORKERS == 1:
        return compute(0, n)
    # A multiple of the workers, in equal chunks: no core waits for a long last chunk.
    n_chunks = _WORKERS * -(-n // (_WORKERS * rows))
    bounds = np.linspace(0, n, n_chunks + 1).astype(np.int64)
    parts = list(_pool().map(compute, bounds[:-1], bounds[1:]))
    if isinstance(parts[0], tuple):
        return tuple(np.concatenate(column) for column in zip(*parts))
    return np.concatenate(parts)


@njit(**JIT_OPTIONS)
def rotated_arms(platform, c, s):
    """``R(phi) p_i`` of the three platform points from ``cos phi`` and ``sin phi``: x0, y0, x1, y1, x2, y2.

    One function for the three, not one called with each index: numba
    compiles a callee once per literal argument.
    """
    return (c * platform[0, 0] - s * platform[0, 1], s * platform[0, 0] + c * platform[0, 1],
            c * platform[1, 0] - s * platform[1, 1], s * platform[1, 0] + c * platform[1, 1],
            c * platform[2, 0] - s * platform[2, 1], s * platform[2, 0] + c * platform[2, 1])


@njit(**JIT_OPTIONS)
def newton_from(base, platform, length_scale, x, y, phi, c, s, rho0, rho1, rho2, iterations, target):
    """``forward._newton`` on one pose carrying ``cos phi`` and ``sin phi`` (c, s), to ``target``.

    Returns the polished ``x, y, phi`` (not wrapped), the leg-length
    residual and ``det A`` at the returned pose, and whether it met its target.
    """
    before = before_det = 0.0
    saved_x = saved_y = saved_phi = saved_c = saved_s = 0.0
    resync = False
    residual = det = 0.0
    converged = False
    for iteration in range(iterations + 1):
        # Legs d_i = B_i - A_i and moments R p_i x d_i, unrolled (no arrays).
        arm_x0, arm_y0, arm_x1, arm_y1, arm_x2, arm_y2 = rotated_arms(platform, c, s)
        a0, b0 = x + arm_x0 - base[0, 0], y + arm_y0 - base[0, 1]
        a1, b1 = x + arm_x1 - base[1, 0], y + arm_y1 - base[1, 1]
        a2, b2 = x + arm_x2 - base[2, 0], y + arm_y2 - base[2, 1]
        c0, c1, c2 = arm_x0 * b0 - arm_y0 * a0, arm_x1 * b1 - arm_y1 * a1, arm_x2 * b2 - arm_y2 * a2
        n0, n1, n2 = a0 * a0 + b0 * b0, a1 * a1 + b1 * b1, a2 * a2 + b2 * b2
        res = max(abs(math.sqrt(n0) - rho0), max(abs(math.sqrt(n1) - rho1), abs(math.sqrt(n2) - rho2)))
        k00, k01, k02 = b1 * c2 - b2 * c1, a2 * c1 - a1 * c2, a1 * b2 - a2 * b1
        det = a0 * k00 + b0 * k01 + c0 * k02
        # A leg of zero length zeroes its row of A: conditioning 0, not 0 / 0.
        scale = math.sqrt(n0 * n1 * n2) * (length_scale * WELL_CONDITIONED)
        conditioning = min(abs(det) / scale, 1.0) if scale > 0.0 else 0.0
        stepping = res > target * conditioning
        if iteration > 0 and res >= before and before <= NOISE_FLOOR * target:
            # A step that did not lower an already small residual reached
            # the rounding floor: undo it and stop there.
            x, y, phi, c, s = saved_x, saved_y, saved_phi, saved_c, saved_s
            res, det = before, before_det
            stepping = False
        residual = res
        converged = not stepping
        if iteration == iterations or not stepping:
            break
        before, before_det = res, det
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
        # After a large step phi may have lost digits: the rotation is the truth.
        phi = math.atan2(s, c)
    return x, y, phi, residual, det, converged


@njit(**JIT_OPTIONS)
def newton_one(base, platform, length_scale, pose, rho, iterations):
    """``forward._newton`` on one pose: the polished ``(x, y, phi)`` and the leg-length residual."""
    target = POLISH_TARGET * max(max(rho[0], max(rho[1], rho[2])), 1.0)
    x, y, phi, residual, _, _ = newton_from(base, platform, length_scale, pose[0], pose[1], pose[2],
                                             math.cos(pose[2]), math.sin(pose[2]), rho[0], rho[1], rho[2],
                                             iterations, target)
    return x, y, phi, residual


# -- the elbow families --------------------------------------------------------
# A leg of the 3-PRR or the 3-RRR has its elbow C_i(q_i) on the base side and a
# distal link of length b_i to B_i; the kernels take the family as the tuple
# ``elbows = (kind, axis, distal, low, mode)``: ``kind`` PRISMATIC (C = A + q u,
# ``axis[i]`` = u_i) or REVOLUTE (C = A + a (cos q, sin q), ``axis[i, 0]`` = a_i),
# the distal lengths (3,), the lower joint limits (3,) (a crank angle comes
# back in ``[low, low + 2 pi)``) and the working mode (3,) int64.  The 3-RPR
# passes ``NO_ELBOWS`` (kind -1): its elbows are its base points.
PRISMATIC, REVOLUTE = 0, 1
NO_ELBOWS = (np.int64(-1), np.zeros((3, 2)), np.zeros(3), np.zeros(3), np.ones(3, dtype=np.int64))
"""The ``elbows`` tuple of the 3-RPR."""


@njit(**JIT_OPTIONS)
def elbow_at(kind, base, axis, i, q):
    """Elbow ``C_i(q)`` of leg i and its derivative ``T_i = dC_i/dq``: ``cx, cy, tx, ty``."""
    if kind == PRISMATIC:
        return base[i, 0] + q * axis[i, 0], base[i, 1] + q * axis[i, 1], axis[i, 0], axis[i, 1]
    radius = axis[i, 0]
    c, s = math.cos(q), math.sin(q)
    return base[i, 0] + radius * c, base[i, 1] + radius * s, -radius * s, radius * c


@njit(**JIT_OPTIONS)
def _leg_mode(kind, tx, ty, dx, dy):
    """Working-mode sign of a leg whose distal link is ``d = B - C``, elbow derivative T.

    The 3-PRR's ``sign(u . (C - B))``, the 3-RRR's ``sign(cross(C - A, B - C)) = sign(T . (B - C))``;
    0 at a serial singularity.
    """
    value = tx * dx + ty * dy
    if kind == PRISMATIC:
        value = -value
    return 1 if value > 0.0 else (-1 if value < 0.0 else 0)


@njit(**JIT_OPTIONS)
def leg_ik(kind, base, axis, distal, low, i, w, bx, by):
    """Joint of leg i in working mode ``w`` (+-1) that puts the distal link's end at B; NaN when out of reach."""
    dx, dy = bx - base[i, 0], by - base[i, 1]
    b = distal[i]
    if kind == PRISMATIC:
        ux, uy = axis[i, 0], axis[i, 1]
        along, across = ux * dx + uy * dy, ux * dy - uy * dx
        room = b * b - across * across
        if not room >= 0.0:
            return np.nan
        return along + w * math.sqrt(room)
    a = axis[i, 0]
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    if r == 0.0:
        return np.nan
    cos_gamma = (a * a + r2 - b * b) / (2.0 * a * r)
    if not -1.0 <= cos_gamma <= 1.0:
        return np.nan
    theta = math.atan2(dy, dx) - w * math.acos(cos_gamma)
    return low[i] + (theta - low[i]) % (2.0 * math.pi)


@njit(**JIT_OPTIONS)
def _leg_elbow(kind, base, axis, distal, i, w, bx, by):
    """The elbow ``C_i`` of leg i in working mode ``w`` reaching B, without trigonometry: ``cx, cy, ok``.

    The 3-RRR's ``C - A = (a / r) (f d - w s d^perp)`` with ``d = B - A``,
    ``r = |d|``, ``f = cos gamma`` and ``s = sin gamma``: the crank turned by
    ``-w gamma`` from the direction of B (the elbow of :func:`leg_ik`'s angle).
    """
    dx, dy = bx - base[i, 0], by - base[i, 1]
    b = distal[i]
    if kind == PRISMATIC:
        ux, uy = axis[i, 0], axis[i, 1]
        along, across = ux * dx + uy * dy, ux * dy - uy * dx
        room = b * b - across * across
        if not room >= 0.0:
            return 0.0, 0.0, False
        q = along + w * math.sqrt(room)
        return base[i, 0] + q * ux, base[i, 1] + q * uy, True
    a = axis[i, 0]
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    if r == 0.0:
        return 0.0, 0.0, False
    f = (a * a + r2 - b * b) / (2.0 * a * r)
    if not -1.0 <= f <= 1.0:
        return 0.0, 0.0, False
    s = math.sqrt(1.0 - f * f)
    k = a / r
    return base[i, 0] + k * (f * dx + w * s * dy), base[i, 1] + k * (f * dy - w * s * dx), True


@njit(**JIT_OPTIONS)
def platform_point(platform, i, x, y, c, s):
    """``B_i = (x, y) + R(phi) p_i`` from ``cos phi``, ``sin phi``."""
    return x + c * platform[i, 0] - s * platform[i, 1], y + s * platform[i, 0] + c * platform[i, 1]


@njit(**JIT_OPTIONS)
def _sign_of_det(e0x, e0y, e1x, e1y, e2x, e2y, bx0, by0, bx1, by1, bx2, by2):
    """Sign of ``det[B_i - C_i, C_i x B_i]`` from the elbows (the 3-RPR's base points) and the platform points."""
    a1, a2, a3 = bx0 - e0x, bx1 - e1x, bx2 - e2x
    b1, b2, b3 = by0 - e0y, by1 - e1y, by2 - e2y
    c1, c2, c3 = e0x * by0 - e0y * bx0, e1x * by1 - e1y * bx1, e2x * by2 - e2y * bx2
    det = a1 * (b2 * c3 - b3 * c2) - b1 * (a2 * c3 - a3 * c2) + c1 * (a2 * b3 - a3 * b2)
    # normalized_det_a is 0 where a leg has zero length; det is then 0 too.
    if det > 0.0:
        return 1
    if det < 0.0:
        return -1
    return 0


@njit(**JIT_OPTIONS)
def _det_sign(elbows, base, platform, x, y, phi):
    """Sign of ``det A`` at one pose (``jacobian._det_and_legs``): 0 where the working mode has no IK."""
    return _det_sign_at(elbows, base, platform, x, y, math.cos(phi), math.sin(phi))


@njit(**JIT_OPTIONS)
def _det_sign_at(elbows, base, platform, x, y, c, s):
    """:func:`_det_sign` at the pose of ``cos phi = c`` and ``sin phi = s``."""
    kind, axis, distal, low, mode = elbows
    arm_x0, arm_y0, arm_x1, arm_y1, arm_x2, arm_y2 = rotated_arms(platform, c, s)
    bx0, by0 = x + arm_x0, y + arm_y0
    bx1, by1 = x + arm_x1, y + arm_y1
    bx2, by2 = x + arm_x2, y + arm_y2
    if kind < 0:
        return _sign_of_det(base[0, 0], base[0, 1], base[1, 0], base[1, 1], base[2, 0], base[2, 1],
                            bx0, by0, bx1, by1, bx2, by2)
    # int64 leg indices, not literals, so that _leg_elbow is compiled once (see root_counts).
    e0x, e0y, ok0 = _leg_elbow(kind, base, axis, distal, np.int64(0), mode[0], bx0, by0)
    e1x, e1y, ok1 = _leg_elbow(kind, base, axis, distal, np.int64(1), mode[1], bx1, by1)
    e2x, e2y, ok2 = _leg_elbow(kind, base, axis, distal, np.int64(2), mode[2], bx2, by2)
    if not (ok0 and ok1 and ok2):
        return 0
    return _sign_of_det(e0x, e0y, e1x, e1y, e2x, e2y, bx0, by0, bx1, by1, bx2, by2)


@njit(**JIT_OPTIONS)
def pose_modes(kind, base, axis, platform, x, y, phi, q, out):
    """The working mode of the pose (x, y, phi) reached at joint vector q (3,), into ``out`` (3,)."""
    c, s = math.cos(phi), math.sin(phi)
    for i in range(3):
        bx, by = platform_point(platform, i, x, y, c, s)
        cx, cy, tx, ty = elbow_at(kind, base, axis, i, q[i])
        out[i] = _leg_mode(kind, tx, ty, bx - cx, by - cy)


# Why a track was lost (``continuation.Tracking.lost_by``).
NOT_LOST, LOST_SOLVER, LOST_SIGN, LOST_MODE = 0, 1, 2, 3


@njit(**JIT_OPTIONS)
def _track_one(elbows, base, platform, length_scale, start, path, tol, sign, check_sign, max_jump, iterations,
               out):
    """Follow one track; fills ``out`` (s, 3), NaN from the step where it was lost; returns that step and why.

    A track is lost where Newton's method misses the tolerance or jumps
    (``LOST_SOLVER``), where det A changes sign (``LOST_SIGN``), or, for an
    elbow family, where it leaves the working mode it starts in (``LOST_MODE``).
    """
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    steps = path.shape[0]
    out[0, 0], out[0, 1], out[0, 2] = start[0], start[1], start[2]
    # Element by element, not start.copy() and np.full: the same values,
    # and less to compile.
    previous = np.empty(3)
    previous[0], previous[1], previous[2] = start[0], start[1], start[2]
    # The elbows of the current joint point, and the working modes of the start and of the last pose.
    points = np.empty((3, 2))
    start_mode, mode = np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
    if kind >= 0:
        pose_modes(kind, base, axis, platform, start[0], start[1], start[2], path[0], start_mode)
    lost, why = steps, NOT_LOST
    for step in range(1, steps):
        if kind < 0:
            x, y, phi, residual = newton_one(base, platform, length_scale, previous, path[step], iterations)
        else:
            for i in range(3):
                points[i, 0], points[i, 1] = elbow_at(kind, base, axis, i, path[step, i])[:2]
            x, y, phi, residual = newton_one(points, platform, length_scale, previous, distal, iterations)
        # Unwrap against the previous pose, as np.angle(exp(1j * d)) does.
        turn = phi - previous[2]
        phi = previous[2] + math.atan2(math.sin(turn), math.cos(turn))
        jx, jy, jphi = x - previous[0], y - previous[1], (phi - previous[2]) * length_scale
        good = residual <= tol and math.sqrt(jx * jx + jy * jy + jphi * jphi) <= max_jump
        why = NOT_LOST if good else LOST_SOLVER
        if good and check_sign:
            good = _det_sign(elbows, base, platform, x, y, phi) == sign
            why = NOT_LOST if good else LOST_SIGN
        if good and kind >= 0:
            pose_modes(kind, base, axis, platform, x, y, phi, path[step], mode)
            good = mode[0] == start_mode[0] and mode[1] == start_mode[1] and mode[2] == start_mode[2]
            why = NOT_LOST if good else LOST_MODE
        if not good:
            lost = step
            break
        previous[0], previous[1], previous[2] = x, y, phi
        out[step, 0], out[step, 1], out[step, 2] = x, y, phi
    for step in range(lost, steps):
        out[step, 0] = out[step, 1] = out[step, 2] = np.nan
    return lost, why


def track_paths(base, platform, length_scale, starts, paths, tol, signs, check_sign, max_jump, iterations,
                elbows=NO_ELBOWS):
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
    elbows : tuple
        The family's elbows (``NO_ELBOWS``: the 3-RPR).

    Returns
    -------
    poses : array, shape (k, s, 3)
        Phi unwrapped along each track; NaN after the loss.
    lost_at : array of int, shape (k,)
    lost_by : array of int8, shape (k,)
        Why (``NOT_LOST``, ``LOST_SOLVER``, ``LOST_SIGN``, ``LOST_MODE``).
    """
    return in_row_chunks(lambda start, stop: _track_paths(elbows, base, platform, length_scale, starts[start:stop],
                                                          paths[start:stop], tol, signs[start:stop], check_sign,
                                                          max_jump, iterations), len(starts),
                         max(_TRACK_POINTS // max(paths.shape[1], 1), 1))


@njit(**JIT_OPTIONS)
def _track_paths(elbows, base, platform, length_scale, starts, paths, tol, signs, check_sign, max_jump, iterations):
    """:func:`track_paths` on one chunk of tracks."""
    k, steps = paths.shape[0], paths.shape[1]
    poses = np.empty((k, steps, 3))
    lost_at = np.empty(k, dtype=np.int64)
    lost_by = np.empty(k, dtype=np.int8)
    for track in range(k):
        lost_at[track], lost_by[track] = _track_one(elbows, base, platform, length_scale, starts[track],
                                                    paths[track], tol, signs[track], check_sign, max_jump,
                                                    iterations, poses[track])
    return poses, lost_at, lost_by


def det_signs(base, platform, poses, elbows=NO_ELBOWS):
    """Sign of ``det A`` at each pose, int8 shape (n,); 0 where the working mode has no IK."""
    return in_row_chunks(lambda start, stop: _det_signs(elbows, base, platform, poses[start:stop]), len(poses))


@njit(**JIT_OPTIONS)
def _det_signs(elbows, base, platform, poses):
    """:func:`det_signs` on one chunk of poses."""
    n = poses.shape[0]
    out = np.empty(n, dtype=np.int8)
    for i in range(n):
        out[i] = _det_sign(elbows, base, platform, poses[i, 0], poses[i, 1], poses[i, 2])
    return out


def det_values(base, platform, length, poses, elbows=NO_ELBOWS):
    """``jacobian.det_a`` and ``jacobian.normalized_det_a`` at each pose, float (n,) each: the same floats.

    Parameters
    ----------
    base, platform : array, shape (3, 2)
    length : float
        The characteristic length L of the normalisation.
    poses : array, shape (n, 3)
    elbows : tuple
        The family's elbows (``NO_ELBOWS``: the 3-RPR, whose elbows are its base points).

    Returns
    -------
    det, normalized : arrays, shape (n,)
        ``det`` NaN and ``normalized`` 0 where the working mode has no inverse kinematics.
    """
    return in_row_chunks(lambda start, stop: _det_values(elbows, base, platform, length, poses[start:stop]),
                         len(poses))


@njit(**JIT_OPTIONS)
def _det_values(elbows, base, platform, length, poses):
    """:func:`det_values` on one chunk of poses."""
    kind, axis, distal, low, mode = elbows
    n = poses.shape[0]
    det, normalized = np.empty(n), np.empty(n)
    bx, by, ex, ey = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for row in range(n):
        x, y = poses[row, 0], poses[row, 1]
        c, s = math.cos(poses[row, 2]), math.sin(poses[row, 2])
        reached = True
        # The operations of jacobian's numpy formulation, in its order: the platform points B_i,
        # the elbows C_i (the base points, or the inverse kinematics' elbows), the legs
        # d_i = B_i - C_i, the moments C_i x B_i, the cofactor expansion.
        for i in range(3):
            bx[i], by[i] = platform_point(platform, i, x, y, c, s)
            if kind < 0:
                ex[i], ey[i] = base[i, 0], base[i, 1]
            else:
                q = leg_ik(kind, base, axis, distal, low, i, mode[i], bx[i], by[i])
                reached = reached and not math.isnan(q)
                ex[i], ey[i] = elbow_at(kind, base, axis, i, q)[:2]
        if not reached:
            det[row], normalized[row] = np.nan, 0.0
            continue
        a1, a2, a3 = bx[0] - ex[0], bx[1] - ex[1], bx[2] - ex[2]
        b1, b2, b3 = by[0] - ey[0], by[1] - ey[1], by[2] - ey[2]
        c1, c2, c3 = ex[0] * by[0] - ey[0] * bx[0], ex[1] * by[1] - ey[1] * bx[1], ex[2] * by[2] - ey[2] * bx[2]
        value = a1 * (b2 * c3 - b3 * c2) - b1 * (a2 * c3 - a3 * c2) + c1 * (a2 * b3 - a3 * b2)
        scale = math.hypot(a1, b1) * math.hypot(a2, b2) * math.hypot(a3, b3) * length
        det[row] = value
        # A zero-length leg has no direction: the pose is singular (0).
        normalized[row] = value / scale if scale > 0 else 0.0
    return det, normalized


def cell_det_signs(base, platform, centres, half_sizes, corner_signs, elbows=NO_ELBOWS):
    """``octree_store.workspace.det_sign_over_cells``: the common sign at centre and corners, else 0, int8 (m,)."""
    return in_row_chunks(lambda start, stop: _cell_det_signs(elbows, base, platform, centres[start:stop],
                                                             half_sizes[start:stop], corner_signs), len(centres))


@njit(**JIT_OPTIONS)
def _cell_det_signs(elbows, base, platform, centres, half_sizes, corner_signs):
    """:func:`cell_det_signs` on one chunk of cells.

    A cell's nine points have three distinct phi: each point is
    ``centre + offset * (half_size * 1.0)``, and its cosine and sine are
    taken from the last point of the same phi (the same float, so the same
    values as :func:`_det_sign`'s) instead of being evaluated again.
    """
    m = centres.shape[0]
    out = np.empty(m, dtype=np.int8)
    angles = np.empty((corner_signs.shape[0] + 1, 3))
    for cell in range(m):
        known, c, s = _angle_at(angles, np.int64(0), centres[cell, 2])
        sign = _det_sign_at(elbows, base, platform, centres[cell, 0], centres[cell, 1], c, s)
        for corner in range(corner_signs.shape[0]):
            offset = corner_signs[corner]
            known, c, s = _angle_at(angles, known, centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * 1.0))
            if _det_sign_at(elbows, base, platform, centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * 1.0),
                            centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * 1.0), c, s) != sign:
                sign = 0
                break
        out[cell] = sign
    return out


def straddling_children(base, platform, centres, half_sizes, lattice, child_corners, corner_signs,
                        elbows=NO_ELBOWS, definite=None):
    """Which of the eight children of each cell may hold a change of sign of ``det A`` (or, in an elbow
    family, a serial singularity: :func:`kinematics._elbow_kernels.elbow_cell_serial`).

    The signs are evaluated once on each cell's 3x3x3 ``lattice`` (offsets in
    units of the cell's half-size) and at the children's centres;
    ``child_corners[k]`` indexes child k's corners in the lattice.
    ``definite`` (m,) bool, optional, marks the cells over which det A is
    known to keep its sign (:func:`kinematics._elbow_kernels.elbow_det_definite`):
    their children are kept for a serial singularity only, and no sign is
    evaluated.  Returns bool (m, 8).
    """
    if definite is None:
        definite = np.zeros(len(centres), dtype=np.bool_)
    return in_row_chunks(lambda start, stop: _straddling_children(
        elbows, base, platform, centres[start:stop], half_sizes[start:stop], lattice, child_corners, corner_signs,
        definite[start:stop]), len(centres))


@njit(**JIT_OPTIONS)
def _straddling_children(elbows, base, platform, centres, half_sizes, lattice, child_corners, corner_signs,
                         definite):
    """:func:`straddling_children` on one chunk of cells.

    The 35 points of a cell have five distinct phi (the lattice's three, the
    children centres' two): each point's phi is computed as
    :func:`_cell_det_signs` computes it, and its cosine and sine are taken
    from the last point of the same phi (the same float, so the same
    values) instead of being evaluated again.  A lattice point's sign is
    evaluated when a child first needs it: not at all for the corners of
    children an elbow family's serial test keeps, nor past the first corner
    that shows a straddle (the same signs, fewer evaluations).
    """
    m = centres.shape[0]
    out = np.empty((m, 8), dtype=np.bool_)
    unknown = np.int8(2)
    lattice_signs = np.empty(lattice.shape[0], dtype=np.int8)
    angles = np.empty((lattice.shape[0] + 8, 3))
    elbow_family = elbows[0] >= 0
    for cell in range(m):
        known = np.int64(0)
        lattice_signs[:] = unknown
        for child in range(8):
            offset = corner_signs[child]
            # An elbow family's child across a leg's reach boundary may hold a serial singularity.
            if elbow_family and serial_in(elbows, base, platform,
                                          centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * 0.5),
                                          centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * 0.5),
                                          centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * 0.5),
                                          half_sizes[cell, 0] * 0.5, half_sizes[cell, 1] * 0.5,
                                          half_sizes[cell, 2] * 0.5):
                out[cell, child] = True
                continue
            if definite[cell]:
                out[cell, child] = False
                continue
            known, c, s = _angle_at(angles, known, centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * 0.5))
            sign = _det_sign_at(elbows, base, platform, centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * 0.5),
                                centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * 0.5), c, s)
            straddle = False
            for corner in range(8):
                j = child_corners[child, corner]
                if lattice_signs[j] == unknown:
                    known, c, s = _angle_at(angles, known,
                                            centres[cell, 2] + lattice[j, 2] * (half_sizes[cell, 2] * 1.0))
                    lattice_signs[j] = _det_sign_at(elbows, base, platform,
                                                    centres[cell, 0] + lattice[j, 0] * (half_sizes[cell, 0] * 1.0),
                                                    centres[cell, 1] + lattice[j, 1] * (half_sizes[cell, 1] * 1.0),
                                                    c, s)
                if lattice_signs[j] != sign:
                    straddle = True
                    break
            out[cell, child] = straddle
    return out


@njit(**JIT_OPTIONS)
def _angle_at(angles, known, phi):
    """``known, cos phi, sin phi``, from the first ``known`` rows ``[phi, cos, sin]`` of ``angles`` where one
    holds this phi, else computed and added as row ``known`` (then ``known + 1`` rows are known)."""
    for row in range(known):
        # The same float: equal, and of one sign where zero (sin(-0.0) is -0.0).
        if angles[row, 0] == phi and math.copysign(1.0, angles[row, 0]) == math.copysign(1.0, phi):
            return known, angles[row, 1], angles[row, 2]
    c, s = math.cos(phi), math.sin(phi)
    angles[known, 0], angles[known, 1], angles[known, 2] = phi, c, s
    return known + 1, c, s


def leg_lengths(base, platform, poses):
    """``inverse.inverse_kinematics``: the leg lengths of each pose, shape (n, 3), the same floats.

    Parameters
    ----------
    base, platform : array, shape (3, 2)
    poses : array, shape (n, 3)
    """
    return in_row_chunks(lambda start, stop: _leg_lengths(base, platform, poses[start:stop]), len(poses))


@njit(**JIT_OPTIONS)
def _leg_lengths(base, platform, poses):
    """:func:`leg_lengths` on one chunk of poses."""
    n = poses.shape[0]
    out = np.empty((n, 3))
    for row in range(n):
        x, y = poses[row, 0], poses[row, 1]
        c, s = math.cos(poses[row, 2]), math.sin(poses[row, 2])
        for i in range(3):
            # The operations of platform_points and then of the difference to A_i, in their order.
            out[row, i] = math.hypot(x + c * platform[i, 0] - s * platform[i, 1] - base[i, 0],
                                     y + s * platform[i, 0] + c * platform[i, 1] - base[i, 1])
    return out


@njit(**JIT_OPTIONS)
def cell_point(centres, half_sizes, corner_signs, cell, point):
    """Point ``point`` of a cell: 0 its centre, ``1 + j`` its corner ``centre + corner_signs[j] * half``."""
    x, y, phi = centres[cell, 0], centres[cell, 1], centres[cell, 2]
    if point:
        x = x + corner_signs[point - 1, 0] * half_sizes[cell, 0]
        y = y + corner_signs[point - 1, 1] * half_sizes[cell, 1]
        phi = phi + corner_signs[point - 1, 2] * half_sizes[cell, 2]
    return x, y, phi


def corner_leg_lengths(base, platform, centres, half_sizes, corner_signs):
    """Leg lengths at the centre and the corners of cells, (m, 9, 3): point 0 the centre, 1 + j corner j.

    Corner j lies at ``centre + corner_signs[j] * half_size``; the floats of
    :func:`leg_lengths` at those poses.

    Parameters
    ----------
    base, platform : array, shape (3, 2)
    centres, half_sizes : array, shape (m, 3)
    corner_signs : array, shape (8, 3)
    """
    return in_row_chunks(lambda start, stop: _corner_leg_lengths(base, platform, centres[start:stop],
                                                                 half_sizes[start:stop], corner_signs), len(centres))


@njit(**JIT_OPTIONS)
def _corner_leg_lengths(base, platform, centres, half_sizes, corner_signs):
    """:func:`corner_leg_lengths` on one chunk of cells."""
    m = centres.shape[0]
    out = np.empty((m, 9, 3))
    for cell in range(m):
        # The corners share their orientations, in runs of four: one cosine per run.
        last_phi, c, s = np.nan, 0.0, 0.0
        for point in range(9):
            x, y, phi = cell_point(centres, half_sizes, corner_signs, cell, point)
            if phi != last_phi:
                last_phi, c, s = phi, math.cos(phi), math.sin(phi)
            for i in range(3):
                out[cell, point, i] = math.hypot(x + c * platform[i, 0] - s * platform[i, 1] - base[i, 0],
                                                 y + s * platform[i, 0] + c * platform[i, 1] - base[i, 1])
    return out


def workspace_status(base, platform, radii, rho_min, rho_max, centres, half_sizes):
    """Leg-limit status of cells (0 outside, 1 inside, 2 straddling), int8 (m,).

    The inverse kinematics at each centre and the rigorous bound of
    ``RPR.cell_joint_bounds``: leg i moves by at most
    ``hypot(h_x, h_y) + |p_i| h_phi`` over the cell.
    """
    return in_row_chunks(lambda start, stop: _workspace_status(base, platform, radii, rho_min, rho_max,
                                                               centres[start:stop], half_sizes[start:stop]),
                         len(centres))


@njit(**JIT_OPTIONS)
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


def geometry_arrays(geometry) -> tuple[np.ndarray, np.ndarray]:
    """``(base, platform)`` as the kernels take them: writable copies, one compiled signature."""
    return np.array(geometry.base, dtype=float), np.array(geometry.platform, dtype=float)


# Outward rounding of the interval bounds: this share of the magnitudes involved.
OUTWARD = 1e-12


@njit(**JIT_OPTIONS)
def leg_reach(kind, axis, b, i, dx, dy, delta):
    """Whether leg i reaches every point of the disc of radius ``delta`` about ``A_i + (dx, dy)``, and whether none."""
    if kind == PRISMATIC:
        across = axis[i, 0] * dy - axis[i, 1] * dx
        return -b <= across - delta and across + delta <= b, across - delta > b or across + delta < -b
    a = axis[i, 0]
    r = math.hypot(dx, dy)
    r_lo, r_hi = max(r - delta, 0.0), r + delta
    shortest, longest = abs(a - b), a + b
    return shortest <= r_lo and r_hi <= longest, r_hi < shortest or r_lo > longest


@njit(**JIT_OPTIONS)
def serial_in(elbows, base, platform, x, y, phi, half_x, half_y, half_phi):
    """Whether some leg reaches part of the cell of centre ``(x, y, phi)`` and half sizes ``half_*`` only."""
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    c, s = math.cos(phi), math.sin(phi)
    planar = math.hypot(half_x, half_y)
    for i in range(3):
        bx, by = platform_point(platform, i, x, y, c, s)
        dx, dy = bx - base[i, 0], by - base[i, 1]
        delta = cell_reach_radius(platform, i, planar, half_phi, dx, dy, distal[i])
        everywhere, nowhere = leg_reach(kind, axis, distal[i], i, dx, dy, delta)
        if not (everywhere or nowhere):
            return True
    return False


@njit(**JIT_OPTIONS)
def cell_reach_radius(platform, i, planar, half_phi, dx, dy, b):
    """How far ``B_i`` moves over a cell, at most, widened outward by the rounding margin when it moves at all."""
    delta = planar + math.hypot(platform[i, 0], platform[i, 1]) * half_phi
    if delta > 0.0:
        delta += OUTWARD * (1.0 + abs(dx) + abs(dy) + b + delta)
    return delta
