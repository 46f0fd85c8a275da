"""The notebook's point model: poses and landmarks in the plane, linear, solved exactly.

settings (what a session and a step say), graph_slam (the online solver: a frontier
over an active set, on a dense or sparse prior), model (the class the service talks to).
"""

from .graph_slam import GraphSLAM
from .model import PointModel, PointSLAM
from .settings import NOISE_MODELS, Settings, Step

__all__ = ["NOISE_MODELS", "GraphSLAM", "PointModel", "PointSLAM", "Settings", "Step"]
