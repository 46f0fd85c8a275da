"""An independent GNC-TLS for SE(2) graphs, dense, and small graphs with known outliers.

Nothing here imports the engine. reference.py reads the steps into factors; the residuals here
are GTSAM's (``PriorFactorPose2``, ``BetweenFactorPose2``, ``BearingRangeFactor2D``), written
again vectorized over each kind (reference.py's, one factor at a time, are too slow for the
brute force's many solves), Jacobians by central differences. The prior and the odometry are known inliers; every loop
closure and sighting i is a candidate, with the truncated least-squares cost

    ρ(r_i) = min(‖r_i‖², c̄_i²) / 2,   c̄_i² = χ²_{d_i}(p)   (d_i = 3 for a closure, 2 for a sighting)

on its whitened residual r_i. Graduated non-convexity (Yang, Antonante, Tzoumas, Carlone, RA-L
2020, TLS case) minimizes Σ w_i ‖r_i‖²/2 alternately in x and in the weights w_i ∈ [0, 1] of the
surrogate ρ_μ, whose weights at fixed x are (u = ‖r‖²):

    w = 1                         if u ≤ μ/(μ+1) c̄²
    w = c̄ √(μ(μ+1)) / √u − μ      if μ/(μ+1) c̄² < u < (μ+1)/μ c̄²
    w = 0                         if u ≥ (μ+1)/μ c̄²

starting from the least-squares solution (all weights 1) with μ_0 = min_i c̄_i² / (2 u_i − c̄_i²)
over the candidates above their gate (none above: every one is an inlier), and μ ← 1.4 μ until
the weights are all 0 or 1 and the same as the round before; each round's x starts from the last
one's. (GTSAM's GncOptimizer stops at the first binary weights and restarts each round from the
initial values: from a wide spread of residuals, its first round can set every weight to 0 and
stop there, which the grouped fixture below shows.) The inliers are the weights of 1.

``brute_force`` is the global TLS minimum for a few candidates: for each subset S of inliers,
the least-squares minimum over the known inliers and S, plus c̄_i²/2 for each candidate not in S
(at the optimal x the subset {u_i ≤ c̄_i²} attains the TLS cost, so the minimum over S is it).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy.stats import chi2

from .reference import Graph, compose

Key = tuple[int, int] | tuple[int, str]  # a loop closure (j, k); a sighting (k, landmark id)
MU_STEP = 1.4
WEIGHT_TOLERANCE = 1e-4
MAX_ROUNDS = 200
RIDGE = 1e-9


def _wrap(theta: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(theta), np.cos(theta))


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b for (k, 3) arrays."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, c * dy - s * dx, b[:, 2] - a[:, 2]], axis=1)


def _log(e: np.ndarray) -> np.ndarray:
    """SE(2)'s log, (V(θ)⁻¹ t, θ) with V = [[A, -B], [B, A]], A = sin θ / θ, B = (1 - cos θ) / θ."""
    theta = _wrap(e[:, 2])
    small = np.abs(theta) < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, theta / 2.0 - theta ** 3 / 24.0, (1.0 - np.cos(safe)) / safe)
    norm = a * a + b * b
    return np.stack([(a * e[:, 0] + b * e[:, 1]) / norm, (a * e[:, 1] - b * e[:, 0]) / norm, theta], axis=1)


def _between_residual(v: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """log(m⁻¹ ∘ a⁻¹ ∘ b) of v = (a, b) rows (k, 6)."""
    return _log(_between(measured, _between(v[:, :3], v[:, 3:])))


def _prior_residual(v: np.ndarray, mean: np.ndarray) -> np.ndarray:
    return _log(_between(mean, v))


def _bearing_range_residual(v: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """(bearing error, range error) of v = (pose, landmark) rows (k, 5); measured (range, bearing)."""
    q = _between(v[:, :3], np.concatenate([v[:, 3:], np.zeros((len(v), 1))], axis=1))
    return np.stack([_wrap(np.arctan2(q[:, 1], q[:, 0]) - measured[:, 1]), np.hypot(q[:, 0], q[:, 1]) - measured[:, 0]],
                    axis=1)


@dataclass(frozen=True)
class _Kind:
    """One kind of factor, all at once: residual(v, measured) / σ on the variables at ``index``."""

    residual: object
    measured: np.ndarray
    sigma: np.ndarray
    index: np.ndarray  # (k, width) into x

    def whitened(self, x: np.ndarray) -> np.ndarray:
        return self.residual(x[self.index], self.measured) / self.sigma  # type: ignore[operator]

    def jacobian(self, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """∂r/∂v by central differences, (k, dim, width)."""
        v = x[self.index]
        out = np.empty((len(v), self.sigma.shape[1], v.shape[1]))
        for i in range(v.shape[1]):
            up, down = v.copy(), v.copy()
            up[:, i] += h
            down[:, i] -= h
            diff = self.residual(up, self.measured) - self.residual(down, self.measured)  # type: ignore[operator]
            out[:, :, i] = _wrap(diff) / (2 * h) / self.sigma  # _wrap: an angle crossing ±π in between
        return out


class Problem:
    """A graph of steps (the service's format; reference.Graph reads them) with its candidates, their
    keys and gates, its factors in the order prior, betweens, sightings."""

    def __init__(self, header: dict[str, Any], steps: list[dict[str, Any]], probability: float = 0.99) -> None:
        g = Graph({k: v for k, v in header.items() if k != "robust"}, steps)
        self.x0 = g.x0
        names = {i: name for name, i in g.ids.items()}

        def pose(k: int) -> list[int]:
            return [3 * k, 3 * k + 1, 3 * k + 2]

        def point(i: int) -> list[int]:
            return [3 * g.n_poses + 2 * i, 3 * g.n_poses + 2 * i + 1]

        self.kinds = [_Kind(_prior_residual, g.prior[0][None], g.prior[1][None], np.array([pose(0)]))]
        if g.betweens:
            self.kinds.append(_Kind(_between_residual, np.array([f[2] for f in g.betweens]),
                                    np.array([f[3] for f in g.betweens]),
                                    np.array([pose(a) + pose(b) for a, b, *_ in g.betweens])))
        if g.sightings:
            self.kinds.append(_Kind(_bearing_range_residual, np.array([(f[2], f[3]) for f in g.sightings]),
                                    np.array([f[4][::-1] for f in g.sightings]),
                                    np.array([pose(k) + point(i) for k, i, *_ in g.sightings])))
        keys: list[Key | None] = [None]
        keys += [(a, b) if robust else None for a, b, _, _, robust in g.betweens]
        keys += [(k, names[lm]) for k, lm, *_ in g.sightings]
        self.keys = keys
        self.candidate = np.array([key is not None for key in keys])
        self.dims = np.array([3] * (1 + len(g.betweens)) + [2] * len(g.sightings))
        self.gates = chi2.ppf(probability, self.dims)  # c̄² per factor

    def squared(self, x: np.ndarray) -> np.ndarray:
        """‖r_i‖² of every factor at x."""
        return np.concatenate([np.sum(kind.whitened(x) ** 2, axis=1) for kind in self.kinds])

    def normal_equations(self, x: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H = Σ w_i J_iᵀ J_i and g = Σ w_i J_iᵀ r_i, dense."""
        h, g = np.zeros((len(x), len(x))), np.zeros(len(x))
        first = 0
        for kind in self.kinds:
            r, j = kind.whitened(x), kind.jacobian(x)
            w = weights[first:first + len(r)]
            first += len(r)
            np.add.at(h, (kind.index[:, :, None], kind.index[:, None, :]),
                      w[:, None, None] * np.einsum("kri,krj->kij", j, j))
            np.add.at(g, kind.index, w[:, None] * np.einsum("kri,kr->ki", j, r))
        return h, g

    def solve(self, weights: np.ndarray, x0: np.ndarray, iterations: int = 100) -> np.ndarray:
        """argmin_x Σ w_i ‖r_i(x)‖²/2 by Levenberg-Marquardt from x0."""
        def cost(x: np.ndarray) -> float:
            return 0.5 * float(weights @ self.squared(x))

        x, damping, error = x0.copy(), 0.0, cost(x0)
        for _ in range(iterations):
            h, g = self.normal_equations(x, weights)
            # + a little ridge: a landmark whose every sighting has weight 0 is free (its value stays)
            h += RIDGE * np.eye(len(x))
            trial = x - np.linalg.solve(h + damping * np.diag(np.diag(h)), g)
            new = cost(trial)
            if new < error:
                done = error - new < 1e-13 * max(error, 1.0)
                x, error, damping = trial, new, damping / 10.0
                if done:
                    break
            else:
                damping = max(damping * 10.0, 1e-6)
                if damping > 1e12:
                    break
        return x

    def tls_cost(self, x: np.ndarray) -> float:
        u = self.squared(x)
        return 0.5 * float(np.sum(np.where(self.candidate, np.minimum(u, self.gates), u)))

    def outliers(self, inlier: np.ndarray) -> frozenset[Key]:
        return frozenset(cast(Key, k) for k, c, i in zip(self.keys, self.candidate, inlier, strict=True) if c and not i)


def tls_weights(u: np.ndarray, gates: np.ndarray, mu: float) -> np.ndarray:
    """The surrogate's weights at squared residuals u (see the module's docstring)."""
    lower, upper = mu / (mu + 1.0) * gates, (mu + 1.0) / mu * gates
    middle = np.sqrt(gates * mu * (mu + 1.0) / np.maximum(u, 1e-300)) - mu
    return np.where(u <= lower, 1.0, np.where(u >= upper, 0.0, middle))


def _binary(weights: np.ndarray) -> bool:
    return bool(np.all(np.abs(weights - np.round(weights)) < WEIGHT_TOLERANCE))


@dataclass
class Result:
    x: np.ndarray
    outliers: frozenset[Key]
    cost: float  # the TLS cost at x
    rounds: int = 0
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))


def gnc(problem: Problem, x0: np.ndarray | None = None) -> Result:
    """GNC-TLS with the prior and the odometry known inliers, from x0 (dead reckoning by default)."""
    p = problem
    weights = np.ones(len(p.dims))
    x = p.solve(weights, p.x0 if x0 is None else x0)
    u = p.squared(x)
    above = p.candidate & (u > p.gates)
    if not above.any():
        return Result(x, frozenset(), p.tls_cost(x), 0, weights)
    mu = float(np.min(p.gates[above] / (2.0 * u[above] - p.gates[above])))
    rounds = 0
    while rounds < MAX_ROUNDS:
        rounds += 1
        previous = weights
        weights = np.where(p.candidate, tls_weights(p.squared(x), p.gates, mu), 1.0)
        x = p.solve(weights, x)
        if _binary(weights) and _binary(previous) and np.array_equal(np.round(weights), np.round(previous)):
            break
        mu *= MU_STEP
    return Result(x, p.outliers(weights > 0.5), p.tls_cost(x), rounds, weights)


def brute_force(problem: Problem, x0: np.ndarray | None = None) -> Result:
    """The global TLS minimum over every inlier subset of the candidates (2^candidates solves)."""
    p = problem
    where = np.flatnonzero(p.candidate)
    start = p.x0 if x0 is None else x0
    best: Result | None = None
    for chosen in itertools.product((True, False), repeat=len(where)):
        inlier = np.ones(len(p.dims), dtype=bool)
        inlier[where] = chosen
        x = p.solve(inlier.astype(float), start)
        u = p.squared(x)
        cost = 0.5 * float(np.sum(u[inlier]) + np.sum(p.gates[~inlier]))
        if best is None or cost < best.cost:
            best = Result(x, p.outliers(inlier), cost)
    assert best is not None
    return best


# -- small graphs with known outliers ------------------------------------------------

SIDE = 3  # a square of 3 m sides, 1 m a step, turning left at each corner: 12 steps a loop
MOTION_NOISE = [0.05, 0.05, 0.02]
CLOSURE_NOISE = [0.05, 0.05, 0.02]
SIGHTING_NOISE = [0.05, 0.02]


@dataclass(frozen=True)
class Case:
    """A graph whose outliers are known by construction; ``prefixes``: after that many steps, the
    outliers then (a decision may change as later steps bring evidence)."""

    name: str
    header: dict[str, Any]
    steps: list[dict[str, Any]]
    outliers: frozenset[Key]
    prefixes: dict[int, frozenset[Key]] = field(default_factory=dict)


def _truth(loops: float) -> list[np.ndarray]:
    motions = ([[1.0, 0.0, 0.0]] * (SIDE - 1) + [[1.0, 0.0, math.pi / 2]]) * 4
    poses = [np.zeros(3)]
    for m in motions * math.ceil(loops):
        poses.append(compose(poses[-1], m))
    return poses[: int(loops * len(motions)) + 1]


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b, θ wrapped."""
    e = _between(a[None], b[None])[0]
    e[2] = math.remainder(e[2], 2.0 * math.pi)
    return e


def _steps(seed: int, loops: float, closures: list[tuple[int, int]], wrong: dict[tuple[int, int], list[float]],
           sightings: dict[int, list[tuple[str, np.ndarray]]] | None = None,
           wrong_sightings: dict[int, tuple[str, np.ndarray]] | None = None,
           motion_noise: list[float] = MOTION_NOISE) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Noisy steps along the square: true closures (j, k) measured with noise, ``wrong`` ones as
    given; sightings of true landmark positions, a wrong one naming ``id`` but measuring ``point``."""
    rng = np.random.default_rng(seed)
    truth = _truth(loops)
    steps: list[dict[str, Any]] = [{"measurements": [], "loop_closures": [], "motion": []} for _ in truth[:-1]]
    for k, step in enumerate(steps):
        step["motion"] = list(_relative(truth[k], truth[k + 1]) + rng.normal(0.0, motion_noise))
    for j, k in closures:
        steps[k]["loop_closures"].append([j, *(_relative(truth[j], truth[k]) + rng.normal(0.0, CLOSURE_NOISE))])
    for (j, k), measured in wrong.items():
        steps[k]["loop_closures"].append([j, *measured])

    def sighting(k: int, name: str, point: np.ndarray) -> list[Any]:
        local = _relative(truth[k], np.array([point[0], point[1], 0.0]))
        distance, bearing = math.hypot(local[0], local[1]), math.atan2(local[1], local[0])
        return [name, *(np.array([distance, bearing]) + rng.normal(0.0, SIGHTING_NOISE))]

    for k, seen in (sightings or {}).items():
        steps[k]["measurements"].extend(sighting(k, name, point) for name, point in seen)
    for k, (name, point) in (wrong_sightings or {}).items():
        steps[k]["measurements"].append(sighting(k, name, point))
    header = {"model": "se2", "initial_pose": [0.0, 0.0, 0.0], "prior_noise": [1e-3] * 3,
              "motion_noise": list(motion_noise), "loop_closure_noise": CLOSURE_NOISE,
              "measurement_noise": SIGHTING_NOISE}
    return header, steps


IDENTITY = [0.0, 0.0, 0.0]


def false_closure() -> Case:
    """Two loops; four true closures across them and one wrong: pose 20 (at (1, 3)) said to be at
    pose 2 (at (2, 0)), 3.2 m away."""
    header, steps = _steps(1, 2, [(0, 12), (3, 15), (6, 18), (9, 21)], {(2, 20): IDENTITY})
    return Case("false closure", header, steps, frozenset({(2, 20)}))


def grouped_outlier() -> Case:
    """Three consecutive wrong edges (1+i, 19+i) sharing one measurement (identity): they agree
    with each other and with the odometry, and the four true closures outvote them."""
    wrong = {(1 + i, 19 + i): IDENTITY for i in range(3)}
    header, steps = _steps(2, 2, [(0, 12), (4, 16), (6, 18), (11, 23)], wrong)
    return Case("grouped outlier", header, steps, frozenset(wrong))


def outliers_on_one_pose() -> Case:
    """Pose 20 carries its true closure (8, 20) and three wrong ones, each a different mistake."""
    wrong = {(2, 20): IDENTITY, (5, 20): [0.2, -0.1, 0.1], (10, 20): [-0.3, 0.2, -0.15]}
    header, steps = _steps(3, 2, [(2, 14), (5, 17), (8, 20)], wrong)
    return Case("every outlier on one pose", header, steps, frozenset(wrong))


def flips_with_evidence() -> Case:
    """A closure (2, 26) 1 m off the truth at step 26, two loops of loose odometry after pose 2:
    alone it bends them for less than its gate costs, so after 27 steps it is an inlier; the true
    closures (3, 27) .. (6, 30) then pin the loops together and it becomes an outlier."""
    header, steps = _steps(4, 2.75, [(j, j + 24) for j in range(3, 7)], {(2, 26): [1.0, 0.0, 0.0]},
                           motion_noise=[0.06, 0.06, 0.01])
    return Case("a decision that flips with evidence", header, steps, frozenset({(2, 26)}),
                {27: frozenset(), len(steps): frozenset({(2, 26)})})


def wrong_sighting() -> Case:
    """Two landmarks along the first side; at pose 8 a sighting of "b" is sent as "a"."""
    a, b = np.array([1.5, 1.0]), np.array([2.5, -1.0])
    header, steps = _steps(5, 1, [], {}, {1: [("a", a), ("b", b)], 3: [("a", a), ("b", b)], 5: [("a", a)]},
                           {8: ("a", b)})
    return Case("a wrong sighting", header, steps, frozenset({(8, "a")}))


CASES = (false_closure, grouped_outlier, outliers_on_one_pose, flips_with_evidence, wrong_sighting)
