"""A session's map in the formats other tools read: TUM trajectories, g2o graphs, CSV.

Pure functions of a session's model (its settings), its estimate and the steps
it was sent; the route and ``slam-drive --export`` only choose the format.

- **TUM** (evo, the TUM RGB-D tools): one line per pose, ``t x y z qx qy qz qw``.
  Steps carry no time of their own, so pose k is stamped k. A heading θ is the
  rotation about z, q = (0, 0, sin θ/2, cos θ/2); the point model's poses have
  none, heading 0.
- **g2o**, as GTSAM's ``readG2o`` reads it (its 2-D dialect): the estimate as
  vertices (``VERTEX_SE2`` per pose, ``VERTEX_XY`` per landmark), then every
  constraint sent, as sent. A landmark's vertex id is the number of poses plus
  its place in the order of first sighting (g2o has one id space, and the
  service's ids are text). No comment lines: readG2o stops reading edges at one.

  - SE(2): ``EDGE_SE2 k k+1`` per motion and ``EDGE_SE2 j k`` per loop closure,
    the information diag(1/σx², 1/σy², 1/σθ²) from the step's sigmas or the
    session's; ``BR k l bearing range σbearing σrange`` per sighting. The prior
    on p_0 (``initial_pose``, ``prior_noise``) and a robust kernel have no line
    readG2o reads: they are the session's settings, not written.
  - point: the model is SE(2) with every heading 0 and known, so a motion is
    ``EDGE_SE2 k k+1 dx dy 0`` with information diag(w, w, w), w the weight the
    session gave it (1/noise for ``"seed"``, 1/σ² for ``"gaussian"``); any θ
    information gives the same x, y, since θ = 0 leaves every θ residual zero.
    A sighting is ``LANDMARK k l dx dy v 0 v`` (v = 1/w), the landmark at
    (dx, dy) in the frame of pose k: exactly what was sent. GTSAM turns it into
    a bearing-range factor whose noise is its own approximation
    (σrange = √v, σbearing = √(v/10)): load it with that in mind.

- **CSV**: ``kind,id,x,y,theta``, a row per pose (``pose``, k) then per
  landmark (``landmark``, its id as sent); theta is empty for landmarks and for
  the point model's poses.
"""

from __future__ import annotations

import csv as _csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import PurePath
from typing import Literal

import numpy as np

from .engine.point.settings import Step as PointStep
from .engine.se2.model import SE2Model
from .engine.se2.settings import SE2Settings, SE2Step

Format = Literal["tum", "g2o", "csv"]
FORMATS: dict[str, str] = {"tum": "text/plain", "g2o": "text/plain", "csv": "text/csv"}
SUFFIXES: dict[str, Format] = {".tum": "tum", ".txt": "tum", ".g2o": "g2o", ".csv": "csv"}


def _f(value: float) -> str:
    """The shortest text that reads back as the same float (``repr``)."""
    return repr(float(value))


def _line(tag: str, *values: object) -> str:
    return " ".join([tag, *(v if isinstance(v, str) else _f(v) if isinstance(v, float) else str(v) for v in values)])


def tum(poses: np.ndarray) -> str:
    """One ``k x y 0 0 0 sin(θ/2) cos(θ/2)`` line per pose (θ = 0 for the point model)."""
    lines = []
    for k, pose in enumerate(poses):
        theta = float(pose[2]) if len(pose) > 2 else 0.0
        lines.append(" ".join(_f(v) for v in (k, pose[0], pose[1], 0.0, 0.0, 0.0,
                                                math.sin(theta / 2.0), math.cos(theta / 2.0))))
    return "".join(line + "\n" for line in lines)


def csv(poses: np.ndarray, landmarks: Mapping[str, tuple[float, float]]) -> str:
    out = io.StringIO()
    writer = _csv.writer(out, lineterminator="\n")
    writer.writerow(["kind", "id", "x", "y", "theta"])
    for k, pose in enumerate(poses):
        writer.writerow(["pose", k, _f(pose[0]), _f(pose[1]), _f(pose[2]) if len(pose) > 2 else ""])
    for ident, (x, y) in landmarks.items():
        writer.writerow(["landmark", ident, _f(x), _f(y), ""])
    return out.getvalue()


def _information(sigmas: Sequence[float]) -> list[float]:
    """The upper triangle of diag(1/σ²), row by row, as g2o writes a 3x3 information matrix."""
    sx, sy, st = (1.0 / (s * s) for s in sigmas)
    return [sx, 0.0, 0.0, sy, 0.0, st]


def g2o(model: object, poses: np.ndarray, landmarks: Mapping[str, tuple[float, float]], steps: Sequence[object]) -> str:
    """The estimate as vertices, then every constraint of ``steps`` (see the module's docstring)."""
    number = {ident: len(poses) + i for i, ident in enumerate(landmarks)}
    lines = [_line("VERTEX_SE2", k, float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else 0.0)
             for k, p in enumerate(poses)]
    lines += [_line("VERTEX_XY", number[ident], float(x), float(y)) for ident, (x, y) in landmarks.items()]
    for k, step in enumerate(steps):
        if isinstance(model, SE2Model) and isinstance(step, SE2Step):
            lines += _se2_edges(model.settings, k, step, number)
        elif isinstance(step, PointStep):
            lines += _point_edges(k, step, number)
    return "".join(line + "\n" for line in lines)


def _se2_edges(settings: SE2Settings, k: int, step: SE2Step, number: Mapping[str, int]) -> list[str]:
    lines = [_line("EDGE_SE2", c.pose, k, c.dx, c.dy, c.dtheta, *_information(c.sigmas or settings.closure_noise))
             for c in step.loop_closures]
    for m in step.measurements:
        s_range, s_bearing = m.sigmas or settings.measurement_noise
        lines.append(_line("BR", k, number[str(m.landmark)], m.bearing, m.range, s_bearing, s_range))
    lines.append(_line("EDGE_SE2", k, k + 1, *step.motion, *_information(step.motion_noise or settings.motion_noise)))
    return lines


def _point_edges(k: int, step: PointStep, number: Mapping[str, int]) -> list[str]:
    lines = [_line("LANDMARK", k, number[str(m.landmark)], m.dx, m.dy, m.variance, 0.0, m.variance)
             for m in step.measurements]
    w = 1.0 / step.variance
    lines.append(_line("EDGE_SE2", k, k + 1, step.dx, step.dy, 0.0, w, 0.0, 0.0, w, 0.0, w))
    return lines


def render(
    fmt: Format, model: object, poses: np.ndarray, landmarks: Mapping[str, tuple[float, float]], steps: Sequence[object]
) -> str:
    """The map in ``fmt``; only g2o needs the model and the steps."""
    if fmt == "tum":
        return tum(poses)
    if fmt == "csv":
        return csv(poses, landmarks)
    return g2o(model, poses, landmarks, steps)


def format_of(path: str) -> Format:
    """The format a file's suffix names; ValueError naming the suffixes otherwise."""
    suffix = PurePath(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"--export {path}: the suffix names the format: {', '.join(SUFFIXES)}")
    return SUFFIXES[suffix]
