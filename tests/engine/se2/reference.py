"""An independent batch Gauss-Newton for SE(2) graphs, written plainly (dense numpy).

Nothing here imports the engine. Poses are 3x3 homogeneous matrices, SE(2)'s log is
GTSAM's Pose2::Logmap as GTSAM writes it (v = w/((c-1)² + s²) · R_π/2 (Rᵀt - t); its
series below |w| = 1e-4),
Jacobians are central differences, and the graph is built from the steps as GTSAM
would: a prior on p_0, a between per motion and loop closure, a bearing-range per
sighting, a landmark placed where it was first seen.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np


def matrix(p: Any) -> np.ndarray:
    x, y, t = p
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def logmap(m: np.ndarray) -> np.ndarray:
    c, s = m[0, 0], m[1, 0]
    w = math.atan2(s, c)
    t = m[:2, 2]
    if abs(w) < 1e-4:  # GTSAM's formula cancels digits here: V(w)⁻¹ = I - (w/2) J + (w²/12) I + O(w⁴)
        return np.array([(1 - w * w / 12) * t[0] + w / 2 * t[1], (1 - w * w / 12) * t[1] - w / 2 * t[0], w])
    unrotated = m[:2, :2].T @ t
    p = np.array([[0.0, -1.0], [1.0, 0.0]]) @ (unrotated - t)
    v = (w / ((c - 1.0) ** 2 + s * s)) * p
    return np.array([v[0], v[1], w])


def angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def between_error(a: Any, b: Any, measured: Any) -> np.ndarray:
    return logmap(np.linalg.inv(matrix(measured)) @ np.linalg.inv(matrix(a)) @ matrix(b))


def bearing_range_error(p: Any, landmark: Any, distance: float, bearing: float) -> np.ndarray:
    local = np.linalg.inv(matrix(p)) @ np.array([landmark[0], landmark[1], 1.0])
    return np.array([angle(math.atan2(local[1], local[0]) - bearing), math.hypot(local[0], local[1]) - distance])


class Graph:
    """Factors as tuples; the state is one vector: poses 0..N-1 (3 each), then landmarks (2 each)."""

    def __init__(self, header: dict[str, Any], steps: list[dict[str, Any]]) -> None:
        self.prior = (np.array(header.get("initial_pose", [0.0, 0.0, 0.0]), float),
                      np.array(header.get("prior_noise", [1e-3] * 3), float))
        motion_noise = header.get("motion_noise", [0.1, 0.1, 0.02])
        closure_noise = header.get("loop_closure_noise") or motion_noise
        sighting_noise = header.get("measurement_noise", [0.5, 0.05])
        self.kernel = header.get("robust")
        self.betweens: list[tuple[Any, ...]] = []
        self.sightings: list[tuple[Any, ...]] = []
        self.ids: dict[str, int] = {}
        poses = [self.prior[0]]
        landmarks: list[np.ndarray] = []
        for k, step in enumerate(steps):
            for m in step.get("measurements", []):
                name = str(m[0])
                if name not in self.ids:
                    self.ids[name] = len(landmarks)
                    seen = matrix(poses[k]) @ np.array([m[1] * math.cos(m[2]), m[1] * math.sin(m[2]), 1.0])
                    landmarks.append(seen[:2])
                sigma = m[3:5] if len(m) == 5 else sighting_noise
                self.sightings.append((k, self.ids[name], m[1], m[2], np.array(sigma, float), True))
            for c in step.get("loop_closures", []):
                sigma = c[4:7] if len(c) == 7 else closure_noise
                self.betweens.append((c[0], k, np.array(c[1:4], float), np.array(sigma, float), True))
            sigma = step.get("motion_noise") or motion_noise
            self.betweens.append((k, k + 1, np.array(step["motion"], float), np.array(sigma, float), False))
            poses.append(compose(poses[k], step["motion"]))
        self.n_poses = len(poses)
        self.x0 = np.concatenate([np.ravel(poses), np.ravel(landmarks) if landmarks else np.zeros(0)])

    def split(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        return x[: 3 * self.n_poses].reshape(-1, 3), x[3 * self.n_poses:].reshape(-1, 2)

    def _weights(self, squared: float, robust: bool) -> tuple[float, float]:
        """(error, IRLS weight) of a factor of whitened squared norm ``squared`` (GTSAM's mEstimators)."""
        if not (robust and self.kernel):
            return 0.5 * squared, 1.0
        e, c = math.sqrt(squared), self.kernel["scale"]
        if self.kernel["kernel"] == "huber":
            return (0.5 * squared, 1.0) if e <= c else (c * e - 0.5 * c * c, c / e)
        return 0.5 * c * c * math.log(1.0 + squared / (c * c)), c * c / (c * c + squared)

    def factors(self) -> list[tuple[Callable[..., np.ndarray], np.ndarray, bool]]:
        """(whitened residual of the factor's own variables, their indices in x, robust)."""
        def pose(k: int) -> np.ndarray:
            return np.arange(3 * k, 3 * k + 3)
        def point(i: int) -> np.ndarray:
            return np.arange(3 * self.n_poses + 2 * i, 3 * self.n_poses + 2 * i + 2)
        mean, sigma = self.prior
        out: list[tuple[Callable[..., np.ndarray], np.ndarray, bool]]
        out = [(lambda v, m=mean, s=sigma: logmap(np.linalg.inv(matrix(m)) @ matrix(v)) / s, pose(0), False)]
        for a, b, measured, sigma, robust in self.betweens:
            out.append((lambda v, m=measured, s=sigma: between_error(v[:3], v[3:], m) / s,
                        np.concatenate([pose(a), pose(b)]), robust))
        for p, lm, distance, bearing, sigma, robust in self.sightings:
            out.append((lambda v, d=distance, b=bearing, s=sigma[::-1]: bearing_range_error(v[:3], v[3:], d, b) / s,
                        np.concatenate([pose(p), point(lm)]), robust))
        return out

    def error(self, x: Any) -> float:
        total = 0.0
        for f, index, robust in self.factors():
            r = f(x[index])
            total += self._weights(float(r @ r), robust)[0]
        return total

    def system(self, x: Any, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
        """Reweighted residual vector and its Jacobian, each factor's by central differences."""
        rows, jac = [], []
        for f, index, robust in self.factors():
            v = x[index]
            r = f(v)
            scale = math.sqrt(self._weights(float(r @ r), robust)[1])
            local = np.empty((len(r), len(v)))
            for i in range(len(v)):
                step = np.zeros(len(v))
                step[i] = h
                diff = f(v + step) - f(v - step)
                # an angle that crosses ±π between the two evaluations
                diff = np.where(np.abs(diff) > math.pi, diff - np.sign(diff) * 2 * math.pi, diff)
                local[:, i] = diff / (2 * h)
            block = np.zeros((len(r), len(x)))
            block[:, index] = local * scale
            rows.append(r * scale)
            jac.append(block)
        return np.concatenate(rows), np.concatenate(jac)

    def solve(self, iterations: int = 50) -> np.ndarray:
        """Levenberg-Marquardt to convergence from ``x0`` (dead reckoning)."""
        x, damping = self.x0.copy(), 0.0
        error = self.error(x)
        for _ in range(iterations):
            r, j = self.system(x)
            h = j.T @ j
            delta = -np.linalg.solve(h + damping * np.diag(np.diag(h)), j.T @ r)
            trial = x + delta
            new = self.error(trial)
            if new < error:
                done = error - new < 1e-12 * max(error, 1.0)
                x, error, damping = trial, new, damping / 10.0
                if done:
                    break
            else:
                damping = max(damping * 10.0, 1e-6)
        return x

    def covariance(self, x: Any) -> np.ndarray:
        _, j = self.system(x)
        return np.linalg.inv(j.T @ j)


def compose(p: Any, d: Any) -> np.ndarray:
    m = matrix(p) @ matrix(d)
    return np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])
