"""Geometries beside the seed that nobody tuned the analysis for."""
from kinematics import Geometry

# Issue 11's second geometry.
SECOND = Geometry.from_dict({"base": [[0.0, 0.0], [20.0, 0.0], [8.0, 16.0]], "platform_sides": [10.0, 9.0, 12.0],
                             "rho_min": 8.0, "rho_max": 30.0})
