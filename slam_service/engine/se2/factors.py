"""The factors of the SE(2) model: one kind a class, its factors rows of arrays.

Every factor is a row of its kind's arrays (its variables, measurement, 1/σ, whether
the kind's robust kernel applies, its weight), so that a whole kind is evaluated at once.
Jacobians are taken with respect to the pose's own coordinates (x, y, θ) and a
landmark's (x, y), the ones the solver updates additively. Residuals follow GTSAM:

- prior on p with mean m: r = log(m⁻¹ ∘ p) (``PriorFactorPose2``)
- between p_a and p_b (odometry, loop closure) measuring m: r = log(m⁻¹ ∘ a⁻¹ ∘ b)
  (``BetweenFactorPose2``)
- bearing-range from p to landmark l measuring (range, bearing): with
  q = R(θ)ᵀ (l - t), r = (wrap(atan2(q_y, q_x) - bearing), ‖q‖ - range)
  (``BearingRangeFactor2D``; its order, bearing first)

Each residual is whitened by its standard deviations, r / σ. A kind's robust kernel
(kernels.py) acts on the whitened norm e = ‖r / σ‖ of the rows it applies to. Every
factor i also has a weight s_i (1 unless outlier rejection sets it: 0 for a factor
that pulls nothing, GNC's weight in between): its error is s_i ρ(e_i) and Gauss-Newton
weighs its rows by √(s_i w(e_i)).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from .geometry import between, log, log_jacobian, wrap
from .kernels import Kernel, error_and_weight
from .rows import Rows
from .variables import Key, LandmarkKey, PoseKey

# a landmark closer to its pose than this gets a bearing Jacobian of this scale, not ∞
_MIN_RANGE_SQUARED = 1e-18


def _unrotate(theta: np.ndarray) -> np.ndarray:
    """blockdiag(R(θ)ᵀ, 1) as (..., 3, 3): how the frame of a pose sees a world delta."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*np.shape(theta), 3, 3))
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    out[..., 2, 2] = 1.0
    return out


def prior_residual(p: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r = log(m⁻¹ ∘ p) and ∂r/∂p, for (k, 3) arrays."""
    e = between(mean, p)
    return log(e), log_jacobian(e) @ _unrotate(mean[..., 2])


def between_error(a: np.ndarray, b: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """r = log(m⁻¹ ∘ a⁻¹ ∘ b) alone (no Jacobians), for (k, 3) arrays: the same sums as
    ``log(between(measured, between(a, b)))`` in fewer passes (the error of every factor
    is evaluated often)."""
    ca, sa = np.cos(a[:, 2]), np.sin(a[:, 2])
    cm, sm = np.cos(measured[:, 2]), np.sin(measured[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    hx = ca * dx + sa * dy - measured[:, 0]
    hy = ca * dy - sa * dx - measured[:, 1]
    e = np.empty((len(a), 3))
    e[:, 0] = cm * hx + sm * hy
    e[:, 1] = cm * hy - sm * hx
    e[:, 2] = b[:, 2] - a[:, 2] - measured[:, 2]
    return log(e)


def between_residual(
    a: np.ndarray, b: np.ndarray, measured: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r = log(m⁻¹ ∘ a⁻¹ ∘ b), ∂r/∂a and ∂r/∂b, for (k, 3) arrays.

    With h = a⁻¹ ∘ b: ∂h/∂b = blockdiag(R_aᵀ, 1), ∂h/∂t_a = -R_aᵀ, ∂h_t/∂θ_a = (h_y, -h_x)
    and ∂h_θ/∂θ_a = -1; e = m⁻¹ ∘ h adds blockdiag(R_mᵀ, 1) and log its Jacobian.
    """
    h = between(a, b)
    e = between(measured, h)
    outer = log_jacobian(e) @ _unrotate(measured[:, 2])
    dh_db = _unrotate(a[:, 2])
    dh_da = -dh_db
    dh_da[:, 0, 2] = h[:, 1]
    dh_da[:, 1, 2] = -h[:, 0]
    return log(e), outer @ dh_da, outer @ dh_db


def bearing_range_residual(
    p: np.ndarray, landmark: np.ndarray, measured: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r = (bearing error, range error), ∂r/∂p (k, 2, 3) and ∂r/∂l (k, 2, 2).

    measured is (k, 2) of (range, bearing). With d = l - t and ρ = ‖d‖: the bearing
    atan2(d_y, d_x) - θ has gradient (-d_y, d_x)/ρ² in l and -1 in θ; the range
    has gradient dᵀ/ρ in l; both have the opposite gradient in t.
    """
    d = landmark - p[:, :2]
    rho2 = np.maximum(np.einsum("ij,ij->i", d, d), _MIN_RANGE_SQUARED)
    rho = np.sqrt(rho2)
    r = np.stack(
        [wrap(np.arctan2(d[:, 1], d[:, 0]) - p[:, 2] - measured[:, 1]), rho - measured[:, 0]], axis=1
    )
    jl = np.empty((len(p), 2, 2))
    jl[:, 0, 0], jl[:, 0, 1] = -d[:, 1] / rho2, d[:, 0] / rho2
    jl[:, 1, 0], jl[:, 1, 1] = d[:, 0] / rho, d[:, 1] / rho
    jp = np.zeros((len(p), 2, 3))
    jp[:, :, :2] = -jl
    jp[:, 0, 2] = -1.0
    return r, jp, jl


class FactorKind(ABC):
    """The factors of one kind as rows: each one's variables (rows of their blocks, of the
    kinds in ``keys``), measurement, 1/σ (in the residual's order), whether the kernel
    applies, and its weight s_i."""

    keys: tuple[type[Key], ...]  # the kind of each of a factor's variables
    measured_width: int
    residual_width: int

    def __init__(self, kernel: Kernel | None = None) -> None:
        self.kernel = kernel
        self.index = Rows(len(self.keys), np.int64)
        self.measured = Rows(self.measured_width)
        self.info = Rows(self.residual_width)
        self.robust = Rows(1, bool)
        self.weights = Rows(1)
        self.weighted = False  # whether any s_i was set (else the products by 1 are skipped)

    @property
    def n(self) -> int:
        return self.index.n

    def _info(self, sigmas: np.ndarray) -> np.ndarray:
        """1/σ in the residual's order from σ as a step sends them."""
        return 1.0 / sigmas

    def add(self, index: np.ndarray, measured: np.ndarray, sigmas: np.ndarray, robust: np.ndarray) -> None:
        self.index.append(index)
        self.measured.append(measured)
        self.info.append(self._info(np.asarray(sigmas, dtype=float)))
        self.robust.append(robust)
        self.weights.append(np.ones(self.index.n - self.weights.n))

    def set_weights(self, rows: np.ndarray, weights: np.ndarray) -> None:
        """s_i of the factors at ``rows``; the solver takes them in when it relinearizes (``Solver.reweigh``)."""
        self.weights.view[rows, 0] = weights
        self.weighted = True

    def truncate(self, n: int) -> None:
        for rows in (self.index, self.measured, self.info, self.robust, self.weights):
            rows.truncate(n)

    @abstractmethod
    def evaluate(self, variables: Sequence[np.ndarray], measured: np.ndarray, jacobians: bool
                 ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """The residuals r (k, residual_width) and, if asked (a kind may give them anyway), ∂r/∂ each variable."""

    def residuals(self, variables: Sequence[np.ndarray], first: int, jacobians: bool = True
                  ) -> tuple[np.ndarray, np.ndarray | None]:
        """Whitened residuals r/σ of the factors from ``first`` on, at ``variables`` (their values,
        one array per variable, rows aligned with the factors), and the whitened Jacobian
        [∂r/∂v_1 ... ∂r/∂v_n]/σ (k, residual_width, Σ dims)."""
        info = self.info.view[first:]
        r, parts = self.evaluate(variables, self.measured.view[first:], jacobians)
        if not jacobians or parts is None:
            return r * info, None
        return r * info, np.concatenate(parts, axis=2) * info[:, :, None]

    def error_and_weight(self, whitened: np.ndarray, first: int) -> tuple[np.ndarray, np.ndarray]:
        """Each factor's error s_i ρ(e_i) and its rows' weight s_i w(e_i), from ``first`` on."""
        error, weight = error_and_weight(whitened, self.robust.view[first:, 0], self.kernel)
        if not self.weighted:
            return error, weight
        scale = self.weights.view[first:, 0]
        return error * scale, weight * scale

    @property
    def nbytes(self) -> int:
        return sum(rows.nbytes for rows in (self.index, self.measured, self.info, self.robust, self.weights))


class Prior(FactorKind):
    """A prior on a pose, measuring its mean."""

    keys = (PoseKey,)
    measured_width = 3
    residual_width = 3

    def evaluate(self, variables: Sequence[np.ndarray], measured: np.ndarray, jacobians: bool
                 ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        r, j = prior_residual(variables[0], measured)
        return r, [j]


class Between(FactorKind):
    """A relative pose between two poses: odometry and loop closures."""

    keys = (PoseKey, PoseKey)
    measured_width = 3
    residual_width = 3

    def evaluate(self, variables: Sequence[np.ndarray], measured: np.ndarray, jacobians: bool
                 ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        a, b = variables
        if not jacobians:
            return between_error(a, b, measured), None
        r, ja, jb = between_residual(a, b, measured)
        return r, [ja, jb]


class BearingRange(FactorKind):
    """A sighting of a landmark from a pose, measuring (range, bearing); σ sent as
    (σrange, σbearing), kept as 1/σ in the residual's order (bearing, range)."""

    keys = (PoseKey, LandmarkKey)
    measured_width = 2
    residual_width = 2

    def _info(self, sigmas: np.ndarray) -> np.ndarray:
        return 1.0 / sigmas[:, ::-1]

    def evaluate(self, variables: Sequence[np.ndarray], measured: np.ndarray, jacobians: bool
                 ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        r, jp, jl = bearing_range_residual(variables[0], variables[1], measured)
        return r, [jp, jl]
