"""Data association: which known landmark, if any, each sighting of one step is.

Both models share it; a model only brings its measurement function (:class:`Linear`
for the point model, :class:`RangeBearing` for SE(2)). Everything is decided from the
estimate before the step: the robot pose x_r, the candidate landmarks l_1..l_n and
the joint covariance P of x = (x_r, l_1, ..., l_n).

**Linearization.** Sighting i of landmark j predicts h_j(x) with Jacobian H_j = ∂h_j/∂x
(rows d, columns the joint state). Its innovation ν_ij = z_i ⊖ h_j (⊖ wraps a bearing
to (-π, π]) has covariance S_ij = H_j P H_jᵀ + R_i.

**Individual compatibility.** (i, j) passes the gate when

    D²_ij = ν_ijᵀ S_ij⁻¹ ν_ij ≤ χ²_d(p),        p = 0.99 by default.

**Joint compatibility.** A hypothesis H = {(i, j_i)} (mutually exclusive: no landmark
twice) stacks its innovations ν_H and has S_H = H_H P H_Hᵀ + diag(R_i), whose
off-diagonal blocks H_j P H_j'ᵀ carry the correlation through the shared pose and
map. H is jointly compatible when D²_H = ν_Hᵀ S_H⁻¹ ν_H ≤ χ²_{d|H|}(p).

**JCBB** (Neira and Tardós, 2001) searches the interpretation tree, sighting by sighting,
each either paired with an individually compatible landmark not yet taken or left
unpaired, and keeps the hypothesis with the most pairings (ties: the smallest D²_H).
As in the paper a branch whose partial hypothesis (the pairings of sightings 0..i)
is not jointly compatible is cut, so the answer is the best hypothesis all of whose
prefixes are jointly compatible; a branch that cannot beat the best found (its
pairings plus the sightings left that have a candidate) is cut too. D²_H grows by
one term per pairing through an incremental Cholesky factor of S_H:

    S_H' = [[S_H, Bᵀ], [B, S_jj + R_i]],  L₂₁ = B L⁻ᵀ,  L₂₂ L₂₂ᵀ = S_jj + R_i - L₂₁ L₂₁ᵀ,
    y₂ = L₂₂⁻¹ (ν_ij - L₂₁ y),  D²_H' = D²_H + |y₂|²        (y = L⁻¹ ν_H)

so that an extension costs O(|H| d²), not a new factorization.

**New or aside.** A sighting left unpaired is a new landmark unless it lies too near a
known landmark to be a new one: D²_ij ≤ χ²_d(p_new) for some candidate j, p_new = 0.9999
by default (a looser gate than the pairing's). Such a sighting is ambiguous (it may be
that landmark, seen with the pose off, or a new one beside it): it is kept aside, used
for nothing, and reported, so that an ambiguous sighting never makes a duplicate
landmark. That holds too for a landmark another sighting of the step was paired with
(the sighting lost it by mutual exclusion): which of the two is the landmark is itself
uncertain, and the synthetic benchmark makes six times the duplicates when such a
sighting is made new instead. The price: a landmark first seen beside a known one, in
its gate, is made only once it is seen apart from it (or both first in one step).

**Unambiguous.** The best hypothesis H* can have a rival: another one with as many
pairings whose D²_H is nearly as small (two twins seen together, paired either way; a
sighting between two landmarks). A pairing of H* is made only when every rival that
pairs that sighting otherwise lies at least

    Δ = 2 ln(c / (1 - c))    beyond D²_H*,      c = 0.9 by default (Δ = 4.39),

that is, when H* is at least c/(1-c) times as likely as each such rival (the likelihood
ratio exp(-(D²_H' - D²_H*)/2), the determinants of S aside). Otherwise the sighting is
kept aside, like one near a known landmark: a wrong pairing corrupts a landmark, and a
corrupted twin makes every later sighting of the pair a coin's toss (on the benchmark's
synthetic worlds it cuts false pairings by a third to a half, on every seed tried:
docs/association.md). The
rivals are found by a second search over the same tree, bounded by (|H*|, D²_H* + Δ),
that marks the sightings each hypothesis within the bound pairs otherwise (and stops once
every pairing of H* is contested) instead of keeping the best. c ≤ 0.5
turns the rule off (Δ ≤ 0: no rival can be within it).

The search is deterministic: sightings in the caller's order, each one's candidates
by increasing D²_ij (ties by index), strict improvement only; no randomness.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol, TypeVar

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import chi2

GATE_PROBABILITY = 0.99  # a pairing's gate, χ²_d(p)
NEW_PROBABILITY = 0.9999  # a new landmark lies beyond χ²_d(p_new) of every known one
CONFIDENCE = 0.9  # a pairing is made when its hypothesis is c/(1-c) times as likely as any rival
MAX_NODES = 200_000  # nodes of the interpretation tree searched at most; then the best found


@lru_cache(maxsize=256)
def gate(dimension: int, probability: float = GATE_PROBABILITY) -> float:
    """χ²_dimension(probability): the squared Mahalanobis distance a Gaussian innovation stays within."""
    return float(chi2.ppf(probability, dimension))


def mahalanobis2(innovation: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """νᵀ S⁻¹ ν for (..., d) innovations and (..., d, d) covariances, by a batched solve."""
    solved = np.linalg.solve(covariance, innovation[..., None])[..., 0]
    return np.einsum("...i,...i->...", innovation, solved)


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-π, π]."""
    wrapped = np.remainder(angle + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


class MeasurementModel(Protocol):
    """What a sighting says about the robot pose and a landmark: h(x_r, l) and its Jacobians."""

    pose_dim: int  # 2 for a point, 3 for (x, y, θ)
    dim: int  # of a sighting

    def predict(self, pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h (n, d), ∂h/∂x_r (n, d, pose_dim) and ∂h/∂l (n, d, 2) for landmarks (n, 2)."""

    def innovation(self, z: np.ndarray, h: np.ndarray) -> np.ndarray:
        """z ⊖ h, broadcasting over leading axes."""

    def place(self, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Where sightings z (m, d) put their landmarks (m, 2): h⁻¹."""

    def reach(self, z: np.ndarray, noise: np.ndarray, pose_covariance: np.ndarray) -> np.ndarray:
        """Per sighting, a bound on the std. dev. of ``place`` in the world (m,): noise and pose."""


def _largest_sd(covariance: np.ndarray) -> np.ndarray:
    """√λ_max of (..., k, k) covariances."""
    return np.sqrt(np.maximum(np.linalg.eigvalsh(covariance)[..., -1], 0.0))


class Linear:
    """The point model: h(p, l) = l - p = (dx, dy); ∂h/∂p = -I, ∂h/∂l = I (exact: h is linear)."""

    pose_dim = 2
    dim = 2

    def predict(self, pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(landmarks)
        eye = np.broadcast_to(np.eye(2), (n, 2, 2))
        return landmarks - pose[:2], -eye, eye

    def innovation(self, z: np.ndarray, h: np.ndarray) -> np.ndarray:
        return z - h

    def place(self, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
        return pose[:2] + z

    def reach(self, z: np.ndarray, noise: np.ndarray, pose_covariance: np.ndarray) -> np.ndarray:
        return _largest_sd(noise) + _largest_sd(pose_covariance)


class RangeBearing:
    """SE(2)'s sighting from pose (t, θ) of l: with δ = l - t, q = |δ|²,

        h = (√q, wrap(atan2(δ_y, δ_x) - θ)),
        ∂r/∂t = -δᵀ/√q,   ∂r/∂l = δᵀ/√q,   ∂r/∂θ = 0,
        ∂b/∂t = (δ_y, -δ_x)/q,   ∂b/∂l = (-δ_y, δ_x)/q,   ∂b/∂θ = -1.

    The bearing's innovation is wrapped: a landmark behind the robot, seen at +π - ε
    and predicted at -π + ε, is 2ε off, not 2π - 2ε.
    """

    pose_dim = 3
    dim = 2

    def predict(self, pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = landmarks - pose[:2]
        q = np.einsum("ij,ij->i", d, d)
        r = np.sqrt(q)
        h = np.stack([r, wrap(np.arctan2(d[:, 1], d[:, 0]) - pose[2])], axis=1)
        dl = np.empty((len(d), 2, 2))
        dl[:, 0] = d / r[:, None]
        dl[:, 1, 0], dl[:, 1, 1] = -d[:, 1] / q, d[:, 0] / q
        dp = np.zeros((len(d), 2, 3))
        dp[:, :, :2] = -dl
        dp[:, 1, 2] = -1.0
        return h, dp, dl

    def innovation(self, z: np.ndarray, h: np.ndarray) -> np.ndarray:
        nu = z - h
        return np.stack([nu[..., 0], wrap(nu[..., 1])], axis=-1)

    def place(self, pose: np.ndarray, z: np.ndarray) -> np.ndarray:
        angle = pose[2] + z[:, 1]
        return pose[:2] + z[:, :1] * np.stack([np.cos(angle), np.sin(angle)], axis=1)

    def reach(self, z: np.ndarray, noise: np.ndarray, pose_covariance: np.ndarray) -> np.ndarray:
        # along the ray σ_r, across it r (σ_b + σ_θ), and the pose's own position
        r = z[:, 0]
        across = r * (np.sqrt(noise[:, 1, 1]) + math.sqrt(max(pose_covariance[2, 2], 0.0)))
        return np.sqrt(noise[:, 0, 0]) + across + _largest_sd(pose_covariance[:2, :2])


LINEAR = Linear()  # the point model's (stateless)

T = TypeVar("T")  # a landmark id
T_co = TypeVar("T_co", covariant=True)


class Indexed(Protocol[T_co]):
    """What a decision reads of the known landmarks' ids: how many, and the one at a position (so that a
    model need not build the list of every id to answer a few)."""

    def __len__(self) -> int: ...

    def __getitem__(self, position: int) -> T_co: ...


def as_given(landmarks: Sequence[T], aside: Sequence[int]) -> list[T | None]:
    """Per sighting as sent, in order, the landmark it was given: a decided step's ``landmarks`` (the
    sightings used) with None put back at the indices kept ``aside`` (ascending)."""
    given: list[T | None] = list(landmarks)
    for i in aside:  # ascending: each goes back where it was sent
        given.insert(i, None)
    return given


def candidates(
    model: MeasurementModel,
    pose: np.ndarray,
    pose_covariance: np.ndarray,
    landmarks: np.ndarray,
    landmark_sd: np.ndarray,
    z: np.ndarray,
    noise: np.ndarray,
    probability: float = NEW_PROBABILITY,
    slack: float = 2.0,
) -> np.ndarray:
    """Indices (ascending) of the landmarks (L, 2) that could pass a sighting's gate at ``probability``.

    A cheap Euclidean bound, so that the joint covariance the caller builds, and the
    search, grow with the landmarks near the sightings rather than with the map: j is
    a candidate for sighting i when

        |place(z_i) - l_j| ≤ slack · √χ²_2(p) · (reach_i + σ_j)

    with σ_j the largest std. dev. of l_j's marginal (``landmark_sd``). For the point
    model this is a true bound with slack 1 (the innovation is place(z_i) - l_j and its
    std. dev. along any direction is at most reach_i + σ_j); for range-bearing it holds
    to first order, and ``slack`` covers the rest.
    """
    if len(landmarks) == 0 or len(z) == 0:
        return np.empty(0, dtype=np.intp)
    points = model.place(pose, z)
    radius = slack * math.sqrt(gate(2, probability)) * (model.reach(z, noise, pose_covariance)[:, None]
                                                        + landmark_sd[None, :])
    d2 = ((points[:, None, :] - landmarks[None, :, :]) ** 2).sum(axis=2)
    return np.flatnonzero((d2 <= radius * radius).any(axis=0))


class SpatialIndex:
    """Points p_j (L, 2), each with a spread s_j ≥ 0, binned so that a query finds, for centres x_i with
    radii r_i and a factor g, every j with |x_i - p_j| ≤ r_i + g s_j for some i, at a cost that grows with
    the points near the centres, not with L.

    The points are split into classes by spread (s_j ≤ U_q, U_q = base 2^q), each a grid of square cells of
    side h_q = max(4 U_q, ``cell``), sorted by cell. A query scans, per class, the cells within r_i + g U_q
    of x_i (a range of rows per cell column, by binary search): it answers a superset of the points asked
    for (those in the cells scanned), which the caller filters exactly.
    """

    def __init__(self, points: np.ndarray, spread: np.ndarray, cell: float) -> None:
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        spread = np.maximum(np.asarray(spread, dtype=float), 0.0)
        self.size = len(points)
        base = max(float(spread[spread > 0].min()) if (spread > 0).any() else 1.0, 1e-9)
        klass = np.ceil(np.log2(np.maximum(spread / base, 1.0))).astype(int)
        self.classes: list[tuple[float, float, np.ndarray, np.ndarray, tuple[int, int, int, int]]] = []
        for q in np.unique(klass).tolist():
            members = np.flatnonzero(klass == q)
            upper = base * 2.0 ** q
            side = max(4.0 * upper, cell, 1e-9)
            xy = np.floor(points[members] / side).astype(np.int64)
            low = xy.min(axis=0)
            high = xy.max(axis=0)
            width = int(high[1] - low[1]) + 1
            keys = (xy[:, 0] - low[0]) * width + (xy[:, 1] - low[1])
            order = np.argsort(keys, kind="stable")
            self.classes.append((upper, side, keys[order], members[order],
                                 (int(low[0]), int(low[1]), int(high[0]), int(high[1]))))

    def near(self, centres: np.ndarray, radii: np.ndarray, factor: float) -> np.ndarray:
        """Indices (ascending, into the points) of a superset of {j : |x_i - p_j| ≤ r_i + factor s_j, some i}."""
        found: list[np.ndarray] = []
        for upper, side, keys, members, (x0, y0, x1, y1) in self.classes:
            width = y1 - y0 + 1
            for (x, y), r in zip(np.asarray(centres, dtype=float).reshape(-1, 2).tolist(),
                                 np.asarray(radii, dtype=float).tolist(), strict=True):
                reach = r + factor * upper
                lo_x, hi_x = max(math.floor((x - reach) / side), x0), min(math.floor((x + reach) / side), x1)
                lo_y, hi_y = max(math.floor((y - reach) / side), y0), min(math.floor((y + reach) / side), y1)
                if lo_x > hi_x or lo_y > hi_y:
                    continue
                if (hi_x - lo_x + 1) * (hi_y - lo_y + 1) >= len(members):  # as many cells as points: all
                    found.append(members)
                    continue
                for cx in range(lo_x - x0, hi_x - x0 + 1):
                    start, stop = np.searchsorted(keys, [cx * width + lo_y - y0, cx * width + hi_y - y0 + 1])
                    found.append(members[start:stop])
        return np.unique(np.concatenate(found)) if found else np.empty(0, dtype=np.intp)


@dataclass(frozen=True)
class Linearized:
    """One step's association problem after linearization.

    ``innovation`` (m, n, d): ν_ij = z_i ⊖ h_j; ``predicted`` (n d, n d): H P Hᵀ, the
    covariance of the stacked predictions (block j, j' = H_j P H_j'ᵀ); ``noise`` (m, d, d): R_i.
    """

    innovation: np.ndarray
    predicted: np.ndarray
    noise: np.ndarray

    @classmethod
    def build(
        cls,
        model: MeasurementModel,
        pose: np.ndarray,
        landmarks: np.ndarray,
        covariance: np.ndarray,
        z: np.ndarray,
        noise: np.ndarray,
    ) -> Linearized:
        """Sightings z (m, d) with noise R (m, d, d) against candidates l_1..l_n (n, 2), from the joint
        state x = (x_r, l_1, ..., l_n) with covariance P (``covariance``), in that order."""
        pose, covariance = np.asarray(pose, dtype=float), np.asarray(covariance, dtype=float)
        z = np.asarray(z, dtype=float).reshape(-1, model.dim)
        noise = np.asarray(noise, dtype=float).reshape(len(z), model.dim, model.dim)
        landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        n, d, r = len(landmarks), model.dim, model.pose_dim
        if covariance.shape != (r + 2 * n, r + 2 * n):
            raise ValueError(f"covariance must be {r + 2 * n}x{r + 2 * n} (pose then {n} landmarks), "
                             f"got {covariance.shape}")
        h, dp, dl = model.predict(pose, landmarks)
        # H P Hᵀ block by block, H_j = [∂h/∂x_r, 0, .., ∂h/∂l_j, .., 0]: O(n² d²), no dense H
        c = covariance
        pp, pl = c[:r, :r], c[:r, r:].reshape(r, n, 2)
        ll = c[r:, r:].reshape(n, 2, n, 2)
        a = np.einsum("jdr,rs,kes->jdke", dp, pp, dp)
        b = np.einsum("jdr,rkf,kef->jdke", dp, pl, dl)
        e = np.einsum("jdf,jfkg,keg->jdke", dl, ll, dl)
        predicted = (a + b + b.transpose(2, 3, 0, 1) + e).reshape(n * d, n * d)
        return cls(model.innovation(z[:, None, :], h[None, :, :]), predicted, noise)

    @property
    def shape(self) -> tuple[int, int, int]:
        m, n, d = self.innovation.shape
        return m, n, d

    def block(self, j: int, k: int) -> np.ndarray:
        d = self.shape[2]
        return self.predicted[j * d:(j + 1) * d, k * d:(k + 1) * d]

    def individual(self) -> np.ndarray:
        """D²_ij (m, n): each pairing's squared Mahalanobis distance."""
        _, n, d = self.shape
        own = np.stack([self.block(j, j) for j in range(n)]) if n else np.empty((0, d, d))
        return mahalanobis2(self.innovation, own[None, :, :, :] + self.noise[:, None, :, :])

    def joint(self, pairs: Sequence[tuple[int, int]]) -> float:
        """D²_H of a hypothesis given as (sighting, landmark) pairs, by one dense solve."""
        if not pairs:
            return 0.0
        d = self.shape[2]
        nu = np.concatenate([self.innovation[i, j] for i, j in pairs])
        s = np.block([[self.block(j, k) for _, k in pairs] for _, j in pairs])
        for a, (i, _) in enumerate(pairs):
            s[a * d:(a + 1) * d, a * d:(a + 1) * d] += self.noise[i]
        return float(nu @ cho_solve(cho_factor(s), nu))


@dataclass(frozen=True)
class Hypothesis:
    """Per sighting the landmark (index among the candidates) it is paired with, or None; and D²_H."""

    pairs: tuple[int | None, ...]
    distance: float

    @property
    def pairings(self) -> int:
        return sum(j is not None for j in self.pairs)


class _Search:
    """JCBB's depth-first search, with the incremental Cholesky factor of S_H along the path."""

    def __init__(self, problem: Linearized, compatible: list[list[int]], probability: float, max_nodes: int,
                 rivals_of: tuple[dict[int, int], float] | None = None):
        """``rivals_of`` (H* as {sighting: landmark}, a bound on D²): instead of searching for the best, mark
        in ``contested`` each sighting of H* that a hypothesis with as many pairings and a smaller D²_H pairs
        otherwise."""
        self.problem, self.compatible, self.probability = problem, compatible, probability
        m, _, d = problem.shape
        self.d = d
        # sightings at or after i that have a candidate: the most pairings a branch at i can still add
        self.left = np.concatenate([np.cumsum([bool(c) for c in compatible][::-1])[::-1], [0]]).astype(int)
        self.chol = np.zeros((m * d, m * d))  # L of S_H, leading |H| d rows
        self.white = np.zeros(m * d)  # y = L⁻¹ ν_H
        self.path: list[tuple[int, int]] = []
        self.rows: list[int] = []  # rows of H P Hᵀ of the landmarks on the path
        self.taken: set[int] = set()
        self.best: tuple[tuple[int, int], ...] = ()
        self.chosen = None if rivals_of is None else rivals_of[0]
        self.best_count, self.best_distance = (0, math.inf) if rivals_of is None else (len(rivals_of[0]), rivals_of[1])
        self.contested: set[int] = set()
        self.nodes, self.max_nodes = 0, max_nodes

    def extend(self, i: int, j: int, distance: float) -> float | None:
        """D²_H of the path plus (i, j), the factor extended in place; None if not jointly compatible."""
        p, d = self.problem, self.d
        k = len(self.path) * d
        own = p.block(j, j) + p.noise[i]
        nu = p.innovation[i, j]
        if k:
            cross = p.predicted[j * d:(j + 1) * d, self.rows]  # B, d x k
            # L₂₁ = B L⁻ᵀ; numpy's solve: scipy's triangular one costs more in checks than it saves here
            low = np.linalg.solve(self.chol[:k, :k], cross.T).T
            own = own - low @ low.T
            nu = nu - low @ self.white[:k]
        else:
            low = np.empty((d, 0))
        try:
            corner = np.linalg.cholesky(own)
        except np.linalg.LinAlgError:  # S_H' not positive definite: numerically degenerate, no pairing
            return None
        y = np.linalg.solve(corner, nu)
        total = distance + float(y @ y)
        if total > gate(d * (len(self.path) + 1), self.probability):
            return None
        self.chol[k:k + d, :k] = low
        self.chol[k:k + d, k:k + d] = corner
        self.white[k:k + d] = y
        return total

    def run(self, i: int, distance: float) -> None:
        self.nodes += 1
        pairings = len(self.path)
        reach = pairings + int(self.left[i])
        best = self.best_count
        if self.nodes > self.max_nodes or reach < best or (reach == best and distance >= self.best_distance):
            return
        m = self.problem.shape[0]
        if i == m or self.left[i] == 0:
            if self.chosen is not None:  # a rival: within the bound, by the cut above
                path = dict(self.path)
                self.contested.update(s for s, j in self.chosen.items() if path.get(s) != j)
                if len(self.contested) == len(self.chosen):
                    self.nodes = self.max_nodes  # nothing left to learn: the next node stops
            elif pairings > best or distance < self.best_distance:
                self.best, self.best_count, self.best_distance = tuple(self.path), pairings, distance
            return
        for j in self.compatible[i]:
            if j in self.taken:
                continue
            total = self.extend(i, j, distance)
            if total is None:
                continue
            self.path.append((i, j))
            self.rows.extend(range(j * self.d, (j + 1) * self.d))
            self.taken.add(j)
            self.run(i + 1, total)
            self.path.pop()
            del self.rows[-self.d:]
            self.taken.discard(j)
        self.run(i + 1, distance)  # sighting i unpaired


def margin(confidence: float) -> float:
    """Δ = 2 ln(c / (1 - c)): how far beyond D²_H* a rival must lie for H*'s pairings to be made."""
    return 2.0 * math.log(confidence / (1.0 - confidence))


def jcbb(
    problem: Linearized,
    probability: float = GATE_PROBABILITY,
    max_nodes: int = MAX_NODES,
    individual: np.ndarray | None = None,
    confidence: float = CONFIDENCE,
) -> Hypothesis:
    """The largest jointly compatible, mutually exclusive hypothesis (ties: the smallest D²_H), less
    the pairings a rival contests (another hypothesis with as many pairings within ``margin(confidence)``
    of its D²_H that pairs the sighting otherwise): those sightings are left unpaired.

    ``max_nodes`` bounds each search (the tree is exponential in the worst case): past it the best
    hypothesis found so far is answered, and the rivals found so far contest, deterministically.
    """
    m, _, d = problem.shape
    d2 = problem.individual() if individual is None else individual
    limit = gate(d, probability)
    compatible = []
    for i in range(m):
        js = np.flatnonzero(d2[i] <= limit)
        compatible.append([int(j) for j in js[np.argsort(d2[i, js], kind="stable")]])
    search = _Search(problem, compatible, probability, max_nodes)
    search.run(0, 0.0)
    chosen = dict(search.best)
    delta = margin(confidence)
    if chosen and delta > 0:
        rivals = _Search(problem, compatible, probability, max_nodes, (chosen, search.best_distance + delta))
        rivals.run(0, 0.0)
        contested = rivals.contested
        if contested:
            chosen = {i: j for i, j in chosen.items() if i not in contested}
            return Hypothesis(tuple(chosen.get(i) for i in range(m)), problem.joint(list(chosen.items())))
    return Hypothesis(tuple(chosen.get(i) for i in range(m)), search.best_distance)


def nearest_neighbour(problem: Linearized, probability: float = GATE_PROBABILITY,
                      individual: np.ndarray | None = None) -> Hypothesis:
    """The peer without joint compatibility: pairings by increasing D²_ij within the same gate,
    greedily, each sighting and each landmark at most once."""
    m, n, d = problem.shape
    d2 = problem.individual() if individual is None else individual
    order = np.argsort(d2, axis=None, kind="stable")
    pairs: list[int | None] = [None] * m
    taken: set[int] = set()
    limit = gate(d, probability)
    for flat in order:
        i, j = divmod(int(flat), n)
        if d2[i, j] > limit:
            break
        if pairs[i] is None and j not in taken:
            pairs[i] = j
            taken.add(j)
    chosen = [(i, j) for i, j in enumerate(pairs) if j is not None]
    return Hypothesis(tuple(pairs), problem.joint(chosen))


def aside(hypothesis: Hypothesis, individual: np.ndarray, dimension: int,
          probability: float = NEW_PROBABILITY) -> tuple[bool, ...]:
    """Per sighting: unpaired, yet within χ²_d(p_new) of a known landmark (``individual``: D²_ij, (m, n))."""
    limit = gate(dimension, probability)
    near = [bool((row <= limit).any()) for row in individual]
    return tuple(near[i] and j is None for i, j in enumerate(hypothesis.pairs))


@dataclass(frozen=True)
class Decision:
    """A step's association: per sighting the candidate it is (index) or None; whether kept aside."""

    pairs: tuple[int | None, ...]
    aside: tuple[bool, ...]
    distance: float  # D²_H of the pairings

    @property
    def new(self) -> tuple[bool, ...]:
        """Per sighting: a new landmark."""
        return tuple(j is None and not a for j, a in zip(self.pairs, self.aside, strict=True))


def associate(
    problem: Linearized,
    probability: float = GATE_PROBABILITY,
    new_probability: float = NEW_PROBABILITY,
    joint: bool = True,
    taken: Sequence[int] = (),
    confidence: float = CONFIDENCE,
) -> Decision:
    """Decide a step's sightings against its candidate landmarks (``Linearized.build``).

    ``joint=False`` is the nearest-neighbour peer (same gates, no joint compatibility).
    ``taken``: candidates another sighting of the step names (mutual exclusion): never paired,
    yet a sighting near one is kept aside like one near a candidate a pairing took. ``confidence``:
    JCBB's rivals (:func:`margin`); a contested sighting is kept aside.
    """
    if not 0.0 < probability <= new_probability < 1.0:
        raise ValueError(f"probabilities must satisfy 0 < probability ({probability}) <= new_probability "
                         f"({new_probability}) < 1")
    d2 = problem.individual()
    free = d2.copy()
    free[:, list(taken)] = math.inf
    hypothesis = (jcbb(problem, probability, individual=free, confidence=confidence) if joint
                  else nearest_neighbour(problem, probability, individual=free))
    return Decision(hypothesis.pairs, aside(hypothesis, d2, problem.shape[2], new_probability), hypothesis.distance)


def identify(
    model: MeasurementModel,
    pose: np.ndarray,
    pose_covariance: np.ndarray,
    known: Indexed[str],
    means: np.ndarray,
    sd: np.ndarray,
    z: np.ndarray,
    noise: np.ndarray,
    new: Sequence[str],
    joint_covariance: Callable[[np.ndarray], np.ndarray],
    named: Collection[str] = (),
    probability: float = GATE_PROBABILITY,
    new_probability: float = NEW_PROBABILITY,
    slack: float = 0.0,
    joint: bool = True,
    confidence: float = CONFIDENCE,
) -> list[str | None]:
    """A step's sightings z (m, d) without ids, decided from the estimate before the step: per sighting
    the known landmark it is, None (kept aside), or ``new[i]`` (a new landmark).

    ``known``: the landmarks' ids in the order of first sighting, with their ``means`` (L, 2) and a
    bound ``sd`` (L,) above each one's largest marginal σ, the candidates :func:`gated` (``slack`` 0)
    or :func:`candidates` with that ``slack``; ``joint_covariance(at)`` the covariance of (x_r, the
    landmarks at positions ``at`` of ``known``), read only for the candidates, so that the decision
    grows with the landmarks near the sightings. ``named``: landmarks another sighting of the step
    names (mutual exclusion: never paired, yet counted for the aside rule). ``joint=False``: nearest
    neighbour; ``confidence``: JCBB's rivals (:func:`margin`).
    """
    if not len(known) or not len(z):
        return list(new)
    at = (candidates(model, pose, pose_covariance, means, sd, z, noise, new_probability, slack) if slack
          else gated(model, pose, pose_covariance, means, sd, z, noise, new_probability))
    chosen = [known[c] for c in at.tolist()]
    if not chosen:
        return list(new)
    problem = Linearized.build(model, pose, means[at], joint_covariance(at), z, noise)
    taken = [c for c, j in enumerate(chosen) if j in named]
    decision = associate(problem, probability, new_probability, joint, taken, confidence)
    return [made if j is None and not kept else None if j is None else chosen[j]
            for j, kept, made in zip(decision.pairs, decision.aside, new, strict=True)]


def gated(
    model: MeasurementModel,
    pose: np.ndarray,
    pose_covariance: np.ndarray,
    landmarks: np.ndarray,
    landmark_sd: np.ndarray,
    z: np.ndarray,
    noise: np.ndarray,
    probability: float = NEW_PROBABILITY,
) -> np.ndarray:
    """Indices (ascending) of the landmarks (L, 2) that could pass a sighting's gate at ``probability``:
    the gate itself, with S_ij bounded above without the joint covariance. With P_rr the pose's
    covariance and σ_j above l_j's largest marginal σ, whatever the cross-covariance P_rj,

        S_ij = H_r P_rr H_rᵀ + H_r P_rj H_jᵀ + H_j P_jr H_rᵀ + H_j P_jj H_jᵀ + R_i
             ⪯ 2 H_r P_rr H_rᵀ + 2 σ_j² H_j H_jᵀ + R_i = S'_ij        (Cov(a + b) ⪯ 2 Cov a + 2 Cov b)

    so D²_ij ≥ ν_ijᵀ S'_ij⁻¹ ν_ij, and a landmark beyond the gate with S' is beyond it with S: the
    candidates are exactly the ones the decision can use, at the same linearization. The 2x2 solves are
    made only for the landmarks that pass the gate's first coordinate alone, ν₀² ≤ χ² S'₀₀ (for any
    S ≻ 0, νᵀ S⁻¹ ν ≥ ν₀² / S₀₀ by Cauchy-Schwarz: a range for range-bearing, x for the point
    model): O(m L) subtractions and comparisons over the map, vectorized, from the means and σ bounds only.
    """
    if len(landmarks) == 0 or len(z) == 0:
        return np.empty(0, dtype=np.intp)
    h, dp, dl = model.predict(pose, landmarks)
    nu = model.innovation(z[:, None, :], h[None, :, :])
    limit = gate(model.dim, probability)
    variance = landmark_sd**2
    first = 2.0 * (np.einsum("jr,rs,js->j", dp[:, 0], pose_covariance, dp[:, 0])
                   + variance * np.einsum("jf,jf->j", dl[:, 0], dl[:, 0]))
    maybe = np.flatnonzero((nu[..., 0] ** 2 <= limit * (first[None, :] + noise[:, None, 0, 0])).any(axis=0))
    dp, dl = dp[maybe], dl[maybe]
    bound = 2.0 * (np.einsum("jdr,rs,jes->jde", dp, pose_covariance, dp)
                   + variance[maybe][:, None, None] * np.einsum("jdf,jef->jde", dl, dl))
    d2 = mahalanobis2(nu[:, maybe], bound[None, :, :, :] + noise[:, None, :, :])
    return maybe[(d2 <= limit).any(axis=0)]
