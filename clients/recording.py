"""Recorded runs for ``slam-drive --replay``: the notebook's ``data`` list, JSON lines
(either model: ``data/`` in the repository), or a pose-graph text file (:mod:`clients.formats`).

Either way a run becomes a list of step bodies as the service takes them
(``{"measurements": [...], "motion": [dx, dy]}``, for SE(2) also
``"loop_closures"``; without ``seq``), plus the session settings the file
carries, if any.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import formats
from .formats import RecordingError

StepBody = dict[str, Any]


@dataclass(frozen=True)
class Recording:
    steps: list[StepBody]
    # Settings for POST /sessions from the file's header; empty for a bare data list.
    settings: dict[str, Any] = field(default_factory=dict)
    name: str | None = None
    notes: tuple[str, ...] = ()  # what reading the file had to decide, for the user to see
    where: tuple[str, ...] = ()  # each step's place in the file ("file:line"), for an error to name


def steps_from_data(data: list[Any]) -> list[StepBody]:
    """The notebook's ``[[measurements, [dx, dy]], ...]`` as step bodies."""
    steps = []
    for i, entry in enumerate(data):
        if not isinstance(entry, list) or len(entry) != 2:
            raise RecordingError(f"data[{i}] must be [measurements, [dx, dy]], got {entry!r:.80}")
        measurements, motion = entry
        steps.append({"measurements": measurements, "motion": motion})
    return steps


SE2_SETTINGS = ("model", "initial_pose", "motion_noise", "measurement_noise", "loop_closure_noise",
                "prior_noise", "robust", "world_size")


def _header_settings(header: dict[str, Any]) -> dict[str, Any]:
    """The header's session settings. For the point model its noises are standard
    deviations, hence the gaussian noise model."""
    if header.get("model") == "se2":
        return {key: header[key] for key in SE2_SETTINGS if key in header}
    settings: dict[str, Any] = {"noise_model": "gaussian"}
    for key in ("motion_noise", "measurement_noise", "initial_pose", "world_size"):
        if key in header:
            settings[key] = header[key]
    return settings


def _load_lines(text: str, path: Path) -> Recording:
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
    records = []
    for n, line in lines:
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{path}:{n}: not JSON ({exc.msg})") from None
    header, body = records[0], records[1:]
    if not isinstance(header, dict) or "motion" in header:  # (an SE(2) header counts its measurements)
        raise RecordingError(f"{path}:1: the first line must be the header (its settings)")
    for (n, _), step in zip(lines[1:], body, strict=False):
        if not isinstance(step, dict) or "measurements" not in step or "motion" not in step:
            raise RecordingError(f"{path}:{n}: a step must have measurements and motion")
    if "steps" in header and header["steps"] != len(body):
        raise RecordingError(f"{path}: the header says {header['steps']} steps, the file has {len(body)}")
    where = tuple(f"{path}:{n}" for n, _ in lines[1:])
    return Recording(body, _header_settings(header), header.get("name"), where=where)


def load(path: str | Path) -> Recording:
    """A recording from ``path``: a JSON list (notebook ``data``) or JSON lines with a header."""
    path = Path(path)
    text = path.read_text()
    start = text.lstrip()[:1]
    if start == "[":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{path}: not a JSON list ({exc.msg}, line {exc.lineno})") from None
        steps = steps_from_data(data)
        return Recording(steps, name=path.stem, where=tuple(f"{path}: data[{i}]" for i in range(len(steps))))
    if start == "{":
        return _load_lines(text, path)
    if start.isalpha():  # a tagged text format: EDGE_SE2 / EDGE2 / ODOMETRY / LANDMARK / BR lines
        graph = formats.load_pose_graph(text, path)
        where = tuple(f"{path}: step {k} (the edges into pose {k + 1})" for k in range(len(graph.steps)))
        return Recording(graph.steps, graph.settings, path.stem, graph.notes, where)
    raise RecordingError(f"{path}: expected JSON lines starting with a header, a JSON list, "
                         "or a g2o / TORO / GTSAM text file")
