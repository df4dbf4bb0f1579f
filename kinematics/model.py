"""The manipulator model: what every family of planar fully-parallel manipulator answers.

A family (the 3-RPR, the 3-PRR, the 3-RRR: :mod:`kinematics.families`)
implements :class:`Manipulator`; everything above :mod:`kinematics` (the
octree analysis, the service) talks to this interface and never to a
family's fields.  Poses are arrays of shape (n, 3) ``[x, y, phi]`` and joint
vectors arrays of shape (n, 3) ``q = [q1, q2, q3]`` (leg lengths, slider
positions or crank angles), in the same positions for every family.

Leg ``i`` joins a base point ``A_i`` to the platform point
``B_i = (x, y) + R(phi) p_i`` through an elbow ``C_i(q_i)``; for the 3-RPR
the elbow is the base point itself and the leg length is the joint.  A
manipulator object is one geometry *in one working mode*: its inverse
kinematics, its workspace and its cell bounds are those of that mode; its
forward kinematics returns the assembly modes of that mode, or every mode's
tagged with its working mode.
"""
from __future__ import annotations

import functools
import hashlib
import json
from abc import ABC, abstractmethod
from typing import Any, ClassVar
from collections.abc import Mapping

import numpy as np

from .errors import GeometryError

__all__ = ["Manipulator", "CELL_OUTSIDE", "CELL_INSIDE", "CELL_STRADDLE", "DEFAULT_FAMILY",
           "platform_point_variation"]

CELL_OUTSIDE, CELL_INSIDE, CELL_STRADDLE = 0, 1, 2
"""Status of a workspace cell (:meth:`Manipulator.cell_status`)."""

DEFAULT_FAMILY = "3-RPR"
"""The family of a geometry object without a ``family`` field."""


def platform_point_variation(geometry: Manipulator, half_sizes) -> np.ndarray:
    """How far each platform point ``B_i`` moves over workspace cells, at most: shape (m, 3).

    Over a cell of half-sizes ``(h_x, h_y, h_phi)`` the point moves by at
    most ``sqrt(h_x^2 + h_y^2) + |p_i| h_phi`` from its place at the centre;
    a 3-RPR's leg length, a 1-Lipschitz function of ``B_i``, moves by no more.

    Parameters
    ----------
    geometry : Manipulator
    half_sizes : array, shape (m, 3)
    """
    half_sizes = np.asarray(half_sizes, dtype=float)
    planar = np.hypot(half_sizes[:, 0], half_sizes[:, 1])
    return planar[:, None] + np.linalg.norm(geometry.platform, axis=1)[None, :] * half_sizes[:, 2:3]


class Manipulator(ABC):
    """A planar fully-parallel manipulator of one family, in one working mode.

    Class attributes
    ----------------
    family : str
        ``"3-RPR"``, ``"3-PRR"`` or ``"3-RRR"``.
    joint_symbol : str
        The joint variable's name in messages and figures (``"rho"``, ``"s"``, ``"theta"``).
    joint_noun : str
        What a joint value is, in words (``"length"``, ``"slider position"``, ``"crank angle"``).
    joint_glyph : str
        The joint variable's symbol in figures (``"ρ"``, ``"s"``, ``"θ"``).
    joint_is_angle : bool
        Whether joint values are angles (radians) rather than lengths.
    mode_sense : int
        +1 or -1: a leg's working mode is ``mode_sense * sign(B_ii)``.
    lower_name, upper_name : str
        The geometry fields of the joint limits (``"rho_min"``, ``"rho_max"``...).

    Attributes every family has
    ---------------------------
    base : array, shape (3, 2)
        ``A_i`` in the base frame.
    platform : array, shape (3, 2)
        ``p_i`` in the platform frame (``B1`` at the origin, ``B2`` on +x).
    working_mode : tuple of int
        ``(w_1, w_2, w_3)``, each +1 or -1 (the 3-RPR has the one mode ``(1, 1, 1)``).
    """

    family: ClassVar[str]
    joint_symbol: ClassVar[str]
    joint_noun: ClassVar[str]
    joint_glyph: ClassVar[str]
    joint_is_angle: ClassVar[bool]
    mode_sense: ClassVar[int]
    lower_name: ClassVar[str]
    upper_name: ClassVar[str]
    base: np.ndarray
    platform: np.ndarray
    working_mode: tuple[int, int, int]

    # -- construction and identity -----------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Manipulator:
        """Build from the API's Geometry object; on :class:`Manipulator` the ``family`` field picks the class.

        Raises
        ------
        GeometryError
            Naming the field at fault.
        """
        if cls is not Manipulator:
            return cls._from_fields(data)
        if not isinstance(data, Mapping):
            raise GeometryError(None, "geometry must be an object")
        from .families import FAMILIES  # the families import this module
        family = data.get("family", DEFAULT_FAMILY)
        if family not in FAMILIES:
            raise GeometryError("family", f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
        return FAMILIES[family]._from_fields(data)

    @classmethod
    @abstractmethod
    def _from_fields(cls, data: Mapping[str, Any]) -> Manipulator:
        """This family's geometry from its JSON fields (``family`` absent or this family's)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """The API's Geometry object, in a canonical form (:meth:`fingerprint` hashes it)."""

    def fingerprint(self) -> str:
        """A content hash of the geometry (its working mode included), stable across processes."""
        canonical = json.dumps(
            {k: v if isinstance(v, str) else np.round(np.asarray(v, dtype=float), 12).tolist()
             for k, v in self.to_dict().items()}, sort_keys=True)
        return hashlib.sha256(canonical.encode()).hexdigest()

    def __eq__(self, other):
        if not isinstance(other, Manipulator):
            return NotImplemented
        return self.fingerprint() == other.fingerprint()

    def __hash__(self):
        return hash(self.fingerprint())

    @abstractmethod
    def describe(self) -> str:
        """One line for figure titles: the family, its base and its limits (``"3-RPR, base A1(0, 0), ..."``)."""

    @abstractmethod
    def with_working_mode(self, working_mode) -> Manipulator:
        """The same geometry in another working mode (array_like of three +-1)."""

    # -- the spaces ----------------------------------------------------------

    @property
    def working_modes(self) -> np.ndarray:
        """Every working mode of the family, int8 shape (k, 3): k = 8, or 1 for the 3-RPR."""
        return np.array([[1, 1, 1]], dtype=np.int8)

    @property
    def joint_names(self) -> tuple[str, str, str]:
        """``("rho1", "rho2", "rho3")`` and the like."""
        symbol = self.joint_symbol
        return f"{symbol}1", f"{symbol}2", f"{symbol}3"

    @abstractmethod
    def joint_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box of joint limits, ``lower, upper`` of shape (3,); a periodic axis spans one period."""

    @property
    def joint_periodic(self) -> tuple[bool, bool, bool]:
        """Which joint axes wrap (a crank turning freely)."""
        return (False, False, False)

    @property
    def joint_periods(self) -> np.ndarray:
        """The period of each joint axis, shape (3,): 2 pi for an angle (a crank, turning freely or within
        limits), inf for a length.  :meth:`cell_joint_bounds` gives an angle's interval modulo its period."""
        return np.full(3, np.inf)

    @abstractmethod
    def workspace_box(self) -> tuple[np.ndarray, np.ndarray]:
        """A box of ``(x, y, phi)`` holding the whole workspace, phi spanning ``[-pi, pi)``.

        Raises
        ------
        GeometryError
            When the limits leave no reachable position.
        """

    @functools.cached_property
    def characteristic_length(self) -> float:
        """Mean distance of the platform points from their centroid (weighs orientation against position).

        Kept with the immutable geometry: every det A normalisation reads it.
        """
        centroid = self.platform.mean(axis=0)
        return float(np.linalg.norm(self.platform - centroid, axis=1).mean())

    # -- kinematics ------------------------------------------------------------

    @abstractmethod
    def leg_scale(self, joints) -> float:
        """The largest leg length (at least 1) at joint vectors (..., 3): the scale of leg-length residuals."""

    @abstractmethod
    def leg_residuals(self, poses, joints) -> np.ndarray:
        """Largest leg-length error of each pose (n, 3) at its joint vector (n, 3), shape (n,)."""

    @abstractmethod
    def check_joints(self, joints, name: str) -> None:
        """Raise an InputError named ``name`` unless the finite (n, 3) ``joints`` are joint values of this family."""

    @abstractmethod
    def inverse_kinematics(self, poses, working_mode=None) -> np.ndarray:
        """Joint vectors of poses (n, 3) in a working mode (default the geometry's), shape (n, 3).

        NaN rows where the mode's inverse kinematics has no solution (a
        platform point beyond its leg's reach); limits are not enforced.
        """

    @abstractmethod
    def elbows(self, poses, working_mode=None) -> np.ndarray:
        """The elbows ``C_i`` of poses (n, 3) in a working mode, shape (n, 3, 2), or (3, 2) when they never move.

        NaN where the inverse kinematics has no solution.
        """

    @abstractmethod
    def joint_elbows(self, joints) -> np.ndarray:
        """The elbows ``C_i(q_i)`` of joint vectors (n, 3), shape (n, 3, 2), or (3, 2) when they never move."""

    @abstractmethod
    def pose_working_modes(self, poses, joints) -> np.ndarray:
        """The working mode of each pose reached at its joint vector, int8 shape (n, 3); 0 at a serial singularity."""

    def joint_difference(self, start, end) -> np.ndarray:
        """``end - start`` of joint vectors (..., 3), the short way round on a wrapping axis (within half a period)."""
        delta = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
        periodic = np.array(self.joint_periodic)
        if periodic.any():
            lower, upper = self.joint_box()
            period = (upper - lower)[periodic]
            delta[..., periodic] = (delta[..., periodic] + 0.5 * period) % period - 0.5 * period
        return delta

    def within_limits(self, joints, tol=0.0) -> np.ndarray:
        """Whether each joint vector (n, 3) is within the limits (``tol`` of slack), bool (n,); NaN is not."""
        joints = np.asarray(joints, dtype=float).reshape(-1, 3)
        lower, upper, periodic, wraps = self._limit_arrays
        inside = (joints >= lower - tol) & (joints <= upper + tol)
        if wraps:
            inside[:, periodic] = np.isfinite(joints[:, periodic])
        return np.all(inside, axis=1)

    @functools.cached_property
    def _limit_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """The joint box, the wrapping axes and whether any wraps, read once (read-only arrays).

        The planner asks :meth:`within_limits` of a few points some hundred
        times a plan: the box and the axes are the immutable geometry's.
        """
        lower, upper = (np.array(bound, dtype=float) for bound in self.joint_box())
        periodic = np.array(self.joint_periodic, dtype=bool)
        for array in (lower, upper, periodic):
            array.flags.writeable = False
        return lower, upper, periodic, bool(periodic.any())

    @abstractmethod
    def forward_kinematics(self, joints, tol=None, every_working_mode=False):
        """Assembly modes of joint vectors (n, 3): :class:`kinematics.ForwardSolutions`.

        The modes in the geometry's working mode, or with ``every_working_mode``
        every real one; each is tagged with its working mode.
        """

    @abstractmethod
    def solution_counts(self, joints, tol=None) -> np.ndarray:
        """``forward_kinematics(joints).count``, int (n,), faster where the family can."""

    def box_solution_counts(self, lower, upper) -> np.ndarray | None:
        """Certified FK counts over joint boxes ``lower, upper`` (m, 3): int (m,), or None when the family has none.

        A box's count is the number of assembly modes of every joint vector
        in it, certified (interval arithmetic, never a sample): a box with a
        count holds no joint vector of a singular pose.  -1 where the count
        is not certified.  A family without the test answers None, and the
        joint space marks the image of the singular workspace cells instead.
        """
        return None

    def serial_jacobian(self, poses) -> np.ndarray:
        """The diagonal of B in ``A t + B q_dot = 0`` at poses (n, 3) in the geometry's working mode, (n, 3)."""
        return self.serial_terms(poses, self.inverse_kinematics(poses))

    @abstractmethod
    def serial_terms(self, poses, joints) -> np.ndarray:
        """The diagonal of B at poses (n, 3) reached at joint vectors (n, 3), whatever their working mode: (n, 3).

        Zero at a serial singularity; ``mode_sense * sign`` of it is the
        leg's working mode.
        """

    @abstractmethod
    def reach_margins(self, poses) -> np.ndarray:
        """How far within reach each leg's platform point is, (n, 3): positive where the leg's inverse kinematics
        has its solutions, zero where they merge (a serial singularity), negative out of reach."""

    @abstractmethod
    def newton_polish(self, poses, joints, iterations) -> tuple[np.ndarray, np.ndarray]:
        """Newton's method on the leg equations: polished poses (k, 3), phi wrapped, and the residuals (k,)."""

    @abstractmethod
    def track(self, starts, paths, tol, signs, check_sign, max_jump, iterations):
        """FK continuation of poses (k, 3) along joint paths (k, s, 3).

        Returns poses (k, s, 3), ``lost_at`` (k,) and ``lost_by`` (k,).

        A track is lost where Newton's method misses its tolerance or the pose
        jumps more than ``max_jump`` (``lost_by`` 1), where ``det A`` leaves
        ``signs`` (k,) when ``check_sign`` (2), or where the pose leaves the
        working mode it started in (3).
        """

    @abstractmethod
    def joint_slice(self, leg, value, resolution):
        """:func:`kinematics.joint_slice` of this geometry (arguments validated)."""

    # -- workspace cells: rigorous statuses and signs --------------------------

    @abstractmethod
    def cell_status(self, centres, half_sizes) -> np.ndarray:
        """Where cells (m, 3) lie against the workspace of the working mode, int8 (m,).

        ``CELL_INSIDE``: every pose of the cell has its inverse kinematics in
        the working mode, within the limits; ``CELL_OUTSIDE``: none has;
        ``CELL_STRADDLE``: otherwise (or undecided).  Rigorous: interval
        bounds over the cell, never a sample.
        """

    @abstractmethod
    def cell_joint_bounds(self, centres, half_sizes) -> tuple[np.ndarray, np.ndarray]:
        """Rigorous bounds of the joint vectors over cells (m, 3): ``lower, upper`` (m, 3).

        Valid where the cell is not outside the working mode's inverse
        kinematics; an angle's bounds hold its values modulo its period
        (:attr:`joint_periods`), and may leave the joint box on either side.
        """

    def singular_image_bounds(self, centres, half_sizes) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the joint vectors of the singular poses (parallel or serial) of cells (m, 3), as
        :meth:`cell_joint_bounds`: ``lower, upper`` (m, 3).

        What the joint space marks for a singular cell.  By default the whole
        cell's bounds; a family may give tighter ones where it knows which
        singular poses a cell may hold.
        """
        return self.cell_joint_bounds(centres, half_sizes)

    @abstractmethod
    def corner_joints(self, centres, half_sizes, corner_signs) -> np.ndarray:
        """Joint vectors at the centre and the corners ``centre + corner_signs[j] * half`` of cells, (m, 9, 3)."""

    @abstractmethod
    def det_values(self, poses) -> tuple[np.ndarray, np.ndarray]:
        """``det A`` and ``normalized_det_a`` at C-ordered poses (n, 3), float (n,) each, by a compiled kernel:
        the floats of :mod:`kinematics.jacobian`'s numpy formulation (NaN and 0 without inverse kinematics)."""

    @abstractmethod
    def det_signs(self, poses) -> np.ndarray:
        """Sign of ``det A`` at poses (n, 3), int8 (n,); 0 where zero or without inverse kinematics."""

    @abstractmethod
    def cell_det_signs(self, centres, half_sizes, corner_signs) -> np.ndarray:
        """The common sign of ``det A`` at the centre and the corners of cells, else 0, int8 (m,).

        0 too where a cell may hold a serial singularity inside the limits
        (the 3-PRR's and 3-RRR's reach boundaries): the singular leaves
        whose image the joint space marks are the parallel and the serial ones.
        """

    @abstractmethod
    def straddling_children(self, centres, half_sizes, lattice, child_corners, corner_signs) -> np.ndarray:
        """Which of the eight children of each cell (m, 3) may hold a change of sign of det A (or a serial
        singularity), bool (m, 8).

        ``lattice`` (27, 3) holds the 3x3x3 offsets of a cell in units of its
        half-size and ``child_corners`` (8, 8) each child's corners in it.
        """
