"""Inverse kinematics of the planar 3-RPR: unique, closed form."""
from __future__ import annotations

import numpy as np

from . import _kernels
from .errors import InputError
from .geometry import Geometry

__all__ = ["as_poses", "as_joints", "platform_points", "inverse_kinematics", "within_limits", "sample_poses"]


def _as_rows(values, name):
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, f"{name} must be numeric") from None
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(name, f"{name} must have shape (n, 3), got {np.shape(values)}")
    if not np.all(np.isfinite(array)):
        raise InputError(name, f"{name} must be finite")
    return array


def as_poses(poses):
    """Validate poses ``[x, y, phi]``; returns an array of shape (n, 3)."""
    return _as_rows(poses, "poses")


def as_joints(joints):
    """Validate joint vectors ``[rho1, rho2, rho3]``; returns shape (n, 3)."""
    joints = _as_rows(joints, "joints")
    if np.any(joints <= 0.0):
        raise InputError("joints", "joints must be positive leg lengths")
    return joints


def platform_points(geometry: Geometry, poses):
    """Platform points ``B_i`` in the base frame.

    Parameters
    ----------
    geometry : Geometry
    poses : array, shape (n, 3)

    Returns
    -------
    points : array, shape (n, 3, 2)
        ``points[k, i] = (x, y) + R(phi) p_i``.
    """
    poses = as_poses(poses)
    cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    px, py = geometry.platform[:, 0], geometry.platform[:, 1]
    bx = poses[:, 0, None] + cos[:, None] * px - sin[:, None] * py
    by = poses[:, 1, None] + sin[:, None] * px + cos[:, None] * py
    return np.stack([bx, by], axis=-1)


def inverse_kinematics(geometry: Geometry, poses):
    """Leg lengths of each pose.

    Parameters
    ----------
    geometry : Geometry
    poses : array, shape (n, 3)

    Returns
    -------
    joints : array, shape (n, 3)
        ``rho_i = |B_i - A_i|``.
    """
    # A compiled kernel: numpy's temporaries of (n, 3, 2) cost three times as much.  A writable
    # C-ordered copy whatever the input: one compiled signature.
    return _kernels.leg_lengths(*_kernels.geometry_arrays(geometry), np.array(as_poses(poses), order="C"))


def within_limits(geometry: Geometry, joints, tol=0.0):
    """Whether every leg length is within its limits.

    Parameters
    ----------
    geometry : Geometry
    joints : array, shape (n, 3)
    tol : float
        Slack allowed on each side of the limits.

    Returns
    -------
    inside : array of bool, shape (n,)
    """
    joints = np.asarray(joints, dtype=float).reshape(-1, 3)
    return np.all((joints >= geometry.rho_min - tol) & (joints <= geometry.rho_max + tol), axis=1)


def sample_poses(geometry: Geometry, count, rng):
    """Uniform random poses of the workspace, by rejection from its position box.

    Parameters
    ----------
    geometry : Geometry
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    poses : array, shape (count, 3)
        Poses whose legs are all within their limits, phi in [-pi, pi).
    """
    lower, upper = geometry.position_box()
    out = np.zeros((0, 3))
    while len(out) < count:
        batch = 4 * count
        poses = np.column_stack([rng.uniform(lower[0], upper[0], batch), rng.uniform(lower[1], upper[1], batch),
                                 rng.uniform(-np.pi, np.pi, batch)])
        out = np.vstack([out, poses[within_limits(geometry, inverse_kinematics(geometry, poses))]])
    return out[:count]
