"""A second forward-kinematics solver for the 3-PRR and the 3-RRR, written apart from the product's.

It shares nothing with ``kinematics`` but the geometry's fields: the elbows
come from the issue's formulas, and for each orientation of a dense sweep the
two leg-difference equations are solved for the position (linear in it),
which leaves one residual, the first leg's, as a function of phi alone.  Its
sign changes are bracketed on the sweep and bisected (vectorised over every
bracket at once); a bracket across a pole of the linear solve is rejected by
its residual.  The working mode of a solution comes from the issue's
definitions, not from the product's tags.
"""
from __future__ import annotations

import numpy as np

SWEEP = 4096
BISECTIONS = 60


def elbows(geometry, joints):
    """``C_i(q_i)``, shape (n, 3, 2): the 3-PRR's ``A_i + s_i u_i``, the 3-RRR's ``A_i + a_i (cos, sin)``."""
    joints = np.asarray(joints, float)
    base = np.asarray(geometry.base, float)
    if geometry.family == "3-PRR":
        angles = np.asarray(geometry.rail_angles, float)
        return base + joints[..., None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    radius = np.asarray(geometry.proximal, float)
    return base + radius[:, None] * np.stack([np.cos(joints), np.sin(joints)], axis=-1)


def working_modes(geometry, joints, poses):
    """The issue's working-mode signs of poses (n, 3) at joints (n, 3): int (n, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    p = np.asarray(geometry.platform, float)
    points = poses[:, None, :2] + np.stack([c[:, None] * p[:, 0] - s[:, None] * p[:, 1],
                                            s[:, None] * p[:, 0] + c[:, None] * p[:, 1]], axis=-1)
    knees = elbows(geometry, joints)
    if geometry.family == "3-PRR":
        angles = np.asarray(geometry.rail_angles, float)
        rails = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        return np.sign(np.einsum("ij,nij->ni", rails, knees - points)).astype(int)
    crank, link = knees - np.asarray(geometry.base, float), points - knees
    return np.sign(crank[..., 0] * link[..., 1] - crank[..., 1] * link[..., 0]).astype(int)


def _position(knees, platform, phi, lengths):
    """Position P solving the two leg-difference equations at each phi, and the first leg's residual.

    ``knees`` (n, 3, 2), ``phi`` (n, m), or (1, m) for one sweep shared by every row (its sines and
    cosines computed once).  Returns P (n, m, 2) and
    ``|P + R p_1 - C_1|^2 - b_1^2`` (n, m).
    """
    c, s = np.cos(phi), np.sin(phi)
    arms_x = c[..., None] * platform[:, 0] - s[..., None] * platform[:, 1]      # (n, m, 3)
    arms_y = s[..., None] * platform[:, 0] + c[..., None] * platform[:, 1]
    # |P + w_i|^2 = b_i^2 with w_i = R p_i - C_i: subtract leg 1 for i = 2, 3.
    wx = arms_x - knees[:, None, :, 0]
    wy = arms_y - knees[:, None, :, 1]
    mx, my = 2 * (wx[..., 1:] - wx[..., :1]), 2 * (wy[..., 1:] - wy[..., :1])
    sq = lengths**2
    rhs = (sq[1:] - sq[0]) - (wx[..., 1:] ** 2 + wy[..., 1:] ** 2) + (wx[..., :1] ** 2 + wy[..., :1] ** 2)
    det = mx[..., 0] * my[..., 1] - mx[..., 1] * my[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = (rhs[..., 0] * my[..., 1] - rhs[..., 1] * my[..., 0]) / det
        py = (mx[..., 0] * rhs[..., 1] - mx[..., 1] * rhs[..., 0]) / det
    residual = (px + wx[..., 0]) ** 2 + (py + wy[..., 0]) ** 2 - sq[0]
    return np.stack([px, py], axis=-1), residual


def _bisect(knees, platform, lengths, lo, hi, f_lo):
    """Roots of the residual in the brackets ``[lo, hi]`` (one sign change each), bisected together."""
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        _, f_mid = _position(knees, platform, mid[:, None], lengths)
        f_mid = f_mid[:, 0]
        left = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo = np.where(left, mid, lo), np.where(left, f_mid, f_lo)
        hi = np.where(left, hi, mid)
    return 0.5 * (lo + hi)


def _extremum(knees, platform, lengths, lo, hi, sign):
    """Where ``sign * residual`` is smallest on each ``[lo, hi]`` (ternary search), and its value there."""
    for _ in range(BISECTIONS):
        a, b = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        f_a = sign * _position(knees, platform, a[:, None], lengths)[1][:, 0]
        f_b = sign * _position(knees, platform, b[:, None], lengths)[1][:, 0]
        lower = f_a < f_b
        hi, lo = np.where(lower, b, hi), np.where(lower, lo, a)
    at = 0.5 * (lo + hi)
    return at, sign * _position(knees, platform, at[:, None], lengths)[1][:, 0]


def solve(geometry, joints, chunk=500):
    """Every real assembly mode of each joint vector, with the issue's working-mode tags.

    Two roots closer than the sweep's step leave no sign change between
    samples: every sampled local minimum of the residual's magnitude is
    searched for the residual's extremum, and where that crosses zero the
    two roots either side of it are bisected too.

    Returns
    -------
    solutions : list of arrays (k, 3)
        Poses of each joint vector, sorted by phi.
    modes : list of int arrays (k, 3)
    ambiguous : array of bool, shape (n,)
        A double root, or nearly: an extremum of the residual within
        rounding of zero, which no sweep certifies either way.
    """
    joints = np.asarray(joints, float)
    platform = np.asarray(geometry.platform, float)
    lengths = np.asarray(geometry.distal, float)
    solutions, modes, ambiguous = [], [], np.zeros(len(joints), bool)
    grid = -np.pi + 2 * np.pi * np.arange(SWEEP + 1) / SWEEP
    scale = float(lengths.max()) ** 2
    for start in range(0, len(joints), chunk):
        q = joints[start:start + chunk]
        knees = elbows(geometry, q)
        _, residual = _position(knees, platform, grid[None, :], lengths)
        value = np.where(np.isfinite(residual), residual, np.nan)
        row, k = np.nonzero(np.sign(value[:, :-1]) * np.sign(value[:, 1:]) < 0)
        lo, hi, f_lo = grid[k], grid[k + 1], value[row, k]
        # Sampled local minima of |residual| between samples of one sign: a pair of close roots, or none.
        magnitude = np.abs(value)
        dip_row, dip = np.nonzero((magnitude[:, 1:-1] <= magnitude[:, :-2]) & (magnitude[:, 1:-1] <= magnitude[:, 2:])
                                  & (np.sign(value[:, :-2]) == np.sign(value[:, 1:-1]))
                                  & (np.sign(value[:, 2:]) == np.sign(value[:, 1:-1])))
        sign = np.sign(value[dip_row, dip + 1])
        at, extreme = _extremum(knees[dip_row], platform, lengths, grid[dip], grid[dip + 2], sign)
        pair = extreme < 0
        ambiguous[start + dip_row[np.abs(extreme) <= 1e-9 * scale]] = True
        row = np.concatenate([row, dip_row[pair], dip_row[pair]])
        lo = np.concatenate([lo, grid[dip][pair], at[pair]])
        hi = np.concatenate([hi, at[pair], grid[dip + 2][pair]])
        f_lo = np.concatenate([f_lo, value[dip_row, dip][pair], -value[dip_row, dip][pair]])
        root = _bisect(knees[row], platform, lengths, lo, hi, f_lo)
        position, final = _position(knees[row], platform, root[:, None], lengths)
        good = np.abs(final[:, 0]) <= 1e-6 * scale
        row, root, position = row[good], root[good], position[good, 0]
        poses = np.column_stack([position, (root + np.pi) % (2 * np.pi) - np.pi])
        tags = working_modes(geometry, q[row], poses)
        for i in range(len(q)):
            mine = row == i
            order = np.argsort(poses[mine, 2])
            solutions.append(poses[mine][order])
            modes.append(tags[mine][order])
    return solutions, modes, ambiguous
