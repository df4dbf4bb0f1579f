"""Compiled kernels (numba) of the hot loops: continuation, det A signs, leg-length bounds, FK.

Each kernel computes exactly what a numpy function of this package
computes, one pose or one cell at a time, without the temporaries and the
per-call overhead of numpy on small arrays; the numpy functions stay the
reference the tests compare against.  The forward-kinematics fast path
(:func:`fast_solutions`) has no numpy twin left: the tests hold it to the
eigenvalue fallback of ``forward`` and to the ``numpy.roots`` baseline.  ``cache=True`` keeps the compiled
code on disk, so only the first import on a machine pays the compilation.
The kernels release the GIL (``nogil``): large batches run over chunks of
rows on all cores (:func:`in_row_chunks`), small ones on the calling thread.
"""
from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import math
import os
import sys
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor
from typing import Literal, TypedDict

import numpy as np
from numba import njit

__all__ = ["geometry_arrays", "in_row_chunks", "track_paths", "det_signs", "det_values", "cell_det_signs",
           "straddling_children", "leg_lengths", "corner_leg_lengths", "workspace_status", "root_counts",
           "box_root_counts",
           "fast_solutions", "own_solutions"]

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
_FK_ROWS = 2**9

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
def _arms(platform, c, s):
    """``R(phi) p_i`` of the three platform points from ``cos phi`` and ``sin phi``: x0, y0, x1, y1, x2, y2.

    One function for the three, not one called with each index: numba
    compiles a callee once per literal argument.
    """
    return (c * platform[0, 0] - s * platform[0, 1], s * platform[0, 0] + c * platform[0, 1],
            c * platform[1, 0] - s * platform[1, 1], s * platform[1, 0] + c * platform[1, 1],
            c * platform[2, 0] - s * platform[2, 1], s * platform[2, 0] + c * platform[2, 1])


@njit(**JIT_OPTIONS)
def _newton_from(base, platform, length_scale, x, y, phi, c, s, rho0, rho1, rho2, iterations, target):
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
        arm_x0, arm_y0, arm_x1, arm_y1, arm_x2, arm_y2 = _arms(platform, c, s)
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
def _newton_one(base, platform, length_scale, pose, rho, iterations):
    """``forward._newton`` on one pose: the polished ``(x, y, phi)`` and the leg-length residual."""
    target = POLISH_TARGET * max(max(rho[0], max(rho[1], rho[2])), 1.0)
    x, y, phi, residual, _, _ = _newton_from(base, platform, length_scale, pose[0], pose[1], pose[2],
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
def _elbow(kind, base, axis, i, q):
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
def _leg_ik(kind, base, axis, distal, low, i, w, bx, by):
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
    ``-w gamma`` from the direction of B (the elbow of :func:`_leg_ik`'s angle).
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
def _platform_point(platform, i, x, y, c, s):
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
    arm_x0, arm_y0, arm_x1, arm_y1, arm_x2, arm_y2 = _arms(platform, c, s)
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
def _pose_modes(kind, base, axis, platform, x, y, phi, q, out):
    """The working mode of the pose (x, y, phi) reached at joint vector q (3,), into ``out`` (3,)."""
    c, s = math.cos(phi), math.sin(phi)
    for i in range(3):
        bx, by = _platform_point(platform, i, x, y, c, s)
        cx, cy, tx, ty = _elbow(kind, base, axis, i, q[i])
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
        _pose_modes(kind, base, axis, platform, start[0], start[1], start[2], path[0], start_mode)
    lost, why = steps, NOT_LOST
    for step in range(1, steps):
        if kind < 0:
            x, y, phi, residual = _newton_one(base, platform, length_scale, previous, path[step], iterations)
        else:
            for i in range(3):
                points[i, 0], points[i, 1] = _elbow(kind, base, axis, i, path[step, i])[:2]
            x, y, phi, residual = _newton_one(points, platform, length_scale, previous, distal, iterations)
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
            _pose_modes(kind, base, axis, platform, x, y, phi, path[step], mode)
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
            bx[i], by[i] = _platform_point(platform, i, x, y, c, s)
            if kind < 0:
                ex[i], ey[i] = base[i, 0], base[i, 1]
            else:
                q = _leg_ik(kind, base, axis, distal, low, i, mode[i], bx[i], by[i])
                reached = reached and not math.isnan(q)
                ex[i], ey[i] = _elbow(kind, base, axis, i, q)[:2]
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
                        elbows=NO_ELBOWS):
    """Which of the eight children of each cell may hold a change of sign of ``det A`` (or, in an elbow
    family, a serial singularity: :func:`elbow_cell_serial`).

    The signs are evaluated once on each cell's 3x3x3 ``lattice`` (offsets in
    units of the cell's half-size) and at the children's centres;
    ``child_corners[k]`` indexes child k's corners in the lattice.  Returns
    bool (m, 8).
    """
    return in_row_chunks(lambda start, stop: _straddling_children(
        elbows, base, platform, centres[start:stop], half_sizes[start:stop], lattice, child_corners, corner_signs),
        len(centres))


@njit(**JIT_OPTIONS)
def _straddling_children(elbows, base, platform, centres, half_sizes, lattice, child_corners, corner_signs):
    """:func:`straddling_children` on one chunk of cells.

    The 35 points of a cell have five distinct phi (the lattice's three, the
    children centres' two): each point's phi is computed as
    :func:`_cell_det_signs` computes it, and its cosine and sine are taken
    from the last point of the same phi (the same float, so the same
    values) instead of being evaluated again.
    """
    m = centres.shape[0]
    out = np.empty((m, 8), dtype=np.bool_)
    lattice_signs = np.empty((m, lattice.shape[0]), dtype=np.int8)
    angles = np.empty((lattice.shape[0] + 8, 3))
    elbow_family = elbows[0] >= 0
    for cell in range(m):
        known = np.int64(0)
        for j in range(lattice.shape[0]):
            known, c, s = _angle_at(angles, known, centres[cell, 2] + lattice[j, 2] * (half_sizes[cell, 2] * 1.0))
            lattice_signs[cell, j] = _det_sign_at(elbows, base, platform,
                                                  centres[cell, 0] + lattice[j, 0] * (half_sizes[cell, 0] * 1.0),
                                                  centres[cell, 1] + lattice[j, 1] * (half_sizes[cell, 1] * 1.0), c, s)
        for child in range(8):
            offset = corner_signs[child]
            # An elbow family's child across a leg's reach boundary may hold a serial singularity.
            if elbow_family and _serial_in(elbows, base, platform,
                                           centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * 0.5),
                                           centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * 0.5),
                                           centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * 0.5),
                                           half_sizes[cell, 0] * 0.5, half_sizes[cell, 1] * 0.5,
                                           half_sizes[cell, 2] * 0.5):
                out[cell, child] = True
                continue
            known, c, s = _angle_at(angles, known, centres[cell, 2] + offset[2] * (half_sizes[cell, 2] * 0.5))
            sign = _det_sign_at(elbows, base, platform, centres[cell, 0] + offset[0] * (half_sizes[cell, 0] * 0.5),
                                centres[cell, 1] + offset[1] * (half_sizes[cell, 1] * 0.5), c, s)
            straddle = False
            for corner in range(8):
                if lattice_signs[cell, child_corners[child, corner]] != sign:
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
def _cell_point(centres, half_sizes, corner_signs, cell, point):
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
            x, y, phi = _cell_point(centres, half_sizes, corner_signs, cell, point)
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
                                                          charts, max_solutions), len(real), _FK_ROWS)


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
                                                              margin[start:stop]), len(centre), _FK_ROWS)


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
def _wrap(phi):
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
                dphi = _wrap(_finite(solutions[i, j, 2] - poses[i, 2]))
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
def _refine_roots(b, roots, to_centred, p, work):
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
def _isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, pending, pending_lo, pending_chart,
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
            dphi = _wrap(poses[keys[j], 2] - poses[keys[i], 2]) * length_scale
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
                                                             length_scale, max_solutions), len(real), _FK_ROWS)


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
    work = _row_work(charts, max_solutions)
    for row in range(n):
        roots = _isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, work.pending,
                             work.pending_lo, work.pending_chart, work.split, work.split_lo, work.split_chart,
                             work.found, work.found_lo, work.found_width, work.found_chart)
        if roots < 0:
            fallback[row] = True
            continue
        rho0, rho1, rho2 = joints[row, 0], joints[row, 1], joints[row, 2]
        target = min(POLISH_TARGET * max(max(max(rho0, rho1), rho2), 1.0), tol)
        _refine_roots(work.found, roots, to_centred, work.p, work.roots)
        _root_angles(work, roots, centres, centre_cos, centre_sin)
        slot, short = _poses_of_angles(work, roots, base, platform, a, u, usable_length, length_scale, rho0, rho1,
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
"""The work space of one joint vector's solve, allocated once per chunk of rows (:func:`_row_work`).

The isolation's intervals (``pending``, ``split``: twice as many as the
charts or ``_MAX_PENDING``), the one-root intervals ``found`` and their
refinement (``p``, ``roots``: the roots come back in ``roots[0]``), the
angles ``[phi, cos, sin]`` of the roots, the candidates' positions, the
accepted poses ``[x, y, phi, det A, residual]`` and their order, and a
companion matrix for the eigenvalue fallback.
"""


@njit(**JIT_OPTIONS)
def _row_work(charts, max_solutions):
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
def _root_angles(work, roots, centres, centre_cos, centre_sin):
    """``work.angles[k] = [phi, cos phi, sin phi]`` of the refined root of each one-root interval k < roots."""
    for root in range(roots):
        lo, step = work.found_lo[root], work.found_width[root]
        t = (lo + 0.5 * step) + 0.5 * step * work.roots[0, root]
        tt = t * t
        cos_half, sin_half = (1.0 - tt) / (1.0 + tt), 2.0 * t / (1.0 + tt)
        chart = work.found_chart[root]
        cm, sm = centre_cos[chart], centre_sin[chart]
        work.angles[root, 0] = _wrap(centres[chart] + 2.0 * math.atan(t))
        work.angles[root, 1] = cm * cos_half - sm * sin_half
        work.angles[root, 2] = sm * cos_half + cm * sin_half


@njit(**JIT_OPTIONS)
def _poses_of_angles(work, roots, base, platform, a, u, usable_length, length_scale, rho0, rho1, rho2, iterations,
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
            arm_x, arm_y = _arms(platform, c, s)[:2]
            x, y, phi, res, det, converged = _newton_from(
                base, platform, length_scale, base[0, 0] + qx - arm_x, base[0, 1] + qy - arm_y,
                work.angles[root, 0], c, s, rho0, rho1, rho2, iterations, target)
            if res <= tol:
                short = short or not converged
                accepted = work.accepted
                accepted[kept, 0], accepted[kept, 1], accepted[kept, 2] = x, y, _wrap(phi)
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
            bx, by = _platform_point(platform, i, poses[row, 0], poses[row, 1], c, s)
            out[row, i] = _leg_ik(kind, base, axis, distal, low, i, mode[i], bx, by)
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
            x, y, phi = _cell_point(centres, half_sizes, corner_signs, cell, point)
            c, s = math.cos(phi), math.sin(phi)
            for i in range(3):
                bx, by = _platform_point(platform, i, x, y, c, s)
                out[cell, point, i] = _leg_ik(kind, base, axis, distal, low, i, mode[i], bx, by)
    return out


# Outward rounding of the interval bounds: this share of the magnitudes involved.
_OUTWARD = 1e-12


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
            bx, by = _platform_point(platform, i, centres[cell, 0], centres[cell, 1], c, s)
            dx, dy = bx - base[i, 0], by - base[i, 1]
            b, w = distal[i], mode[i]
            delta = _cell_reach_radius(platform, i, planar, half_sizes[cell, 2], dx, dy, b)
            everywhere, nowhere = _leg_reach(kind, axis, b, i, dx, dy, delta)
            if kind == PRISMATIC:
                ux, uy = axis[i, 0], axis[i, 1]
                along, across = ux * dx + uy * dy, ux * dy - uy * dx
                if nowhere:
                    lo = hi = np.nan
                else:
                    near, far = max(across - delta, -b), min(across + delta, b)
                    largest = max(near * near, far * far)
                    smallest = 0.0 if near <= 0.0 <= far else min(near * near, far * far)
                    root_lo, root_hi = math.sqrt(max(b * b - largest, 0.0)), math.sqrt(max(b * b - smallest, 0.0))
                    if w > 0:
                        lo, hi = along - delta + root_lo, along + delta + root_hi
                    else:
                        lo, hi = along - delta - root_hi, along + delta - root_lo
                    if delta > 0.0:
                        slack = _OUTWARD * (1.0 + abs(along) + delta + b)
                        lo, hi = lo - slack, hi + slack
                limited = True
            else:
                a = axis[i, 0]
                r = math.hypot(dx, dy)
                r_lo, r_hi = max(r - delta, 0.0), r + delta
                shortest, longest = abs(a - b), a + b
                if nowhere or not (with_bounds or not periodic[i]):
                    lo = hi = np.nan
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
                        slack = _OUTWARD * (1.0 + abs(psi) + math.pi)
                        lo, hi = lo - slack, hi + slack
                    # The interval starts where the inverse kinematics puts its angles.
                    shift = low[i] + (lo - low[i]) % two_pi - lo
                    lo, hi = lo + shift, hi + shift
                limited = not periodic[i]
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
def _leg_reach(kind, axis, b, i, dx, dy, delta):
    """Whether leg i reaches every point of the disc of radius ``delta`` about ``A_i + (dx, dy)``, and whether none."""
    if kind == PRISMATIC:
        across = axis[i, 0] * dy - axis[i, 1] * dx
        return -b <= across - delta and across + delta <= b, across - delta > b or across + delta < -b
    a = axis[i, 0]
    r = math.hypot(dx, dy)
    r_lo, r_hi = max(r - delta, 0.0), r + delta
    shortest, longest = abs(a - b), a + b
    return shortest <= r_lo and r_hi <= longest, r_hi < shortest or r_lo > longest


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
        serial[cell] = _serial_in(elbows, base, platform, centres[cell, 0], centres[cell, 1], centres[cell, 2],
                                  half_sizes[cell, 0], half_sizes[cell, 1], half_sizes[cell, 2])
    return serial


@njit(**JIT_OPTIONS)
def _serial_in(elbows, base, platform, x, y, phi, half_x, half_y, half_phi):
    """Whether some leg reaches part of the cell of centre ``(x, y, phi)`` and half sizes ``half_*`` only."""
    kind, axis, distal = elbows[0], elbows[1], elbows[2]
    c, s = math.cos(phi), math.sin(phi)
    planar = math.hypot(half_x, half_y)
    for i in range(3):
        bx, by = _platform_point(platform, i, x, y, c, s)
        dx, dy = bx - base[i, 0], by - base[i, 1]
        delta = _cell_reach_radius(platform, i, planar, half_phi, dx, dy, distal[i])
        everywhere, nowhere = _leg_reach(kind, axis, distal[i], i, dx, dy, delta)
        if not (everywhere or nowhere):
            return True
    return False


@njit(**JIT_OPTIONS)
def _cell_reach_radius(platform, i, planar, half_phi, dx, dy, b):
    """How far ``B_i`` moves over a cell, at most, widened outward by the rounding margin when it moves at all."""
    delta = planar + math.hypot(platform[i, 0], platform[i, 1]) * half_phi
    if delta > 0.0:
        delta += _OUTWARD * (1.0 + abs(dx) + abs(dy) + b + delta)
    return delta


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
            cx, cy, tx, ty = _elbow(kind, base, axis, i, joints[row, i])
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
            _pose_modes(kind, base, axis, platform, poses[row, k, 0], poses[row, k, 1], poses[row, k, 2], joints[row],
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
            points[i, 0], points[i, 1] = _elbow(kind, base, axis, i, joints[row, i])[:2]
        x, y, phi, res = _newton_one(points, platform, length_scale, poses[row], distal, iterations)
        out[row, 0], out[row, 1], out[row, 2], residual[row] = x, y, _wrap(phi), res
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
            points[i, 0], points[i, 1] = _elbow(kind, base, axis, i, joints[row, i])[:2]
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

    The 3-RPR's fast path (:func:`fast_solutions`) with the elbows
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
        max_solutions), len(joints), _FK_ROWS)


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
    work = _row_work(charts, max_solutions)
    points, a = np.empty((3, 2)), np.empty((2, 2))
    u = np.empty((2, 2))
    for k in range(2):
        u[k, 0], u[k, 1] = platform[k + 1, 0] - platform[0, 0], platform[k + 1, 1] - platform[0, 1]
    rho0, rho1, rho2 = distal[0], distal[1], distal[2]
    target = min(POLISH_TARGET * max(max(max(rho0, rho1), rho2), 1.0), tol)
    for row in range(n):
        largest = 1.0
        for i in range(3):
            points[i, 0], points[i, 1] = _elbow(kind, base, axis, i, joints[row, i])[:2]
            largest = max(largest, max(abs(points[i, 0]), abs(points[i, 1])))
        for k in range(2):
            a[k, 0], a[k, 1] = points[k + 1, 0] - points[0, 0], points[k + 1, 1] - points[0, 1]
        usable_length = CRAMER_TOLERANCE * largest
        roots = _isolate_row(real, row, margin, to_bernstein, charts, tau, max_solutions, work.pending,
                             work.pending_lo, work.pending_chart, work.split, work.split_lo, work.split_chart,
                             work.found, work.found_lo, work.found_width, work.found_chart)
        solved = False
        if roots >= 0:
            _refine_roots(work.found, roots, to_centred, work.p, work.roots)
            _root_angles(work, roots, centres, centre_cos, centre_sin)
            slot, short = _poses_of_angles(work, roots, points, platform, a, u, usable_length, length_scale, rho0,
                                           rho1, rho2, np.int64(NEWTON_ITERATIONS), target, tol, max_solutions,
                                           poses, det_a, residual, row)
            solved = slot == roots and not short
        if not solved:
            for slot in range(max_solutions):
                poses[row, slot, 0] = poses[row, slot, 1] = poses[row, slot, 2] = np.nan
                det_a[row, slot] = residual[row, slot] = np.nan
            angles = _eigen_angles(real, row, work)
            slot, short = _poses_of_angles(work, angles, points, platform, a, u, usable_length, length_scale, rho0,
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
                work.angles[found, 0] = _wrap(math.atan2(unit.imag, unit.real))
                work.angles[found, 1], work.angles[found, 2] = unit.real, unit.imag
                found += 1
        break
    return found
