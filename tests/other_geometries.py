"""Geometries beside the seed that nobody tuned the analysis for."""
from kinematics import Geometry

# Issue 11's second geometry.
SECOND = Geometry.from_dict({"base": [[0.0, 0.0], [20.0, 0.0], [8.0, 16.0]], "platform_sides": [10.0, 9.0, 12.0],
                             "rho_min": 8.0, "rho_max": 30.0})
# Unlike both: a small platform on a wide base, short legs.
THIRD = Geometry.from_dict({"base": [[0.0, 0.0], [12.0, 0.0], [3.0, 9.0]], "platform_sides": [5.0, 8.0, 7.0],
                            "rho_min": 4.0, "rho_max": 18.0})
