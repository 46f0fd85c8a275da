"""The SE(2) model: poses with a heading, range-bearing sightings, loop closures, relinearized.

geometry (SE(2) maths), factors (residuals, Jacobians, robust kernels), settings
(what a session and a step say), graph (the factors as arrays), solver (when and how
to relinearize), slam (the class the service talks to).
"""

from .settings import SE2Settings, SE2Step
from .slam import SE2SLAM

__all__ = ["SE2SLAM", "SE2Settings", "SE2Step"]
