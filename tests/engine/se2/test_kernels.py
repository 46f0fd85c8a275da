"""The robust kernels against GTSAM's definitions, written out, and GTSAM itself."""

import math
from collections.abc import Callable

import numpy as np
import pytest

from slam_service.engine.se2.kernels import Kernel, error_and_weight


# GTSAM's noiseModel::mEstimator, written out: loss(e) and weight(e) of the whitened norm e
def huber(e: float, k: float) -> tuple[float, float]:
    return (e * e / 2, 1.0) if abs(e) <= k else (k * abs(e) - k * k / 2, k / abs(e))


def cauchy(e: float, k: float) -> tuple[float, float]:
    return k * k / 2 * math.log(1 + e * e / (k * k)), k * k / (k * k + e * e)


@pytest.mark.parametrize("name,reference", [("huber", huber), ("cauchy", cauchy)])
@pytest.mark.parametrize("scale", [0.5, 1.345, 3.0])
def test_kernels_match_gtsam_definitions(
    name: str, reference: Callable[[float, float], tuple[float, float]], scale: float
) -> None:
    kernel = Kernel(name, scale)
    for e in [0.0, 0.1, 0.5, 1.345, 2.0, 10.0, 1e4]:
        loss, weight = reference(e, scale)
        assert kernel.loss(np.array([e]))[0] == pytest.approx(loss, rel=1e-12, abs=1e-15)
        assert kernel.weight(np.array([e]))[0] == pytest.approx(weight, rel=1e-12)


@pytest.mark.parametrize("name", ["huber", "cauchy"])
def test_kernels_match_gtsam_itself(name: str) -> None:
    gtsam = pytest.importorskip("gtsam")
    estimator = getattr(gtsam.noiseModel.mEstimator, name.capitalize()).Create(1.5)
    kernel = Kernel(name, 1.5)
    for e in [0.0, 0.7, 1.5, 4.0, 100.0]:
        assert kernel.loss(np.array([e]))[0] == pytest.approx(estimator.loss(e), rel=1e-12, abs=1e-15)
        assert kernel.weight(np.array([e]))[0] == pytest.approx(estimator.weight(e), rel=1e-12)


def test_the_kernel_applies_only_to_the_robust_rows() -> None:
    whitened = np.array([[3.0, 4.0], [3.0, 4.0], [0.3, 0.4]])  # e = 5, 5, 0.5
    error, weight = error_and_weight(whitened, np.array([True, False, True]), Kernel("cauchy", 1.0))
    np.testing.assert_allclose(error, [0.5 * math.log(26.0), 12.5, 0.5 * math.log(1.25)], rtol=1e-14)
    np.testing.assert_allclose(weight, [1 / 26, 1.0, 1 / 1.25], rtol=1e-14)
    plain = error_and_weight(whitened, np.array([True, True, True]), None)
    np.testing.assert_allclose(plain[0], [12.5, 12.5, 0.125], rtol=1e-14)
    np.testing.assert_array_equal(plain[1], 1.0)
