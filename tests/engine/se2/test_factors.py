"""Residuals and Jacobians against central differences and GTSAM's formulas; angles."""

import math
from collections.abc import Callable

import numpy as np
import pytest

from slam_service.engine.se2.factors import (
    bearing_range_residual,
    between_residual,
    prior_residual,
)
from slam_service.engine.se2.geometry import between, compose, log, wrap

from .reference import bearing_range_error, between_error, logmap, matrix

rng = np.random.default_rng(7)


def numeric(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float=1e-4) -> np.ndarray:
    """Central differences; h = 1e-4 since the reference log cancels digits at small angles."""
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        d = f(x + e) - f(x - e)
        cols.append(np.where(np.abs(d) > math.pi, d - np.sign(d) * 2 * math.pi, d) / (2 * h))
    return np.stack(cols, axis=1)


def poses(n: int, angles: list[float] | None = None) -> np.ndarray:
    p = rng.uniform(-5, 5, (n, 3))
    p[:, 2] = rng.uniform(-math.pi, math.pi, n) if angles is None else angles
    return p


# angles near 0 (the series), near ±π (where log jumps: the wrap), and anywhere
ANGLES = [0.0, 1e-9, -3e-5, 0.3, -2.0, math.pi - 1e-3, -math.pi + 1e-3, 3.0]


def test_wrap_is_the_angle_of_the_rotation_in_the_half_open_interval() -> None:
    values = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.0, -7.0, 1e3, 2 * math.pi])
    wrapped = wrap(values)
    assert np.all(wrapped > -math.pi) and np.all(wrapped <= math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(values), atol=1e-12)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(values), atol=1e-12)
    assert wrap(-math.pi) == math.pi


@pytest.mark.parametrize("theta", ANGLES)
def test_log_compose_between_match_homogeneous_matrices(theta: float) -> None:
    a, b = poses(1)[0], poses(1, [theta])[0]
    np.testing.assert_allclose(log(b[None])[0], logmap(matrix(b)), atol=1e-9)
    m = matrix(a) @ matrix(b)
    np.testing.assert_allclose(compose(a[None], b[None])[0], [m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])],
                               atol=1e-12)
    m = np.linalg.inv(matrix(a)) @ matrix(b)
    np.testing.assert_allclose(between(a[None], b[None])[0], [m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])],
                               atol=1e-12)


@pytest.mark.parametrize("theta", ANGLES)
def test_between_residual_and_jacobians(theta: float) -> None:
    a, measured = poses(1)[0], poses(1)[0]
    # b such that the error's angle is theta: near ±π the residual wraps
    b = compose(compose(a[None], measured[None]), np.array([[0.3, -0.2, theta]]))[0]
    r, ja, jb = between_residual(a[None], b[None], measured[None])
    np.testing.assert_allclose(r[0], between_error(a, b, measured), atol=1e-9)
    np.testing.assert_allclose(ja[0], numeric(lambda x: between_error(x, b, measured), a), atol=1e-5)
    np.testing.assert_allclose(jb[0], numeric(lambda x: between_error(a, x, measured), b), atol=1e-5)


def test_prior_residual_and_jacobian() -> None:
    p, mean = poses(1)[0], poses(1)[0]
    r, j = prior_residual(p[None], mean[None])
    def reference(x: np.ndarray) -> np.ndarray:
        return logmap(np.linalg.inv(matrix(mean)) @ matrix(x))
    np.testing.assert_allclose(r[0], reference(p), atol=1e-9)
    np.testing.assert_allclose(j[0], numeric(reference, p), atol=1e-5)


@pytest.mark.parametrize("bearing", [0.0, 1.0, math.pi - 1e-6, -math.pi + 1e-6])
def test_bearing_range_residual_and_jacobians(bearing: float) -> None:
    p = poses(1)[0]
    landmark = p[:2] + rng.uniform(-8, 8, 2)
    measured = np.array([np.linalg.norm(landmark - p[:2]) + 0.3, bearing])
    r, jp, jl = bearing_range_residual(p[None], landmark[None], measured[None])
    np.testing.assert_allclose(r[0], bearing_range_error(p, landmark, *measured), atol=1e-9)
    assert -math.pi < r[0, 0] <= math.pi
    np.testing.assert_allclose(jp[0], numeric(lambda x: bearing_range_error(x, landmark, *measured), p), atol=1e-5)
    np.testing.assert_allclose(jl[0], numeric(lambda x: bearing_range_error(p, x, *measured), landmark), atol=1e-5)


def test_vectorized_rows_are_independent() -> None:
    a, b, m = poses(5), poses(5), poses(5)
    r, ja, jb = between_residual(a, b, m)
    for i in range(5):
        r1, ja1, jb1 = between_residual(a[i:i + 1], b[i:i + 1], m[i:i + 1])
        np.testing.assert_array_equal(r[i], r1[0])
        np.testing.assert_array_equal(ja[i], ja1[0])
        np.testing.assert_array_equal(jb[i], jb1[0])
