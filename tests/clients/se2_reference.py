"""SE(2) poses as 3x3 homogeneous matrices: the tests' reference, apart from clients.pose2."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def matrix(p: Any) -> np.ndarray:
    x, y, t = p
    return np.array([[math.cos(t), -math.sin(t), x], [math.sin(t), math.cos(t), y], [0.0, 0.0, 1.0]])


def pose(m: np.ndarray) -> tuple[float, float, float]:
    return (float(m[0, 2]), float(m[1, 2]), math.atan2(m[1, 0], m[0, 0]))


def relative(a: Any, b: Any) -> list[float]:
    """a^-1 b."""
    return list(pose(np.linalg.inv(matrix(a)) @ matrix(b)))
