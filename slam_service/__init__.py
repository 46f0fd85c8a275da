"""slam-service: online Graph SLAM over HTTP."""

__version__ = "0.1.0"
