"""What the 3-PRR and the 3-RRR share: an elbow ``C_i(q_i)`` on the base side of each leg, a distal link to ``B_i``.

Leg ``i``'s actuated joint moves its elbow ``C_i`` (along a rail, or on a
crank's circle); a passive distal link of length ``b_i`` joins it to the
platform point ``B_i``: ``|B_i - C_i| = b_i``.  Given the joints, the elbows
are fixed and the platform solves a 3-RPR's forward kinematics with base
points ``C_i`` and leg lengths ``b_i`` (:func:`kinematics._elbow_kernels.moving_base_solutions`).
Each leg's inverse kinematics has two solutions, one per sign ``w_i`` of its
working mode; the 8 working modes are the sign triples.  Row i of A is the
3-RPR's with ``C_i`` for ``A_i``; B is diagonal, ``B_ii = -T_i . (B_i - C_i)``
with ``T_i = dC_i/dq_i`` (zero at a serial singularity).
"""
from __future__ import annotations

import functools
import itertools
from abc import abstractmethod

import numpy as np

from .. import _elbow_kernels, _kernels, forward, joint_slice
from ..errors import ArchitectureSingularityError, GeometryError
from ..forward import MAX_SOLUTIONS, ForwardSolutions
from ..geometry import three_numbers
from ..inverse import platform_points
from ..model import Manipulator
from .fields import working_mode_of

__all__ = ["ElbowFamily", "positive_lengths_field"]


def positive_lengths_field(value, name):
    """A geometry field of link lengths, a number or three, each positive; GeometryError named ``name``."""
    lengths = three_numbers(value, name)
    if np.any(lengths <= 0.0):
        raise GeometryError(name, f"{name} must be positive")
    return lengths


class ElbowFamily(Manipulator):
    """A family whose legs each have an actuated elbow and a distal link (the 3-PRR, the 3-RRR).

    A subclass sets ``kind`` (``_kernels.PRISMATIC``: ``w_i = sign(T_i . (C_i - B_i))``,
    or ``REVOLUTE``: ``w_i = sign(T_i . (B_i - C_i))``) and provides
    ``distal`` (3,), ``_axis`` (3, 2) (the rails' directions, or the cranks'
    lengths in column 0), ``joint_box``, ``joint_periodic``,
    ``position_reach`` and the JSON methods.
    """

    kind: int
    distal: np.ndarray

    # -- the kernels' view ------------------------------------------------------

    def _elbows(self, working_mode=None):
        """The kernels' ``elbows`` tuple in a working mode (default the geometry's)."""
        mode = self.working_mode if working_mode is None else working_mode_of(working_mode)
        return self._kernel_elbows if mode == self.working_mode else self._elbows_in(mode)

    @functools.cached_property
    def _kernel_elbows(self):
        return self._elbows_in(self.working_mode)

    def _elbows_in(self, mode):
        return (np.int64(self.kind), np.ascontiguousarray(self._axis, dtype=float),
                np.ascontiguousarray(self.distal, dtype=float),
                np.ascontiguousarray(self.joint_box()[0], dtype=float), np.array(mode, dtype=np.int64))

    @functools.cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(base, platform)`` as the kernels take them: writable C-ordered copies."""
        return np.array(self.base, dtype=float), np.array(self.platform, dtype=float)

    # -- the interface -------------------------------------------------------------

    @property
    def working_modes(self):
        return np.array(list(itertools.product((1, -1), repeat=3)), dtype=np.int8)

    def workspace_box(self):
        """Every platform origin lies within ``reach_i + |p_i|`` of a point of leg i's elbow box.

        The elbow boxes are :meth:`position_reach`'s.
        """
        lower, upper = self.position_reach()
        radii = np.linalg.norm(self.platform, axis=1)
        low = (lower - (self.distal + radii)[:, None]).max(axis=0)
        high = (upper + (self.distal + radii)[:, None]).min(axis=0)
        if np.any(low >= high):
            raise GeometryError(self.upper_name, "the joint limits and links leave no reachable position")
        return np.array([low[0], low[1], -np.pi]), np.array([high[0], high[1], np.pi])

    @abstractmethod
    def position_reach(self) -> tuple[np.ndarray, np.ndarray]:
        """A box holding every elbow ``C_i`` each leg can reach: ``lower, upper`` of shape (3, 2)."""

    def check_joints(self, joints, name):
        # Slider positions and crank angles take any finite value (an angle in any turn).
        return None

    def leg_scale(self, joints):
        return max(float(self.distal.max()), 1.0)

    def leg_residuals(self, poses, joints):
        points = platform_points(self, poses)
        legs = points - self.joint_elbows(joints)
        return np.abs(np.hypot(legs[..., 0], legs[..., 1]) - self.distal).max(axis=1)

    def inverse_kinematics(self, poses, working_mode=None):
        elbows = self._elbows(working_mode)
        return _elbow_kernels.elbow_inverse(elbows, *self._arrays, np.ascontiguousarray(poses, dtype=float), elbows[4])

    def elbows(self, poses, working_mode=None):
        return self.joint_elbows(self.inverse_kinematics(poses, working_mode))

    def joint_elbows(self, joints):
        return self._elbows_and_tangents(joints)[0]

    def _elbows_and_tangents(self, joints):
        return _elbow_kernels.elbow_joint_elbows(self._kernel_elbows, self._arrays[0],
                                                 np.ascontiguousarray(np.reshape(joints, (-1, 3)), dtype=float))

    def pose_working_modes(self, poses, joints):
        poses = np.ascontiguousarray(np.reshape(poses, (-1, 1, 3)), dtype=float)
        single = np.zeros((len(poses), 1))
        return _elbow_kernels.tagged_solutions(self._kernel_elbows, *self._arrays,
                                               np.ascontiguousarray(joints, dtype=float), poses,
                                               np.ones(len(poses), dtype=np.int64), single, single, True)[4][:, 0]

    def forward_kinematics(self, joints, tol=None, every_working_mode=False):
        joints = np.ascontiguousarray(joints, dtype=float)
        if tol is None:
            tol = 1e-9 * self.leg_scale(joints)
        elbows = self._kernel_elbows
        real, scale, congruent = _elbow_kernels.elbow_coefficients(elbows, *self._arrays, joints)
        forward.check_coefficients(real, scale)
        if congruent.any() and np.ptp(self.distal) <= tol:
            raise ArchitectureSingularityError(
                "joints", "architecture singularity: at joint vector(s) "
                f"{np.nonzero(congruent)[0][:10].tolist()} the elbows form a triangle congruent to the platform "
                "and the distal links are equal: the platform can translate on a circle (a continuum of solutions)")
        poses, count, det_a, residual = _elbow_kernels.moving_base_solutions(
            elbows, *self._arrays, joints, real, forward.BERNSTEIN_MARGIN * scale, float(tol), forward.KERNEL_TABLES,
            self.characteristic_length, MAX_SOLUTIONS)
        return ForwardSolutions(*_elbow_kernels.tagged_solutions(elbows, *self._arrays, joints, poses, count, det_a,
                                                                 residual, every_working_mode))

    def solution_counts(self, joints, tol=None):
        return self.forward_kinematics(joints, tol).count

    def serial_terms(self, poses, joints):
        points, tangents = self._elbows_and_tangents(joints)
        legs = platform_points(self, poses) - points
        return -np.einsum("nij,nij->ni", tangents, legs)

    def newton_polish(self, poses, joints, iterations):
        return _elbow_kernels.elbow_polish(self._kernel_elbows, *self._arrays, self.characteristic_length,
                                           np.ascontiguousarray(poses, dtype=float),
                                           np.ascontiguousarray(joints, dtype=float), np.int64(iterations))

    def track(self, starts, paths, tol, signs, check_sign, max_jump, iterations):
        return _kernels.track_paths(*self._arrays, self.characteristic_length, starts, paths, tol, signs, check_sign,
                                    max_jump, iterations, elbows=self._kernel_elbows)

    def joint_slice(self, leg, value, resolution):
        return joint_slice.traced_slice(self, leg, value, resolution)

    def _cell_bounds(self, centres, half_sizes, with_bounds=True):
        return _elbow_kernels.elbow_cell_bounds(self._kernel_elbows, *self._arrays,
                                                np.ascontiguousarray(self.joint_box()[1], dtype=float),
                                                np.array(self.joint_periodic),
                                                np.ascontiguousarray(centres, dtype=float),
                                                np.ascontiguousarray(half_sizes, dtype=float), with_bounds)

    def cell_status(self, centres, half_sizes):
        return self._cell_bounds(centres, half_sizes, with_bounds=False)[0]

    def cell_joint_bounds(self, centres, half_sizes):
        return self._cell_bounds(centres, half_sizes)[1:3]

    def singular_image_bounds(self, centres, half_sizes):
        """A cell that holds one leg's serial singularity and, by interval arithmetic, no zero of det A marks
        the image of that leg's reach boundary only: a joint moves as the square root of the distance to its
        reach boundary, so the whole cell's image is far wider."""
        return _elbow_kernels.elbow_singular_bounds(self._kernel_elbows, *self._arrays,
                                                    np.ascontiguousarray(centres, dtype=float),
                                                    np.ascontiguousarray(half_sizes, dtype=float))

    def corner_joints(self, centres, half_sizes, corner_signs):
        return _elbow_kernels.elbow_corner_joints(self._kernel_elbows, *self._arrays,
                                                  np.ascontiguousarray(centres, dtype=float),
                                                  np.ascontiguousarray(half_sizes, dtype=float), corner_signs)

    def det_values(self, poses):
        return _kernels.det_values(*self._arrays, self.characteristic_length, poses, elbows=self._kernel_elbows)

    def det_signs(self, poses):
        return _kernels.det_signs(*self._arrays, np.ascontiguousarray(poses, dtype=float), elbows=self._kernel_elbows)

    def cell_det_signs(self, centres, half_sizes, corner_signs):
        """The common sign of det A at the centre and the corners, and 0 where the cell may hold a serial
        singularity (a leg's reach boundary): its two sides are not one sign region of one working mode."""
        signs = _kernels.cell_det_signs(*self._arrays, np.ascontiguousarray(centres, dtype=float),
                                        np.ascontiguousarray(half_sizes, dtype=float), corner_signs,
                                        elbows=self._kernel_elbows)
        return np.where(self._cell_serial(centres, half_sizes), np.int8(0), signs)

    def straddling_children(self, centres, half_sizes, lattice, child_corners, corner_signs):
        """The children that may hold a change of sign of det A or a serial singularity."""
        centres = np.ascontiguousarray(centres, dtype=float)
        half_sizes = np.ascontiguousarray(half_sizes, dtype=float)
        # Where det A is proved nonzero over a cell, only the serial test is left to run on its children.
        definite = _elbow_kernels.elbow_det_definite(self._kernel_elbows, *self._arrays, centres, half_sizes)
        return _kernels.straddling_children(*self._arrays, centres, half_sizes, lattice, child_corners,
                                            corner_signs, elbows=self._kernel_elbows, definite=definite)

    def _cell_serial(self, centres, half_sizes):
        return _elbow_kernels.elbow_cell_serial(self._kernel_elbows, *self._arrays,
                                                np.ascontiguousarray(centres, dtype=float),
                                                np.ascontiguousarray(half_sizes, dtype=float))
