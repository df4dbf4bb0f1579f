"""The planning metric ``sqrt(dx^2 + dy^2 + (L dphi)^2)`` and the phi seam.

``L`` is ``geometry.characteristic_length``; phi is periodic with the
octree's phi extent as its period.
"""
from __future__ import annotations

import numpy as np

__all__ = ["wrap", "metric", "pose_distance", "near", "unwrap"]


def wrap(values, period):
    """Values moved by whole periods into ``[-period / 2, period / 2)``, any shape."""
    return (values + period / 2) % period - period / 2


def metric(a, b, length, period):
    """``sqrt(dx^2 + dy^2 + (L dphi)^2)`` between rows of a and b, dphi wrapped.

    Parameters
    ----------
    a, b : array-like, shape (..., 3)
    length : float
        The characteristic length L.
    period : float
        The period of phi.

    Returns
    -------
    array, shape (...)
    """
    d = np.asarray(b, float) - np.asarray(a, float)
    dphi = wrap(d[..., 2], period)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (length * dphi) ** 2)


def pose_distance(geometry, a, b):
    """Distance of poses in the planning metric (phi wrapped), over the last axis (shape (..., 3) -> (...))."""
    return metric(a, b, geometry.characteristic_length, 2 * np.pi)


def near(point, reference, period):
    """Point (shape (3,)) with phi moved by whole periods next to reference's phi."""
    out = np.array(point, float)
    out[2] = reference[2] + wrap(out[2] - reference[2], period)
    return out


def unwrap(points, period):
    """Points (shape (m, 3)) with phi made continuous along the sequence, the first kept."""
    points = np.array(points, dtype=float)
    if len(points) > 1:
        steps = wrap(np.diff(points[:, 2]), period)
        points[1:, 2] = points[0, 2] + np.cumsum(steps)
    return points
