"""The engine: pure mathematics, no I/O. One interface (:mod:`.interface`) for every model.

The root holds what every model shares: the interface, the registry of models,
validation with one vocabulary, the supernodal algebra. Each model has a room:

- ``point``: the notebook's Graph SLAM, online and exact (:class:`GraphSLAM`).
- ``se2``: poses with a heading, range-bearing sightings, loop closures (:mod:`.se2`).
"""

from ..errors import InvalidInput
from .interface import SLAM, Model
from .point import NOISE_MODELS, GraphSLAM, Settings
from .registry import create, parse_settings
from .validation import UNBOUNDED, Bounds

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
