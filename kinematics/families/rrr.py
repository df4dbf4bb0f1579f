"""The planar 3-RRR: three actuated cranks, each joined to the platform by a distal link.

Leg ``i``'s crank of length ``a_i`` turns about ``A_i``: its elbow is
``C_i = A_i + a_i (cos theta_i, sin theta_i)``, ``theta_i`` the actuated
joint (radians), and ``|B_i - C_i| = b_i``.  The working mode is
``w_i = sign(cross(C_i - A_i, B_i - C_i))``: the leg bent one way (+1, the
distal link turning counterclockwise from the crank) or the other; the
serial singularity is ``A_i, C_i, B_i`` aligned.  Without ``theta_min`` and
``theta_max`` the cranks turn freely: the joint space is a 3-torus, every
joint axis wraps with period ``2 pi`` over ``[-pi, pi)``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any
from collections.abc import Mapping

import numpy as np

from .. import _kernels
from ..errors import GeometryError
from ..geometry import finite_array, three_numbers
from ..inverse import platform_points
from .elbows import ElbowFamily, positive_lengths_field
from .fields import check_fields, checked_platform, numbers_text, platform_of, working_mode_of

__all__ = ["RRR"]

_FULL_TURN = (np.full(3, -np.pi), np.full(3, np.pi))


@dataclass(frozen=True, eq=False)
class RRR(ElbowFamily):
    """A validated planar 3-RRR geometry in one working mode.

    Parameters
    ----------
    base : array_like, shape (3, 2)
        The cranks' pivots ``A_i``.
    proximal : float or array_like, shape (3,)
        The cranks' lengths ``a_i``.
    distal : float or array_like, shape (3,)
        The distal links' lengths ``b_i``.
    platform : array_like, shape (3, 2)
        Platform points ``p_i`` in the platform frame.
    theta_min, theta_max : float or array_like, shape (3,), optional
        The cranks' limits (radians, ``theta_min < theta_max <= theta_min +
        2 pi``); both or neither: without them the cranks turn freely.
    working_mode : array_like of three +-1
        ``w_i``, by default ``(1, 1, 1)``.

    Raises
    ------
    GeometryError
        On non-finite numbers, a degenerate platform, a non-positive link,
        one limit without the other, limits that are not an interval of at
        most a turn, or a working mode other than three +-1; its ``field``
        names the field at fault.
    """

    family = "3-RRR"
    kind = _kernels.REVOLUTE
    joint_symbol = "theta"
    joint_noun = "crank angle"
    joint_glyph = "θ"
    joint_is_angle = True
    mode_sense = -1
    lower_name, upper_name = "theta_min", "theta_max"

    base: np.ndarray
    proximal: np.ndarray
    distal: np.ndarray
    platform: np.ndarray
    theta_min: np.ndarray | None = None
    theta_max: np.ndarray | None = None
    working_mode: tuple = (1, 1, 1)

    def __post_init__(self):
        fields = {
            "base": finite_array(self.base, (3, 2), "base", GeometryError),
            "proximal": positive_lengths_field(self.proximal, "proximal"),
            "distal": positive_lengths_field(self.distal, "distal"),
            "platform": checked_platform(self.platform),
        }
        if (self.theta_min is None) != (self.theta_max is None):
            missing = "theta_max" if self.theta_max is None else "theta_min"
            raise GeometryError(missing, "give both theta_min and theta_max, or neither (full turns)")
        if self.theta_min is not None:
            fields["theta_min"] = three_numbers(self.theta_min, "theta_min")
            fields["theta_max"] = three_numbers(self.theta_max, "theta_max")
            if np.any(fields["theta_min"] >= fields["theta_max"]):
                raise GeometryError("theta_min", "theta_min must be smaller than theta_max")
            if np.any(fields["theta_max"] - fields["theta_min"] > 2 * np.pi):
                raise GeometryError("theta_max", "theta_max - theta_min must be at most a turn (2 pi)")
        for name, array in fields.items():
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        object.__setattr__(self, "working_mode", working_mode_of(self.working_mode))

    @classmethod
    def _from_fields(cls, data: Mapping[str, Any]) -> RRR:
        """``{"family": "3-RRR", "base", "proximal", "distal", "platform" | "platform_sides", "theta_min"?,
        "theta_max"?, "working_mode"?}``."""
        check_fields(data, cls.family, {"proximal", "distal", "theta_min", "theta_max", "working_mode"})
        for name in ("proximal", "distal"):
            if data.get(name) is None:
                raise GeometryError(name, f"{name} is required")
        return cls(data["base"], data["proximal"], data["distal"], platform_of(data), data.get("theta_min"),
                   data.get("theta_max"), working_mode_of(data.get("working_mode")))

    def to_dict(self) -> dict[str, Any]:
        out = {"family": self.family, "base": self.base.tolist(), "proximal": self.proximal.tolist(),
               "distal": self.distal.tolist(), "platform": self.platform.tolist()}
        if self.theta_min is not None and self.theta_max is not None:  # both or neither (__post_init__)
            out.update(theta_min=self.theta_min.tolist(), theta_max=self.theta_max.tolist())
        out["working_mode"] = list(self.working_mode)
        return out

    def with_working_mode(self, working_mode) -> RRR:
        return replace(self, working_mode=working_mode_of(working_mode))

    def describe(self):
        pivots = ", ".join(f"A{i + 1}({x:g}, {y:g})" for i, (x, y) in enumerate(self.base.tolist()))
        limits = ("full turns" if self.theta_min is None else
                  f"θ in [{numbers_text(self.theta_min)}, {numbers_text(self.theta_max)}]")
        return (f"3-RRR, pivots {pivots}, cranks {numbers_text(self.proximal)}, distal {numbers_text(self.distal)}, "
                f"{limits}, working mode {list(self.working_mode)}")

    @property
    def _axis(self):
        return np.column_stack([self.proximal, np.zeros(3)])

    def joint_box(self) -> tuple[np.ndarray, np.ndarray]:
        return _FULL_TURN if self.theta_min is None or self.theta_max is None else (self.theta_min, self.theta_max)

    def reach_margins(self, poses):
        """``1 - cos^2 gamma``, ``sin^2`` of the angle at ``A_i`` between the crank and ``A_i B_i``.

        -1 where ``B_i = A_i``.
        """
        legs = platform_points(self, poses) - self.base
        r2 = legs[..., 0] ** 2 + legs[..., 1] ** 2
        # A crank of a few 1e-300 (valid, if absurd) overflows the ratio: the margin is then -inf, out of reach.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            cos_gamma = (self.proximal**2 + r2 - self.distal**2) / (2 * self.proximal * np.sqrt(r2))
            return np.where(r2 > 0, 1.0 - cos_gamma**2, -1.0)

    @property
    def joint_periodic(self):
        return (self.theta_min is None,) * 3

    @property
    def joint_periods(self):
        return np.full(3, 2 * np.pi)

    def position_reach(self):
        reach = self.proximal[:, None]
        return self.base - reach, self.base + reach
