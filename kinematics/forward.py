"""Forward kinematics: every real assembly mode, for any family; the 3-RPR's solver.

:func:`forward_kinematics` asks the geometry (:meth:`kinematics.Manipulator.forward_kinematics`).
Every family's forward kinematics is a 3-RPR's: once the joints are given,
the elbows ``C_i`` are fixed and the platform meets ``|B_i - C_i| = b_i``.
This module solves that problem for fixed base points
(:func:`fixed_base_solutions`, the 3-RPR's); :mod:`kinematics.families.elbows`
solves it for base points that move with the joints.

Method
------
Put the origin of the base frame at ``A_1`` and of the platform frame at
``p_1``.  With ``Q = B_1 - A_1``, ``a_i = A_i - A_1`` and ``u_i = p_i - p_1``
the leg equations read ``|Q|^2 = rho_1^2`` and
``|Q + R(phi) u_i - a_i|^2 = rho_i^2`` (i = 2, 3).  Subtracting leg 1 leaves
two equations linear in ``Q``; Cramer's rule gives ``Q = N(phi) / D(phi)``
and leg 1 becomes ``E(phi) = |N|^2 - rho_1^2 D^2 = 0``.  In ``z = e^{i phi}``
``D`` has degree 2 and the degree-4 harmonics of ``|N|^2`` cancel, so ``E`` is
a trigonometric polynomial of degree 3: ``z^3 E(z)`` is a polynomial of
degree 6 whose unit-circle roots are the solutions, at most six.  ``E`` is
quadratic in ``rho^2``: the coefficients of a whole batch are one small
matrix product (seven monomials of ``rho^2`` times a per-geometry table).

Certified root isolation (compiled: ``_root_kernels.fast_solutions``).  The
circle is cut into ``_CHARTS`` arcs of width ``h``, the first centred on
``-pi + h``, so that
``phi = +-pi`` is an interior point of the last arc and needs no special
case.  On the arc centred on ``m`` the half-angle ``t = tan((phi - m) / 2)``
turns ``E`` into the polynomial ``P(t) = (1 + t^2)^3 E`` of degree 6 on
``[-tan(h/4), tan(h/4)]``, and one matrix product gives the Bernstein
coefficients of every arc of a joint vector.  By Descartes' rule of
signs (in Bernstein form) an interval whose seven coefficients all have
one sign holds no root, and one whose coefficients change sign exactly
once holds exactly one.  A coefficient within the rounding margin of zero
(``_ROUNDING`` times the natural scale of ``E``) counts as of unknown sign.
Every other interval is split in two by de Casteljau's algorithm and
tested again, up to ``_root_kernels._LEVELS`` times; a joint vector left with an
undecided interval (its roots closer than about ``h / 2^40``: a near
double root), with too many of them, or with an odd count goes to the
fallback.  Each one-root interval is refined on ``P`` in Horner form (no
trigonometric function): Newton's method from the zero of the Bernstein
control polygon, then, for the few iterates that did not settle inside
their interval, from the same start, Newton's method safeguarded by
bisection.  The angle comes back as ``m + 2 atan(t)``, its cosine and sine
as rational functions of ``t``.

The fallback finds the roots of ``z^3 E(z)`` as eigenvalues of batched
companion matrices and tries every near-unit-circle root.

Every root is turned into a pose by Cramer's rule.  Near the angles where
``D(phi) = 0`` the two lines are nearly parallel (or one of them nearly
vanishes), and the two intersections of the better-conditioned line with
the leg-1 circle are tried as well: there two assembly modes can share one
orientation, which makes a double root of ``E``.  Each candidate is
polished by Newton's method on the three leg equations, carrying
``cos phi`` and ``sin phi`` along (only the unconverged candidates
iterate; the target shrinks near singular poses; a step that no longer
lowers a small residual is undone), validated by its leg-length residual,
and merged with its duplicates (double roots, which are singular poses,
and the extra candidates).  A joint vector whose certified roots do not
all give an accepted pose, or whose poses did not reach the target, is
solved again by the fallback, with more Newton steps.

Architecture singularities: ``E`` vanishing identically, and a platform
congruent to the base (``R(phi_0) u_i = a_i``) with three equal leg lengths,
where the platform translates on the leg-1 circle at ``phi_0``, raise
:class:`ArchitectureSingularityError`.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

# Newton's method and the fast path's constants are the compiled kernels' (frozen into them).
from . import _root_kernels
from ._kernels import NOISE_FLOOR, POLISH_TARGET, WELL_CONDITIONED
from ._root_kernels import CRAMER_TOLERANCE, LINE_CIRCLE, MERGE_RADIUS, NEWTON_ITERATIONS
from .errors import ArchitectureSingularityError, InputError
from .geometry import wrap_angle
from .inverse import as_joints, as_poses
from .model import Manipulator

__all__ = ["MAX_SOLUTIONS", "ForwardSolutions", "ArchitectureSingularityError",
           "forward_kinematics", "solution_counts", "newton_polish", "fk_polynomial", "fixed_base_solutions",
           "fixed_base_counts", "fixed_base_box_counts", "fixed_base_polish", "single_mode_tags", "check_coefficients",
           "KERNEL_TABLES", "BERNSTEIN_MARGIN", "unit_circle_roots"]

MAX_SOLUTIONS = 6

# A root this close to the unit circle is tried as a real solution; the
# residual check afterwards decides.  Loose on purpose: near a double root
# the two roots leave the circle by about sqrt(machine epsilon).
_CIRCLE_TOLERANCE = 1e-3
# A polynomial whose coefficients are all below this share of their
# natural scale vanishes identically.
_IDENTICALLY_ZERO = 1e-11
# Relative tolerance of the congruence test of base and platform.
_CONGRUENT = 1e-9
_FALLBACK_ITERATIONS = 40

# The certified isolation (its split levels and the other constants of the
# fast path are the kernel's): arcs, rounding margin (share of the natural
# scale of E, about ten times the coefficients' rounding error).
_CHARTS = 8
_ROUNDING = 3e-14
# The fallback works on blocks of this many joint vectors.
_BLOCK = 32768


@dataclass(frozen=True)
class ForwardSolutions:
    """Every real assembly mode of a batch of joint vectors.

    Attributes
    ----------
    poses : array, shape (n, 6, 3)
        Solutions sorted by phi, padded with NaN.
    count : array of int, shape (n,)
        Number of real solutions of each joint vector.
    det_a : array, shape (n, 6)
        ``det A`` of each solution, NaN in the padding.
    residual : array, shape (n, 6)
        Largest leg-length error of each solution, NaN in the padding.
    working_mode : array of int8, shape (n, 6, 3)
        The working mode each solution is in (+-1 per leg; 0 at a serial
        singularity and in the padding); by default ``(1, 1, 1)`` on every
        solution, a family of one working mode's.
    """

    poses: np.ndarray
    count: np.ndarray
    det_a: np.ndarray
    residual: np.ndarray
    working_mode: np.ndarray | None = None

    def __post_init__(self):
        if self.working_mode is None:
            object.__setattr__(self, "working_mode", single_mode_tags(self.count))

    @property
    def valid(self):
        """Mask of the real solutions, shape (n, 6)."""
        return np.arange(MAX_SOLUTIONS) < self.count[:, None]

    def solutions(self, index):
        """Poses of one joint vector, shape (count, 3)."""
        return self.poses[index, : self.count[index]]

    def take(self, rows):
        """The solutions of the joint vectors ``rows`` (int array, shape (k,)), as a ForwardSolutions."""
        return ForwardSolutions(poses=self.poses[rows], count=self.count[rows], det_a=self.det_a[rows],
                                residual=self.residual[rows], working_mode=self.working_mode[rows])


# --------------------------------------------------------------------------
# The polynomial E, per geometry and per joint vector.

def _mul(p, q):
    """Product of trigonometric polynomials stored by harmonic (last axis)."""
    out = np.zeros(p.shape[:-1] + (p.shape[-1] + q.shape[-1] - 1,), dtype=complex)
    for k in range(p.shape[-1]):
        out[..., k : k + q.shape[-1]] += p[..., k : k + 1] * q
    return out


def _harmonics(a, u):
    """Coefficients of the linear system in z, harmonics -1, 0, 1.

    ``a`` and ``u`` are the complex ``a_i``, ``u_i`` (i = 2, 3).  Returns ``m``
    of shape (2, 2, 3) (equation, component, harmonic) and the rho-free part
    ``g`` of the right-hand side, shape (2, 3).
    """
    m = np.zeros((2, 2, 3), dtype=complex)
    # Row 2(R u_i - a_i): 2 Re(z u) = u z + conj(u) / z; 2 Im(z u) = -i u z + i conj(u) / z.
    m[:, 0, 2], m[:, 0, 0], m[:, 0, 1] = u, np.conj(u), -2 * a.real
    m[:, 1, 2], m[:, 1, 0], m[:, 1, 1] = -1j * u, 1j * np.conj(u), -2 * a.imag
    g = np.zeros((2, 3), dtype=complex)
    w = np.conj(a) * u
    g[:, 2], g[:, 0], g[:, 1] = w, np.conj(w), -(np.abs(u) ** 2 + np.abs(a) ** 2)
    return m, g


@dataclass(frozen=True, eq=False)
class _Model:
    """Everything the solver needs from a geometry, computed once per call."""

    base: np.ndarray         # (3, 2)
    platform: np.ndarray     # (3, 2)
    a: np.ndarray            # (2, 2)  A_i - A_1, i = 2, 3
    u: np.ndarray            # (2, 2)  p_i - p_1, i = 2, 3
    table: np.ndarray        # (7, 7) complex: monomials -> harmonics -3..3 of E
    real_table: np.ndarray   # (7, 7) real: monomials -> [c0, alpha1, beta1, ...]
    numerators: np.ndarray   # (2, 3, 5) complex: [1, w2, w3] -> harmonics of N_x, N_y
    numerator_sizes: np.ndarray  # (2, 3): sum over the harmonics of |numerators|
    d_size: float            # sum of |harmonics of D|
    congruent: bool          # R(phi_0) u_i = a_i for some phi_0
    length_scale: float
    usable_length: float     # a row of the linear system shorter than this is unusable
    kernel_arrays: tuple     # base, platform, a, u (writable copies), usable_length: for the kernel


def build_model(geometry) -> _Model:
    """The solver's model of a geometry; read it as ``geometry.solver_model``, which keeps it."""
    base = np.asarray(geometry.base, dtype=float)
    platform = np.asarray(geometry.platform, dtype=float)
    a = base[1:] - base[0]
    u = platform[1:] - platform[0]
    ac, uc = a[:, 0] + 1j * a[:, 1], u[:, 0] + 1j * u[:, 1]
    m, g = _harmonics(ac, uc)
    (m2x, m2y), (m3x, m3y) = m

    def pad(p):  # degree 1 -> width 5
        return np.pad(p, (1, 1))

    # N = N_0 + w2 N_2 + w3 N_3 with w_i = rho_i^2 - rho_1^2.
    nx = np.stack([_mul(g[0], m3y) - _mul(g[1], m2y), pad(m3y), pad(-m2y)])
    ny = np.stack([_mul(g[1], m2x) - _mul(g[0], m3x), pad(-m3x), pad(m2x)])
    d = _mul(m2x, m3y) - _mul(m2y, m3x)

    def pair(i, j):
        return _mul(nx[i], nx[j]) + _mul(ny[i], ny[j])

    # Monomials [1, w2, w3, w2^2, w2 w3, w3^2, rho_1^2]; E has width 9, and its
    # degree-4 harmonics cancel.
    table = np.stack([pair(0, 0), 2 * pair(0, 1), 2 * pair(0, 2), pair(1, 1),
                      2 * pair(1, 2), pair(2, 2), -_mul(d, d)])[:, 1:-1]
    real_table = np.column_stack([table[:, 3].real]
                                 + [f(table[:, 3 + k]) for k in (1, 2, 3)
                                    for f in (lambda c: 2 * c.real, lambda c: -2 * c.imag)])
    # Congruence: the rotation z0 taking u_2 to a_2 also takes u_3 to a_3.
    size = max(float(np.abs(base).max()), float(np.abs(platform).max()), 1.0)
    z0 = ac[0] / uc[0]
    z0 /= abs(z0)
    congruent = bool(np.abs(z0 * uc - ac).max() <= _CONGRUENT * size)
    numerators = np.stack([nx, ny])
    usable_length = CRAMER_TOLERANCE * max(float(np.abs(base).max()), 1.0)
    return _Model(base=base, platform=platform, a=a, u=u, table=table, real_table=real_table,
                  numerators=numerators, numerator_sizes=np.abs(numerators).sum(axis=2),
                  d_size=float(np.abs(d).sum()), congruent=congruent,
                  length_scale=geometry.characteristic_length, usable_length=usable_length,
                  kernel_arrays=tuple(np.array(v, dtype=float) for v in (base, platform, a, u)) + (usable_length,))


def _monomials(joints):
    sq = joints**2
    w2, w3 = sq[:, 1] - sq[:, 0], sq[:, 2] - sq[:, 0]
    return np.column_stack([np.ones(len(sq)), w2, w3, w2 * w2, w2 * w3, w3 * w3, sq[:, 0]])


def _scale(model, monomials):
    """Natural magnitude of the terms of E: ``(sum|N_x|)^2 + (sum|N_y|)^2 + rho_1^2 (sum|D|)^2``."""
    sizes = np.abs(np.einsum("nm,cmh->nch", monomials[:, :3], model.numerators)).sum(axis=2)
    return (sizes**2).sum(axis=1) + monomials[:, 6] * model.d_size**2


def _scale_bound(model, monomials):
    """An upper bound of :func:`_scale` (triangle inequality), in real arithmetic.

    It also bounds every term of the monomial expansion of E, so it sets
    the rounding error of the coefficients.
    """
    sizes = np.einsum("nm,cm->nc", np.abs(monomials[:, :3]), model.numerator_sizes)
    return (sizes**2).sum(axis=1) + monomials[:, 6] * model.d_size**2


def fk_polynomial(geometry, joints):
    """The trigonometric polynomial ``E(phi)`` of each joint vector of a 3-RPR.

    Parameters
    ----------
    geometry : kinematics.families.RPR
    joints : array, shape (n, 3)

    Returns
    -------
    coefficients : array of complex, shape (n, 7)
        ``E(phi) = sum_k c[:, k + 3] e^{i k phi}`` for k = -3..3.
    scale : array, shape (n,)
        Natural magnitude of the terms of E, for relative tolerances.
    """
    joints = as_joints(joints, geometry)
    model = geometry.solver_model
    monomials = _monomials(joints)
    return monomials @ model.table, _scale(model, monomials)


def _to_complex(real):
    """Real coefficients [c0, alpha1, beta1, ...] -> complex c_-3..c_3."""
    pos = 0.5 * (real[:, 1::2] - 1j * real[:, 2::2])  # c_1, c_2, c_3
    return np.concatenate([np.conj(pos[:, ::-1]), real[:, :1].astype(complex), pos], axis=1)


# --------------------------------------------------------------------------
# Certified root isolation: Bernstein coefficients on half-angle charts.

def _chart_tables(charts, offset=0.0):
    """Constant tables of the charts (they do not depend on the geometry), their centres turned by ``offset``.

    Returns the chart centres, ``tau = tan(h / 4)``, the map from the real
    coefficients of E to the Bernstein coefficients of each chart's ``P(t)``
    on ``[-tau, tau]``, shape (7 * charts, 7) with row ``i * charts + j``
    for coefficient i of chart j, and the map from the Bernstein
    coefficients on any interval to the monomial ones in the centred
    variable ``u`` in ``[-1, 1]``, shape (7, 7).
    """
    poly = np.polynomial.polynomial
    h = 2 * np.pi / charts
    centres = -np.pi + h * np.arange(1, charts + 1) + offset
    tau = np.tan(h / 4)
    # (1 + t^2)^3 times 1, cos k theta, sin k theta, with theta = 2 atan t:
    # cos k theta + i sin k theta = (1 + i t)^(2k) / (1 + t^2)^k.
    half_angle = np.zeros((7, 7))
    half_angle[0] = poly.polypow([1.0, 0.0, 1.0], 3)
    for k in (1, 2, 3):
        power = poly.polypow(np.array([1.0, 1j]), 2 * k)
        rest = poly.polypow([1.0, 0.0, 1.0], 3 - k)
        for row, part in ((2 * k - 1, power.real), (2 * k, power.imag)):
            product = poly.polymul(part, rest)
            half_angle[row, : len(product)] = product
    # Monomials in t -> monomials in s on [0, 1] with t = -tau + 2 tau s -> Bernstein.
    shift = np.zeros((7, 7))
    for i in range(7):
        row = poly.polypow([-tau, 2 * tau], i)
        shift[i, : len(row)] = row
    bernstein = np.array([[comb(k, i) / comb(6, i) if i <= k else 0.0 for k in range(7)]
                          for i in range(7)])
    to_bernstein = np.zeros((charts, 7, 7))
    for j, centre in enumerate(centres):
        rotation = np.eye(7)  # coefficients of E(centre + theta)
        for k in (1, 2, 3):
            c, s = np.cos(k * centre), np.sin(k * centre)
            rotation[2 * k - 1, 2 * k - 1] = rotation[2 * k, 2 * k] = c
            rotation[2 * k, 2 * k - 1], rotation[2 * k - 1, 2 * k] = s, -s
        to_bernstein[j] = rotation @ half_angle @ shift @ bernstein
    # Bernstein basis comb(6, i) s^i (1 - s)^(6 - i) with s = (1 + u) / 2, in powers of u.
    centred = np.zeros((7, 7))
    for i in range(7):
        basis = poly.polymul(poly.polypow([0.5, 0.5], i), poly.polypow([0.5, -0.5], 6 - i))
        centred[:, i] = comb(6, i) * basis
    return centres, tau, to_bernstein.transpose(2, 0, 1).reshape(7 * charts, 7), centred


_CENTRES, _TAU, _TO_BERNSTEIN, _TO_CENTRED = _chart_tables(_CHARTS)
# What the fast path's kernel takes of them.
_KERNEL_TABLES = (_TO_BERNSTEIN, _TO_CENTRED, _CENTRES, np.cos(_CENTRES), np.sin(_CENTRES), float(_TAU))
KERNEL_TABLES = _KERNEL_TABLES
"""The chart tables the fast path's kernels take (``_root_kernels.fast_solutions``, ``moving_base_solutions``)."""
# The rounding margin grows with the size of the map to Bernstein form.
_BERNSTEIN_GAIN = float(np.abs(_TO_BERNSTEIN).sum(axis=1).max())
BERNSTEIN_MARGIN = _ROUNDING * _BERNSTEIN_GAIN
"""The rounding margin of the Bernstein coefficients of E, as a share of its natural scale."""
# The box counts try the charts, then the charts turned by half an arc: a
# root that a box spreads over the end of an arc lies mid-arc in the other set.
_BOX_CHARTS = np.stack([_TO_BERNSTEIN, _chart_tables(_CHARTS, np.pi / _CHARTS)[2]])
# The box counts' rounding margin, a share of the natural scale: the interval
# bounds add a few operations per coefficient to the point counts'.
_BOX_ROUNDING = 4 * BERNSTEIN_MARGIN




# --------------------------------------------------------------------------
# The eigenvalue fallback.

def unit_circle_roots(coefficients, scale):
    """The roots near the unit circle of self-reciprocal Laurent polynomials, by companion eigenvalues.

    Shared with :mod:`kinematics.joint_slice`, whose curves in theta are
    polynomials of the same form.

    Parameters
    ----------
    coefficients : array of complex, shape (n, 7)
        Row i holds ``c_-3, ..., c_3`` of ``sum_k c_k z^k``; the degree drops
        symmetrically where the end coefficients vanish.
    scale : array of float, shape (n,)
        A bound on each polynomial's size: rows below rounding of it are
        identically zero and have no roots.

    Returns
    -------
    rows : array of int, shape (m,)
        The polynomial each root belongs to.
    angle, cos, sin : array of float, shape (m,)
        The root's angle in ``[-pi, pi)`` and its cosine and sine.
    """
    magnitude = np.abs(coefficients)
    rows, roots = [np.zeros(0, int)], [np.zeros(0, complex)]
    # The polynomial is self-reciprocal, so its two end coefficients vanish
    # together and the degree drops symmetrically: solve each degree apart.
    remaining = magnitude.max(axis=1) > _IDENTICALLY_ZERO * scale
    for degree in (3, 2, 1):
        lead = magnitude[:, 3 + degree]
        group = remaining & (lead > 1e-12 * magnitude.max(axis=1))
        remaining &= ~group
        if not group.any():
            continue
        # Highest power first: c_degree, ..., c_-degree.
        poly = coefficients[group][:, 3 - degree : 4 + degree][:, ::-1]
        size = 2 * degree
        companion = np.zeros((group.sum(), size, size), dtype=complex)
        companion[:, 0, :] = -poly[:, 1:] / poly[:, :1]
        companion[:, np.arange(1, size), np.arange(size - 1)] = 1.0
        values = np.linalg.eigvals(companion)
        near = np.abs(np.abs(values) - 1.0) < _CIRCLE_TOLERANCE
        row, col = np.nonzero(near)
        rows.append(np.nonzero(group)[0][row])
        roots.append(values[row, col])
    rows, roots = np.concatenate(rows), np.concatenate(roots)
    unit = roots / np.abs(roots)
    return rows, wrap_angle(np.angle(unit)), unit.real, unit.imag


# --------------------------------------------------------------------------
# From angles to poses: Cramer's rule, line-circle, Newton's method.

def _candidate_positions(model, rho_t, c, s):
    """Positions ``Q = B_1 - A_1`` for candidate angles (cosine c, sine s).

    ``rho_t`` (3, m) holds the leg lengths.  Returns the positions (2, k),
    possibly more than the input (two candidates from a line-circle
    intersection where the two lines are nearly parallel), and the input
    column each comes from (None when they are the input, one to one).
    """
    ux, uy = model.u[:, 0, None], model.u[:, 1, None]
    # The rows are 2 (R u_i - a_i) = 2 (vx_i, vy_i); the right-hand sides r_i.
    vx = c * ux - s * uy - model.a[:, 0, None]
    vy = s * ux + c * uy - model.a[:, 1, None]
    sq = rho_t * rho_t
    r = 0.5 * (sq[1:] - sq[0] - (vx * vx + vy * vy))  # halved, as the rows
    det = vx[0] * vy[1] - vy[0] * vx[1]
    norm2 = vx * vx + vy * vy
    # Small when the two lines are nearly parallel or one of them nearly
    # vanishes (its leg-difference equation holds for every Q): the squared
    # determinant over the larger squared row norm, squared.
    larger = np.maximum(norm2[0], norm2[1])
    conditioning = det * det / np.maximum(larger * larger, 1e-300)
    ill = np.nonzero(conditioning <= LINE_CIRCLE**2)[0]
    if not len(ill):
        return np.stack([(r[0] * vy[1] - vy[0] * r[1]) / det,
                         (vx[0] * r[1] - r[0] * vx[1]) / det]), None
    index = np.nonzero(conditioning > CRAMER_TOLERANCE**2)[0]
    positions = [np.stack([(r[0] * vy[1] - vy[0] * r[1])[index] / det[index],
                           (vx[0] * r[1] - r[0] * vx[1])[index] / det[index]])]
    source = [index]

    # Near the angles where D(phi) = 0 the two lines are (nearly) parallel:
    # intersect the better conditioned one with the leg-1 circle |Q| = rho_1
    # and keep both points.
    which = np.argmax(norm2[:, ill], axis=0)
    length = np.sqrt(norm2[which, ill])
    usable = length > model.usable_length
    ill, which, length = ill[usable], which[usable], length[usable]
    unit_x, unit_y = vx[which, ill] / length, vy[which, ill] / length
    offset = r[which, ill] / length
    half = np.sqrt(np.clip(sq[0, ill] - offset**2, 0.0, None))
    for sign in (1.0, -1.0):
        positions.append(np.stack([offset * unit_x - sign * half * unit_y,
                                   offset * unit_y + sign * half * unit_x]))
        source.append(ill)
    return np.concatenate(positions, axis=1), np.concatenate(source)


def _largest(rows):
    """Largest of the three rows of a (3, m) array (faster than max(axis=0))."""
    return np.maximum(np.maximum(rows[0], rows[1]), rows[2])


def _legs(model, x, y, c, s):
    """Leg vectors ``d_i = B_i - A_i`` and arms ``R p_i``, each (3, m)."""
    px, py = model.platform[:, 0, None], model.platform[:, 1, None]
    arm_x, arm_y = c * px - s * py, s * px + c * py
    return x + arm_x - model.base[:, 0, None], y + arm_y - model.base[:, 1, None], arm_x, arm_y


# A start far from any root can throw Newton's method out to inf: that column's residual is then NaN, it
# never converges and is dropped, so the overflow it passes through is no error to report.
@np.errstate(over="ignore", invalid="ignore")
def _newton(model, state, rho_t, iterations, target):
    """Newton's method on ``|d_i|^2 = rho_i^2``, only on unconverged columns.

    ``state`` (5, k) holds ``[x, y, phi, cos phi, sin phi]`` and is updated
    in place (phi not wrapped); ``rho_t`` (3, k) the leg lengths.  Returns
    the largest leg-length error (k,), ``det A`` (k,), both at the returned
    poses, and whether each met its target (k,).
    """
    residual, det_a = np.empty(state.shape[1]), np.empty(state.shape[1])
    converged = np.zeros(state.shape[1], dtype=bool)
    resync = np.zeros(state.shape[1], dtype=bool)
    active = None  # every column, without gathering
    # The last step's residuals, states and det A, to undo it; the first pass binds them before any reads them.
    before, saved, saved_det = np.empty(0), np.empty((5, 0)), np.empty(0)
    for iteration in range(iterations + 1):
        x, y, phi, c, s = state if active is None else state[:, active]
        ra = rho_t if active is None else rho_t[:, active]
        dx, dy, arm_x, arm_y = _legs(model, x, y, c, s)
        norm2 = dx * dx + dy * dy
        res = _largest(np.abs(np.sqrt(norm2) - ra))
        # The gradient of |d_i|^2 / 2 is row i of A, [d_i, R p_i x d_i].
        a0, a1, a2 = dx
        b0, b1, b2 = dy
        c0, c1, c2 = arm_x * dy - arm_y * dx
        k00, k01, k02 = b1 * c2 - b2 * c1, a2 * c1 - a1 * c2, a1 * b2 - a2 * b1
        det = a0 * k00 + b0 * k01 + c0 * k02
        # Near a singularity a small residual still leaves a large error in
        # the pose (it is the residual over the smallest singular value):
        # there the target shrinks with the normalized det A.
        # A leg of zero length (a platform point on its base point) zeroes
        # its row of A: the pose is singular, conditioning 0, not 0 / 0.
        scale = np.sqrt(norm2[0] * norm2[1] * norm2[2]) * (model.length_scale * WELL_CONDITIONED)
        conditioning = np.minimum(np.divide(np.abs(det), scale, out=np.zeros_like(det), where=scale > 0), 1.0)
        if active is None:
            stepping = res > target * conditioning
            residual[:], det_a[:], converged[:] = res, det, ~stepping
        else:
            stepping = res > target[active] * conditioning
            # A step that did not lower an already small residual has reached
            # the rounding floor: undo it and stop there.
            worse = (res >= before) & (before <= NOISE_FLOOR * target[active])
            if worse.any():
                undo = active[worse]
                state[:, undo] = saved[:, worse]
                res[worse], det[worse] = before[worse], saved_det[worse]
                stepping &= ~worse
            residual[active], det_a[active], converged[active] = res, det, ~stepping
        if iteration == iterations or not stepping.any():
            break
        index = np.nonzero(stepping)[0]
        active = index if active is None else active[index]
        if len(index) < len(res):
            x, y, phi, c, s, det = x[index], y[index], phi[index], c[index], s[index], det[index]
            a0, a1, a2, b0, b1, b2, c0, c1, c2, k00, k01, k02 = (
                v[index] for v in (a0, a1, a2, b0, b1, b2, c0, c1, c2, k00, k01, k02))
            ra, norm2, res = ra[:, index], norm2[:, index], res[index]
        before, saved, saved_det = res, np.stack([x, y, phi, c, s]), det
        g0, g1, g2 = 0.5 * (norm2 - ra * ra)
        # Solve by the adjugate so that a singular Jacobian (a double root)
        # stops the step instead of raising.
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        step_x = (k00 * g0 + (b2 * c0 - b0 * c2) * g1 + (b0 * c1 - b1 * c0) * g2) * inv
        step_y = (k01 * g0 + (a0 * c2 - a2 * c0) * g1 + (a1 * c0 - a0 * c1) * g2) * inv
        step_phi = (k02 * g0 + (a2 * b0 - a0 * b2) * g1 + (a0 * b1 - a1 * b0) * g2) * inv
        # Rotate (cos, sin) by -step_phi; the series is exact to rounding for
        # |step| <= 1e-2, larger steps call the trigonometric functions.
        d2 = step_phi * step_phi
        cos_step = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
        sin_step = step_phi * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
        large = np.abs(step_phi) > 1e-2
        if large.any():
            cos_step[large], sin_step[large] = np.cos(step_phi[large]), np.sin(step_phi[large])
            resync[active[large]] = True
        state[:, active] = (x - step_x, y - step_y, phi - step_phi,
                            c * cos_step + s * sin_step, s * cos_step - c * sin_step)
    # After a large step phi may have lost digits (Newton's method can throw
    # a bad start far away): the evaluated rotation is the truth.
    if resync.any():
        state[2, resync] = np.arctan2(state[4, resync], state[3, resync])
    return residual, det_a, converged


def newton_polish(geometry: Manipulator, poses, joints, iterations=NEWTON_ITERATIONS):
    """Newton's method on the leg equations ``|B_i - C_i(q_i)|^2 = b_i^2`` (the 3-RPR's ``|B_i - A_i| = rho_i``).

    A pose stops iterating once its leg-length error is below
    ``1e-13 * max(rho)``, a bound that shrinks in proportion to the
    normalized ``det A`` below 0.01 (near a singularity a small residual
    still leaves a large error in the pose).

    Parameters
    ----------
    geometry : Manipulator
    poses : array, shape (k, 3)
        Starting poses.
    joints : array, shape (k, 3)
        Target joint vectors.
    iterations : int
        Largest number of Newton steps.

    Returns
    -------
    poses : array, shape (k, 3)
        Polished poses, phi wrapped to ``[-pi, pi)``.
    residual : array, shape (k,)
        Largest leg-length error after the last iteration.
    """
    poses = as_poses(poses)
    joints = as_joints(joints, geometry)
    if joints.shape != poses.shape:
        raise ValueError(f"poses and joints must have the same shape, got {poses.shape} "
                         f"and {joints.shape}")
    return geometry.newton_polish(poses, joints, int(iterations))


def fixed_base_polish(model, poses, joints, iterations):
    """:func:`newton_polish` for fixed base points: ``model`` from :func:`build_model`, rho = joints (k, 3)."""
    state = np.stack([poses[:, 0], poses[:, 1], poses[:, 2],
                      np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    target = POLISH_TARGET * np.maximum(joints.max(axis=1), 1.0)
    residual, _, _ = _newton(model, state, np.ascontiguousarray(joints.T), iterations, target)
    return np.column_stack([state[0], state[1], wrap_angle(state[2])]), residual


# --------------------------------------------------------------------------
# Merging and the result table.

def _keep_distinct(x, y, phi, rows, length_scale):
    """Mask of the candidates to keep: drop later duplicates of one pose.

    The candidates are sorted by (row, phi).  Duplicates have nearly equal
    phi, so only rows with two candidates close in phi (the first and last
    of a row included, across phi = +-pi) are compared pairwise.
    """
    keep = np.ones(len(rows), dtype=bool)
    if len(rows) < 2:
        return keep
    radius = MERGE_RADIUS * max(length_scale, 1.0)
    phi_radius = radius / max(length_scale, 1e-300)
    new_row = np.flatnonzero(rows[1:] != rows[:-1]) + 1
    first = np.concatenate([[0], new_row])
    last = np.concatenate([new_row - 1, [len(rows) - 1]])
    close = np.diff(phi) < phi_radius
    close[new_row - 1] = False
    wrap = (last > first) & (2 * np.pi - (phi[last] - phi[first]) < phi_radius)
    if not (close.any() or wrap.any()):
        return keep
    flagged = np.zeros(int(rows[-1]) + 1, dtype=bool)
    flagged[rows[1:][close]] = True
    flagged[rows[first[wrap]]] = True
    index = np.nonzero(flagged[rows])[0]
    sub_rows = rows[index]
    slot = np.arange(len(index)) - np.searchsorted(sub_rows, sub_rows)
    _, group = np.unique(sub_rows, return_inverse=True)
    width = int(slot.max()) + 1
    table = np.full((group.max() + 1, width, 3), np.nan)
    table[group, slot] = np.column_stack([x[index], y[index], phi[index]])
    delta = table[:, :, None, :] - table[:, None, :, :]
    delta[..., 2] = wrap_angle(delta[..., 2]) * length_scale
    distance = np.linalg.norm(delta, axis=-1)
    earlier = np.tril(np.ones((width, width), bool), k=-1)
    duplicate = np.any((distance < radius) & earlier, axis=2)
    keep[index] = ~duplicate[group, slot]
    return keep


def _table(model, n, rows, state, residual):
    """Group the accepted solutions by joint vector, sorted by phi.

    ``state`` (4, k) holds ``[x, y, phi, det A]``.
    """
    if n < 2**22:
        # One integer key: the row, then phi to 2 pi / 2^40.
        phi_key = ((state[2] + np.pi) * (2.0**40 / (2 * np.pi))).astype(np.int64)
        order = np.argsort(rows.astype(np.int64) * 2**40 + np.clip(phi_key, 0, 2**40 - 1),
                           kind="stable")
    else:
        order = np.lexsort((state[2], rows))
    rows, state, residual = rows[order], state[:, order], residual[order]
    keep = _keep_distinct(state[0], state[1], state[2], rows, model.length_scale)
    if not keep.all():
        rows, state, residual = rows[keep], state[:, keep], residual[keep]
    new_row = np.flatnonzero(rows[1:] != rows[:-1]) + 1
    first = np.concatenate([[0], new_row])
    slot = np.arange(len(rows)) - np.repeat(first, np.diff(np.concatenate([first, [len(rows)]])))
    # Six is the proven bound; anything beyond would be numerical noise.
    fits = slot < MAX_SOLUTIONS
    if not fits.all():
        rows, slot, state, residual = rows[fits], slot[fits], state[:, fits], residual[fits]
    flat = rows * MAX_SOLUTIONS + slot
    table = np.full((n * MAX_SOLUTIONS, 3), np.nan)
    res = np.full(n * MAX_SOLUTIONS, np.nan)
    dets = np.full(n * MAX_SOLUTIONS, np.nan)
    table[flat] = state[:3].T
    res[flat] = residual
    dets[flat] = state[3]
    count = np.bincount(rows, minlength=n)
    return ForwardSolutions(poses=table.reshape(n, MAX_SOLUTIONS, 3), count=count,
                            det_a=dets.reshape(n, MAX_SOLUTIONS),
                            residual=res.reshape(n, MAX_SOLUTIONS))


def single_mode_tags(count):
    """The working-mode tags of solutions of a family with one working mode: (1, 1, 1), int8 (n, 6, 3).

    ``count`` (n,) is the number of solutions of each joint vector; the padding is 0.
    """
    valid = np.arange(MAX_SOLUTIONS) < np.asarray(count)[:, None]
    return np.repeat(valid[:, :, None], 3, axis=2).astype(np.int8)


# --------------------------------------------------------------------------

def _poses_from_angles(model, joints, rows, phi, c, s, tol, iterations):
    """Candidate poses at the given angles, polished; the accepted ones.

    Returns the accepted rows, their ``[x, y, phi, det A]`` (4, k) and
    residuals.
    """
    rho_t = np.ascontiguousarray(joints[rows].T)
    positions, source = _candidate_positions(model, rho_t, c, s)
    if source is not None:
        rows, phi, c, s, rho_t = rows[source], phi[source], c[source], s[source], rho_t[:, source]
    p1x, p1y = model.platform[0]
    state = np.stack([model.base[0, 0] + positions[0] - (c * p1x - s * p1y),
                      model.base[0, 1] + positions[1] - (s * p1x + c * p1y),
                      phi, c, s])
    target = np.minimum(POLISH_TARGET * np.maximum(_largest(rho_t), 1.0), tol)
    residual, dets, _ = _newton(model, state, rho_t, iterations, target)
    state[3] = dets  # cos and sin are no longer needed: carry det A instead
    state[2] = wrap_angle(state[2])
    good = residual <= tol
    if good.all():
        return rows, state[:4], residual
    return rows[good], state[:4, good], residual[good]


def forward_kinematics(geometry: Manipulator, joints, *, tol=None, every_working_mode=False):
    """The real assembly modes of each joint vector, tagged with their working modes.

    Parameters
    ----------
    geometry : Manipulator
    joints : array, shape (n, 3)
        Joint vectors ``[q1, q2, q3]`` (the 3-RPR's leg lengths); limits are not enforced.
    tol : float, optional
        Largest leg-length error accepted for a solution, by default
        ``1e-9`` times the largest leg length (at least 1).
    every_working_mode : bool
        Every real assembly mode, in whatever working mode; by default those
        in the geometry's working mode (the 3-RPR has one: every mode).

    Returns
    -------
    ForwardSolutions

    Raises
    ------
    ArchitectureSingularityError
        Where the leg equations admit a continuum of poses.
    """
    return geometry.forward_kinematics(as_joints(joints, geometry), tol, every_working_mode)


def solution_counts(geometry: Manipulator, joints, *, tol=None):
    """Number of assembly modes of each joint vector in the geometry's working mode, faster than FK where it can be.

    ``forward_kinematics(geometry, joints).count``; for the 3-RPR a compiled
    kernel runs the certified isolation of the roots of E without the poses
    (:func:`fixed_base_counts`).

    Parameters
    ----------
    geometry : Manipulator
    joints : array, shape (n, 3)
    tol : float, optional
        As for :func:`forward_kinematics`.

    Returns
    -------
    count : array of int, shape (n,)

    Raises
    ------
    ArchitectureSingularityError
        Where the leg equations admit a continuum of poses.
    """
    return geometry.solution_counts(as_joints(joints, geometry), tol)


def fixed_base_solutions(geometry, joints, tol):
    """Every real assembly mode of validated joint vectors (n, 3) of a 3-RPR (``geometry.solver_model``).

    The fast path, compiled, and the eigenvalue fallback for the joint
    vectors it does not answer; ``tol`` None for the default of
    :func:`forward_kinematics`.
    """
    n = len(joints)
    if tol is None:
        tol = 1e-9 * max(float(joints.max()) if n else 1.0, 1.0)
    model = geometry.solver_model
    real, scale = _coefficients(model, joints, tol)
    if not n:
        return _table(model, 0, np.zeros(0, int), np.zeros((4, 0)), np.zeros(0))
    # Fast path, compiled: certified isolation, bracketed refinement, the
    # poses.  It flags the joint vectors it does not answer: no certified
    # isolation, a certified root that yields no accepted pose, or one that
    # Newton's method left short of its target (a near double root).
    *arrays, fallback = _root_kernels.fast_solutions(
        np.ascontiguousarray(real), _ROUNDING * _BERNSTEIN_GAIN * scale, np.ascontiguousarray(joints), tol,
        _KERNEL_TABLES, model.kernel_arrays, model.length_scale, MAX_SOLUTIONS)
    result = ForwardSolutions(*arrays)
    index = np.nonzero(fallback)[0]
    # Blocks keep the fallback's working arrays in cache.
    for start in range(0, len(index), _BLOCK):
        _fallback(model, joints, real, scale, tol, index[start : start + _BLOCK], result)
    if len(index):
        result.working_mode[...] = single_mode_tags(result.count)
    return result


def fixed_base_counts(geometry, joints, tol):
    """:func:`solution_counts` of validated joint vectors (n, 3) of a 3-RPR.

    Certified root counts, and FK where they are undecided.
    """
    if tol is None:
        tol = 1e-9 * max(float(joints.max()) if len(joints) else 1.0, 1.0)
    model = geometry.solver_model
    real, scale = _coefficients(model, joints, tol)
    count, undecided = _root_kernels.root_counts(np.ascontiguousarray(real), _ROUNDING * _BERNSTEIN_GAIN * scale,
                                            _TO_BERNSTEIN, _CHARTS, MAX_SOLUTIONS)
    if undecided.any():
        count[undecided] = fixed_base_solutions(geometry, joints[undecided], tol).count
    return count


def fixed_base_box_counts(geometry, lower, upper):
    """Certified FK counts of a 3-RPR over joint boxes: the same count at every joint vector of a box, or -1.

    ``E``'s coefficients are quadratic in ``r = rho^2``, so over a box each
    Bernstein coefficient of each chart lies within its linear part's
    reach of its value at the box's centre, plus a bound of its quadratic
    part; the kernel (:func:`kinematics._root_kernels.box_root_counts`) runs
    the test of :func:`fixed_base_counts` on these intervals: an arc whose
    seven intervals all have one sign, or change sign once, holds no root,
    or exactly one, for every polynomial of the box.  A box where every arc
    is decided has no double root of ``E``: it meets no singular pose's
    joint vector, and its FK count is the certified number of roots.

    Parameters
    ----------
    geometry : kinematics.families.RPR
    lower, upper : array, shape (m, 3)
        Boxes of leg lengths, ``0 < lower <= upper``.

    Returns
    -------
    count : array of int, shape (m,)
        -1 where the count is not certified (the box may hold a singular
        image point, or is too large for the test).
    """
    lower = np.asarray(lower, dtype=float).reshape(-1, 3)
    upper = np.asarray(upper, dtype=float).reshape(-1, 3)
    model = geometry.solver_model
    r_low, r_high = lower**2, upper**2
    centre, half = 0.5 * (r_low + r_high), 0.5 * (r_high - r_low)
    # The largest |monomial| over the box bounds the scale of E there (``_scale_bound``).
    largest = np.column_stack([np.ones(len(lower)), np.maximum(np.abs(r_high[:, 1] - r_low[:, 0]),
                                                               np.abs(r_low[:, 1] - r_high[:, 0])),
                               np.maximum(np.abs(r_high[:, 2] - r_low[:, 0]), np.abs(r_low[:, 2] - r_high[:, 0]))])
    scale = _scale_bound(model, np.column_stack([largest, np.zeros((len(lower), 3)), r_high[:, 0]]))
    tables = np.ascontiguousarray(np.einsum("sbk,mk->sbm", _BOX_CHARTS, model.real_table))
    return _root_kernels.box_root_counts(tables, np.ascontiguousarray(centre), np.ascontiguousarray(half),
                                    _BOX_ROUNDING * scale)


def _coefficients(model, joints, tol):
    """The real coefficients of E (n, 7) and their natural scale (n,), after the checks of forward_kinematics."""
    if model.congruent:
        equal = np.abs(joints - joints[:, :1]).max(axis=1) <= tol
        if equal.any():
            raise ArchitectureSingularityError(
                "joints", "architecture singularity: the platform is congruent to the base and joint "
                f"vector(s) {np.nonzero(equal)[0][:10].tolist()} have three equal leg lengths: "
                "the platform can translate on a circle (a continuum of solutions)")
    with np.errstate(over="ignore", invalid="ignore"):
        monomials = _monomials(joints)
        real = np.einsum("nm,mk->nk", monomials, model.real_table)
        scale = _scale_bound(model, monomials)
    check_coefficients(real, scale)
    return real, scale


def check_coefficients(real, scale):
    """Refuse joint vectors whose E (real coefficients (n, 7), natural scale (n,)) overflows or vanishes identically.

    Raises
    ------
    ValueError
        Where the polynomial overflows (joints too large for the geometry).
    ArchitectureSingularityError
        Where E vanishes identically: a continuum of solutions.
    """
    if not (np.isfinite(real).all() and np.isfinite(scale).all()):
        bad = np.nonzero(~(np.isfinite(real).all(axis=1) & np.isfinite(scale)))[0]
        raise InputError("joints", f"joints {bad[:10].tolist()} are too large for the geometry: "
                         "the forward-kinematics polynomial overflows")
    magnitude = np.maximum(np.abs(real[:, 0]),
                           0.5 * np.sqrt(real[:, 1::2] ** 2 + real[:, 2::2] ** 2).max(axis=1))
    identically_zero = magnitude <= _IDENTICALLY_ZERO * scale
    if identically_zero.any():
        bad = np.nonzero(identically_zero)[0]
        raise ArchitectureSingularityError(
            "joints", f"architecture singularity: joint vector(s) {bad[:10].tolist()} have a continuum "
            "of forward-kinematics solutions")


def _fallback(model, joints, real, scale, tol, index, result):
    """Solve the joint vectors ``index`` (k,) again from the eigenvalues of the companion matrices, into ``result``."""
    rows, phi, c, s = unit_circle_roots(_to_complex(real[index]), scale[index])
    # Near multiple roots Newton's method converges only linearly: more steps.
    accepted = _poses_from_angles(model, joints[index], rows, phi, c, s, tol, _FALLBACK_ITERATIONS)
    extra = _table(model, len(index), *accepted)
    for name in ("poses", "count", "det_a", "residual"):
        getattr(result, name)[index] = getattr(extra, name)
