"""The engine never raises on a step it validated, with ``tls`` on random graphs full of mistakes.

A step is committed before it is applied, so an exception in ``apply`` poisons a session (every replay
fails there). Seeded random SE(2) runs: a robot wanders among landmarks with noisy odometry and
sightings; true loop closures where it passes an old pose again; and mistakes of every kind the
outlier code treats apart: false closures alone and grouped (consecutive edges sharing one wrong
measurement, one a step), several on one pose, closures to pose 0, sightings given the id of a
landmark seen once (so that rejecting the one true sighting would leave the landmark free), a
wrong first sighting of a landmark followed by true ones, and tight or loose per-item sigmas.
Each step must be applied without an exception, leave a finite estimate, and answer its own outliers
as the whole list filtered (``outliers(step=k)``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings

SEEDS = range(16)
STEPS = 90
TLS = {"kernel": "tls", "probability": 0.99}


def _relative(a: np.ndarray, b: np.ndarray) -> list[float]:
    """a⁻¹ ∘ b of two poses (x, y, θ)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return [c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))]


def _sighting(rng: np.random.Generator, pose: np.ndarray, name: str, point: np.ndarray) -> list[Any]:
    local = _relative(pose, np.array([point[0], point[1], 0.0]))
    # a range must be positive: one drawn at or below 0 is sent as 1 mm, a landmark almost at the sensor
    return [name, max(math.hypot(local[0], local[1]) + rng.normal(0.0, 0.05), 1e-3),
            math.atan2(local[1], local[0]) + rng.normal(0.0, 0.02)]


def random_run(seed: int, steps: int = STEPS) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A header and ``steps`` steps with true and wrong factors, all drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    truth = [np.zeros(3)]
    for _ in range(steps):
        turn = rng.normal(0.0, 0.4) if rng.random() < 0.7 else rng.choice([-1.0, 1.0]) * math.pi / 2
        p = truth[-1]
        d = rng.uniform(0.3, 1.2)
        truth.append(np.array([p[0] + d * math.cos(p[2]), p[1] + d * math.sin(p[2]), p[2] + turn]))
    spread = 1.0 + 0.5 * math.sqrt(steps)
    landmarks = {f"l{i}": rng.uniform(-spread, spread, 2) for i in range(int(rng.integers(3, 30)))}
    seen: dict[str, int] = {}  # sightings so far per landmark
    motion_noise = [float(v) for v in rng.choice([0.02, 0.1, 0.3], 3)]
    out: list[dict[str, Any]] = []
    group: tuple[int, list[float], int] | None = None  # (j offset, measurement, edges left)
    for k in range(steps):
        pose = truth[k]
        step: dict[str, Any] = {"measurements": [], "loop_closures": [],
                                "motion": [v + rng.normal(0.0, s) for v, s in
                                           zip(_relative(truth[k], truth[k + 1]), motion_noise, strict=True)]}
        for name, point in landmarks.items():
            if math.hypot(*(point - pose[:2])) < 4.0 and rng.random() < 0.6:
                step["measurements"].append(_sighting(rng, pose, name, point))
                seen[name] = seen.get(name, 0) + 1
        once = [name for name, n in seen.items() if n == 1]
        if once and rng.random() < 0.15:  # a wrong id: a landmark seen once, measured where another is
            other = landmarks[str(rng.choice(list(landmarks)))]
            step["measurements"].append(_sighting(rng, pose, str(rng.choice(once)), other))
        if rng.random() < 0.03:  # a new landmark whose first sighting is wrong, then true ones
            name = f"w{k}"
            landmarks[name] = rng.uniform(-spread, spread, 2)
            step["measurements"].append([name, float(rng.uniform(0.5, 4.0)), float(rng.uniform(-math.pi, math.pi))])
        names = [m[0] for m in step["measurements"]]
        if len(set(names)) < len(names):  # one sighting of a landmark a step (the service's rule)
            step["measurements"] = list({m[0]: m for m in step["measurements"]}.values())
        for j in range(max(0, k - 10)):
            if math.hypot(*(truth[j][:2] - pose[:2])) < 1.0 and rng.random() < 0.5:
                step["loop_closures"].append([j, *(np.array(_relative(truth[j], pose)) + rng.normal(0.0, 0.02, 3))])
        if k >= 2 and rng.random() < 0.12:  # false closures, sometimes several on this pose, sometimes to pose 0
            for _ in range(int(rng.integers(1, 4))):
                j = 0 if rng.random() < 0.2 else int(rng.integers(0, k - 1))
                step["loop_closures"].append([j, *rng.normal(0.0, [0.3, 0.3, 0.2])])
        if group is None and k >= 12 and rng.random() < 0.05:
            group = (int(rng.integers(2, k - 1)), [float(v) for v in rng.normal(0.0, [0.3, 0.3, 0.2])],
                     int(rng.integers(3, 8)))
        if group is not None:  # a grouped mistake: (j + i, k + i), one edge a step, one measurement
            offset, measured, left = group
            step["loop_closures"].append([k - offset, *measured])
            group = (offset, measured, left - 1) if left > 1 else None
        if rng.random() < 0.1:  # per-item sigmas, tight or loose
            for c in step["loop_closures"]:
                c.extend(float(v) for v in rng.choice([0.005, 0.05, 1.0], 3))
        seen_closure: set[int] = set()  # one closure per earlier pose a step
        step["loop_closures"] = [c for c in step["loop_closures"]
                                 if not (c[0] in seen_closure or seen_closure.add(c[0]))]  # type: ignore[func-returns-value]
        out.append(step)
    header = {"model": "se2", "initial_pose": [0.0, 0.0, 0.0], "prior_noise": [1e-3] * 3,
              "motion_noise": motion_noise, "loop_closure_noise": [0.02, 0.02, 0.02],
              "measurement_noise": [0.05, 0.02], "robust": TLS}
    return header, out


@pytest.mark.parametrize("seed", SEEDS)
def test_tls_never_raises_on_a_validated_step(seed: int) -> None:
    header, steps = random_run(seed)
    settings = SE2Settings.parse(header)
    slam = SE2SLAM(settings)
    for k, raw in enumerate(steps):
        step = settings.parse_step(raw)  # validated, as the service does before it commits the step
        slam.apply(step)
        assert np.isfinite(slam.poses()).all(), f"seed {seed}, step {k}"
        points = np.array(list(slam.landmarks().values())).reshape(-1, 2)
        assert np.isfinite(points).all(), f"seed {seed}, step {k}"
        every = slam.outliers()
        assert slam.outliers(k) == {"loop_closures": [p for p in every["loop_closures"] if p[1] == k],
                                    "measurements": [p for p in every["measurements"] if p[0] == k]}
    assert slam.steps == len(steps)
