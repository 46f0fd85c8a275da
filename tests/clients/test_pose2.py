"""SE(2) algebra against 3x3 homogeneous matrices (a reference written apart from it)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from clients.pose2 import between, compose, inverse, wrap

from .se2_reference import matrix, pose


def random_pose(rng: random.Random) -> tuple[float, float, float]:
    return (rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-math.pi, math.pi))


@pytest.mark.parametrize("seed", range(20))
def test_compose_inverse_between_are_the_matrix_products(seed: int) -> None:
    rng = random.Random(seed)
    a, b = random_pose(rng), random_pose(rng)
    np.testing.assert_allclose(compose(a, b), pose(matrix(a) @ matrix(b)), atol=1e-12)
    np.testing.assert_allclose(inverse(a), pose(np.linalg.inv(matrix(a))), atol=1e-12)
    np.testing.assert_allclose(between(a, b), pose(np.linalg.inv(matrix(a)) @ matrix(b)), atol=1e-12)


def test_wrap_is_into_minus_pi_exclusive_to_pi_inclusive() -> None:
    assert wrap(-math.pi) == math.pi and wrap(math.pi) == math.pi
    assert wrap(3 * math.pi) == pytest.approx(math.pi) and wrap(3 * math.pi) > 0
    assert wrap(0.25) == 0.25  # exactly, inside the interval
    assert wrap(2 * math.pi + 0.5) == pytest.approx(0.5)
    assert wrap(-2 * math.pi - 0.5) == pytest.approx(-0.5)
