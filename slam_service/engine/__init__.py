"""The engine: the notebook's Graph SLAM, online and exact. Pure mathematics, no I/O."""

from .graph_slam import GraphSLAM
from .model import NOISE_MODELS, InvalidInput, Settings

__all__ = ["GraphSLAM", "InvalidInput", "NOISE_MODELS", "Settings"]
