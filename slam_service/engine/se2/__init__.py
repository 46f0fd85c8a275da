"""The SE(2) model: poses with a heading, range-bearing sightings, loop closures, relinearized.

geometry (SE(2) maths), variables (typed keys, the key → offset table), factors (one
kind a class: rows, residuals, Jacobians, weights), kernels (robust losses), settings
(what a session and a step say), graph (the variables and the factor kinds, linearized;
the undo checkpoint), solver (when and how to relinearize; covariances from its factor),
slam (the class the service talks to); rows (the growing arrays all of them keep).
"""

from .settings import SE2Settings, SE2Step
from .slam import SE2SLAM
from .variables import LandmarkKey, PoseKey

__all__ = ["SE2SLAM", "LandmarkKey", "PoseKey", "SE2Settings", "SE2Step"]
