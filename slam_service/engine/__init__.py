"""The engine: pure mathematics, no I/O. One interface (:mod:`.interface`) for every model.

- ``point``: the notebook's Graph SLAM, online and exact (:class:`GraphSLAM`).
- ``se2``: poses with a heading, range-bearing sightings, loop closures (:mod:`.se2`).
"""

from ..errors import InvalidInput
from .graph_slam import GraphSLAM
from .interface import SLAM, Model, create, parse_settings
from .model import NOISE_MODELS, UNBOUNDED, Bounds, Settings

__all__ = [
    "NOISE_MODELS",
    "SLAM",
    "UNBOUNDED",
    "Bounds",
    "GraphSLAM",
    "InvalidInput",
    "Model",
    "Settings",
    "create",
    "parse_settings",
]
