"""Geometries beside the seed that nobody tuned the analysis for, one name each.

The ``*_SPEC`` dicts are the request bodies' form (``Geometry.from_dict``).
"""
from kinematics import Geometry

SECOND_SPEC = {"base": [[0.0, 0.0], [20.0, 0.0], [8.0, 16.0]], "platform_sides": [10.0, 9.0, 12.0],
               "rho_min": 8.0, "rho_max": 30.0}
SECOND = Geometry.from_dict(SECOND_SPEC)
"""Issue 11's second geometry."""

THIRD = Geometry.from_dict({"base": [[0.0, 0.0], [12.0, 0.0], [3.0, 9.0]], "platform_sides": [5.0, 8.0, 7.0],
                            "rho_min": 4.0, "rho_max": 18.0})
"""The correctness targets' third geometry, unlike both: a small platform on a small base, short legs."""

WIDE_BASE = Geometry.from_dict({"base": [[0, 0], [24, 2], [6, 20]], "platform_sides": [7, 11, 9.5],
                                "rho_min": [6, 7, 6.5], "rho_max": [27, 29, 26]})
"""A wide base, a slim platform, per-leg limits (the trackers' agreement)."""

THREE_ASPECTS = Geometry.from_dict({"base": [[0, 0], [14, -3], [4, 12]], "platform_sides": [7, 10, 8],
                                    "rho_min": 6, "rho_max": 22})
"""Three aspects at depth 6, two of them with det A > 0 (the aspect check)."""

OBTUSE_BASE = Geometry.from_dict({"base": [[0, 0], [25, 3], [-4, 12]], "platform": [[0, 0], [14, 1], [3, 4]],
                                  "rho_min": [6, 7, 5], "rho_max": [28, 31, 26]})
"""An obtuse base, a long thin platform, per-leg limits (the compiled kernels against numpy)."""

OFFSET_BASE_SPEC = {"base": [[3, -2], [25, 1], [9, 19]], "platform": [[1, 1], [12, 0], [5, 8]],
                    "rho_min": 6, "rho_max": 28}
OFFSET_BASE = Geometry.from_dict(OFFSET_BASE_SPEC)
"""A base off the origin, a platform given by its points."""
