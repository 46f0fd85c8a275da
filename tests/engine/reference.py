"""Independent references: the notebook's Graph SLAM, written out plainly.

Nothing here imports the engine. Each constraint adds its weight to Ω at its
two variables (``landmark - pose = d``, ``pose_{t+1} - pose_t = d``), the first
pose is pinned to ``start`` with weight 1, and μ = Ω⁻¹ξ, per axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def weight(noise: float, noise_model: str) -> float:
    return 1.0 / noise if noise_model == "seed" else 1.0 / noise**2


def triplets(data: Any, start: Any, motion_noise: Any, measurement_noise: Any, noise_model: str="seed"
) -> tuple[list[int], list[int], list[float], np.ndarray, list[str]]:
    """Ω's entries and ξ for ``data`` = [[measurements, motion(, motion_noise)], ...].

    Variables: poses 0..N-1, then landmarks in order of first sighting. Returns
    (rows, cols, vals, xi (n, 2), landmark ids in that order).
    """
    n_poses = len(data) + 1
    ids: dict[str, Any] = {}
    for measurements, *_ in data:
        for m in measurements:
            ids.setdefault(m[0], len(ids))
    rows, cols, vals = [0], [0], [1.0]
    xi = np.zeros((n_poses + len(ids), 2))
    xi[0] = start

    def constrain(a: Any, b: Any, d: Any, w: float) -> None:  # b - a = d with weight w
        rows.extend((a, b, a, b))
        cols.extend((a, b, b, a))
        vals.extend((w, w, -w, -w))
        xi[a] -= np.multiply(w, d)
        xi[b] += np.multiply(w, d)

    for t, (measurements, motion, *own) in enumerate(data):
        for m in measurements:
            noise = m[3] if len(m) == 4 else measurement_noise
            constrain(t, n_poses + ids[m[0]], (m[1], m[2]), weight(noise, noise_model))
        noise = own[0] if own and own[0] is not None else motion_noise
        constrain(t, t + 1, motion, weight(noise, noise_model))
    return rows, cols, vals, xi, list(ids)


def dense_solve(data: Any, start: Any, motion_noise: Any, measurement_noise: Any, noise_model: str="seed"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The notebook's way: a dense Ω, interleaved x0, y0, x1, ..., and a dense inverse."""
    rows, cols, vals, xi, ids = triplets(data, start, motion_noise, measurement_noise, noise_model)
    n = len(xi)
    omega = np.zeros((2 * n, 2 * n))
    for r, c, v in zip(rows, cols, vals, strict=False):
        omega[2 * r, 2 * c] += v
        omega[2 * r + 1, 2 * c + 1] += v
    mu = np.linalg.inv(omega) @ xi.ravel()
    return mu, omega, xi.ravel(), ids


def sparse_solve(data: Any, start: Any, motion_noise: Any, measurement_noise: Any, noise_model: str="seed"
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A sparse direct batch solve of the same system (one matrix, two right-hand sides)."""
    rows, cols, vals, xi, ids = triplets(data, start, motion_noise, measurement_noise, noise_model)
    n = len(xi)
    omega = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
    lu = spla.splu(omega)
    mu = lu.solve(xi)
    mu += lu.solve(xi - omega @ mu)  # one step of iterative refinement: Ω is ill-conditioned on long runs
    n_poses = len(data) + 1
    return mu[:n_poses], dict(zip(ids, mu[n_poses:], strict=False))
