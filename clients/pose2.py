"""SE(2) pose algebra for the clients: poses (x, y, θ) in the world, x forward, y left.

The service's engine has its own; the clients keep theirs, so that what a client
reports (a simulated odometry, a loop closure read from a file) is computed apart
from what the service will estimate from it.
"""

from __future__ import annotations

import math

Pose = tuple[float, float, float]


def wrap(angle: float) -> float:
    """``angle`` in (-π, π]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)  # in [-π, π]
    return math.pi if wrapped == -math.pi else wrapped


def compose(a: Pose, b: Pose) -> Pose:
    """a ∘ b: the pose b, given in the frame of a, in a's parent frame.

    (x, y) = (xa, ya) + R(θa) (xb, yb),  θ = θa + θb (wrapped)."""
    xa, ya, ta = a
    xb, yb, tb = b
    c, s = math.cos(ta), math.sin(ta)
    return (xa + c * xb - s * yb, ya + s * xb + c * yb, wrap(ta + tb))


def inverse(a: Pose) -> Pose:
    """a⁻¹, so that a ∘ a⁻¹ = identity: (-R(θ)ᵀ (x, y), -θ)."""
    x, y, t = a
    c, s = math.cos(t), math.sin(t)
    return (-c * x - s * y, s * x - c * y, wrap(-t))


def between(a: Pose, b: Pose) -> Pose:
    """a⁻¹ ∘ b: the pose b seen from the frame of a (an odometry, a loop closure)."""
    xa, ya, ta = a
    xb, yb, tb = b
    c, s = math.cos(ta), math.sin(ta)
    dx, dy = xb - xa, yb - ya
    return (c * dx + s * dy, -s * dx + c * dy, wrap(tb - ta))
