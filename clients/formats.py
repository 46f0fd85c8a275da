"""Pose-graph text files as SE(2) steps: g2o, TORO and GTSAM's ``victoria_park.txt``.

One tagged record a line (unknown tags are refused, naming the line):

- ``EDGE_SE2 i j dx dy dθ`` + the upper triangle of the 3×3 information matrix,
  row by row (g2o): I11 I12 I13 I22 I23 I33.
- ``EDGE2 i j dx dy dθ`` + TORO's information order: I11 I12 I22 I33 I13 I23.
- ``ODOMETRY i j dx dy dθ`` + a 3×3 covariance in g2o's order, as GTSAM's
  ``load2D`` reads ``victoria_park.txt`` (σ = 0.01 m, 0.002 m, 0.002 rad there).
- ``LANDMARK i l x y`` + the x-y covariance (vxx vxy vyy): landmark l seen at
  (x, y) in the frame of pose i, turned into range and bearing as ``load2D``
  does, σrange = √vxx and σbearing = √(vxx / 10) (its uncertainty taken at a range
  of 10 m; when vxx ≠ vyy, σ 1 and 1, as ``load2D``).
- ``BR i l bearing range σbearing σrange``.
- ``VERTEX_SE2`` / ``VERTEX2`` / ``VERTEX``: initial guesses; replay needs only
  pose 0's, as the session's ``initial_pose``. ``VERTEX_XY``, ``FIX``, ``EQUIV`` are
  skipped, as ``load2D`` skips them.

An edge z between poses a and b means z = p_a⁻¹ ∘ p_b. Poses are numbered 0..N-1
in the order of their ids. The first edge between poses k and k+1 (either way)
is step k's motion; every other edge is a loop closure at the step of its newer
pose k, inverted when needed so that it reads p_j⁻¹ ∘ p_k with j < k. What was
sensed at the last pose has no step to ride on and is left out.

The SE(2) session takes one diagonal σ per kind (odometry, loop closure,
sighting): sigmas are the inverse square roots of an information matrix's
diagonal (the square roots of a covariance's), off-diagonal terms dropped; when
the edges of a kind disagree, the first edge's are used. Each is said in a note.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .pose2 import Pose, inverse, wrap

PRIOR_NOISE = [1e-3, 1e-3, 1e-3]  # ours, not the file's: holds pose 0 at initial_pose (the gauge)
SKIPPED = frozenset({"VERTEX_XY", "FIX", "EQUIV"})
VERTICES = frozenset({"VERTEX_SE2", "VERTEX2", "VERTEX"})
# where a record's six noise numbers put the diagonal and the off-diagonal terms, and whether
# they are an information matrix (σ = 1/√d) or a covariance (σ = √d)
EDGES = {
    "EDGE_SE2": ((0, 3, 5), (1, 2, 4), "information"),
    "EDGE2": ((0, 2, 3), (1, 4, 5), "information"),
    "ODOMETRY": ((0, 3, 5), (1, 2, 4), "covariance"),
}


class RecordingError(ValueError):
    """A recording that cannot be read; the message says where it went wrong."""


@dataclass(frozen=True)
class PoseGraph:
    steps: list[dict[str, Any]]  # {"measurements", "loop_closures", "motion"}
    settings: dict[str, Any]  # the body of POST /sessions ("model": "se2")
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class Edge:
    line: int
    a: int
    b: int
    z: Pose  # p_a⁻¹ ∘ p_b
    sigmas: tuple[float, float, float]


@dataclass(frozen=True)
class Sighting:
    line: int
    pose: int
    landmark: int
    range: float
    bearing: float
    sigmas: tuple[float, float]  # σrange, σbearing


@dataclass
class _Read:
    """What the lines said, before it is put in step order."""

    edges: list[Edge] = field(default_factory=list)
    sightings: list[Sighting] = field(default_factory=list)
    vertices: dict[int, Pose] = field(default_factory=dict)
    not_diagonal: int = 0
    anisotropic: int = 0
    skipped: Counter[str] = field(default_factory=Counter)


def _numbers(
    where: str, tag: str, fields: Sequence[str], ids: int, count: int, shape: str
) -> tuple[list[int], list[float]]:
    """``ids`` non-negative integers, then ``count`` finite numbers, or a RecordingError."""
    if len(fields) != ids + count:
        raise RecordingError(f"{where}: {tag} takes {shape} ({ids + count} numbers), got {len(fields)}")
    try:
        idents = [int(f) for f in fields[:ids]]
        values = [float(f) for f in fields[ids:]]
    except ValueError:
        raise RecordingError(f"{where}: {tag} takes {shape}, got {' '.join(fields)!r:.120}") from None
    if any(i < 0 for i in idents) or not all(math.isfinite(v) for v in values):
        raise RecordingError(f"{where}: {tag} takes non-negative ids and finite numbers, got {' '.join(fields)!r:.120}")
    return idents, values


def _edge(where: str, n: int, tag: str, fields: Sequence[str], read: _Read) -> Edge:
    (a, b), v = _numbers(where, tag, fields, 2, 9, "i j dx dy dtheta and 6 noise values")
    diagonal, off, kind = EDGES[tag]
    d = [v[3 + i] for i in diagonal]
    if not all(x > 0.0 for x in d):
        raise RecordingError(f"{where}: {tag}'s {kind} matrix needs a positive diagonal, got {d}")
    if any(v[3 + i] != 0.0 for i in off):
        read.not_diagonal += 1
    sigmas = tuple(1.0 / math.sqrt(x) if kind == "information" else math.sqrt(x) for x in d)
    if a == b:
        raise RecordingError(f"{where}: {tag} joins pose {a} to itself")
    return Edge(n, a, b, (v[0], v[1], v[2]), (sigmas[0], sigmas[1], sigmas[2]))


def _landmark(where: str, n: int, fields: Sequence[str], read: _Read) -> Sighting:
    (pose, ident), (x, y, vxx, _, vyy) = _numbers(where, "LANDMARK", fields, 2, 5, "i l x y vxx vxy vyy")
    if x == 0.0 and y == 0.0:
        raise RecordingError(f"{where}: LANDMARK at (0, 0), the sensor itself: no bearing (a range must be positive)")
    if abs(vxx - vyy) < 1e-4:
        if not vxx > 0.0:
            raise RecordingError(f"{where}: LANDMARK's covariance needs a positive diagonal, got {vxx}")
        sigmas = (math.sqrt(vxx), math.sqrt(vxx / 10.0))
    else:
        read.anisotropic += 1
        sigmas = (1.0, 1.0)
    return Sighting(n, pose, ident, math.hypot(x, y), math.atan2(y, x), sigmas)


def _bearing_range(where: str, n: int, fields: Sequence[str]) -> Sighting:
    (pose, ident), (bearing, distance, sb, sr) = _numbers(
        where, "BR", fields, 2, 4, "i l bearing range sigma_bearing sigma_range")
    if not (distance > 0.0 and sb > 0.0 and sr > 0.0):
        raise RecordingError(f"{where}: BR needs a positive range (the service's rule) and positive sigmas")
    return Sighting(n, pose, ident, distance, wrap(bearing), (sr, sb))


def _read(text: str, path: Path) -> _Read:
    read = _Read()
    for n, line in enumerate(text.splitlines(), 1):
        tag, *fields = line.split() or [""]
        where = f"{path}:{n}"
        if not tag or tag.startswith("#"):
            continue
        if tag in EDGES:
            read.edges.append(_edge(where, n, tag, fields, read))
        elif tag == "LANDMARK":
            read.sightings.append(_landmark(where, n, fields, read))
        elif tag == "BR":
            read.sightings.append(_bearing_range(where, n, fields))
        elif tag in VERTICES:
            (ident,), (x, y, theta) = _numbers(where, tag, fields, 1, 3, "id x y theta")
            read.vertices[ident] = (x, y, theta)
        elif tag in SKIPPED:
            read.skipped[tag] += 1
        else:
            raise RecordingError(f"{where}: {tag} is not a record replay reads "
                                 "(EDGE_SE2, EDGE2, ODOMETRY, LANDMARK, BR, VERTEX_SE2, VERTEX2)")
    if not read.edges:
        raise RecordingError(f"{path}: no EDGE_SE2, EDGE2 or ODOMETRY line, so no motion to replay")
    return read


def _one_sigma(kind: str, found: list[tuple[int, tuple[float, ...]]], notes: list[str]) -> list[float]:
    """The first record's sigmas, and a note when others differ."""
    first_line, first = found[0]
    other = [line for line, sigmas in found if sigmas != first]
    if other:
        notes.append(f"{len(other)} of {len(found)} {kind} have other sigmas than line {first_line}'s "
                     f"(first: line {other[0]}); the session takes one, line {first_line}'s")
    return list(first)


def load_pose_graph(text: str, path: str | Path) -> PoseGraph:
    """The steps, settings and notes of a pose-graph file (see the module's docstring)."""
    path = Path(path)
    read = _read(text, path)
    ids = sorted({e.a for e in read.edges} | {e.b for e in read.edges} | {s.pose for s in read.sightings})
    index = {ident: k for k, ident in enumerate(ids)}
    last = len(ids) - 1
    motions: list[tuple[Edge, Pose] | None] = [None] * last
    closures: list[list[list[float]]] = [[] for _ in range(last)]
    closure_sigmas: list[tuple[int, tuple[float, ...]]] = []
    dropped = Counter[str]()
    for edge in read.edges:
        ia, ib = index[edge.a], index[edge.b]
        older, newer = min(ia, ib), max(ia, ib)
        relative = edge.z if ia < ib else inverse(edge.z)  # p_older⁻¹ ∘ p_newer
        if newer == older + 1 and motions[older] is None:
            motions[older] = (edge, relative)
        elif newer == last:
            dropped["loop closures"] += 1
        else:
            closures[newer].append([older, *relative])
            closure_sigmas.append((edge.line, edge.sigmas))
    missing = [k for k, m in enumerate(motions) if m is None]
    if missing:
        k = missing[0]
        raise RecordingError(f"{path}: no edge joins poses {ids[k]} and {ids[k + 1]}, and each step needs its "
                             f"motion ({len(missing)} such gaps)")
    measurements: list[list[list[float]]] = [[] for _ in range(last)]
    for s in read.sightings:
        k = index[s.pose]
        if k == last:
            dropped["sightings"] += 1
        else:
            measurements[k].append([s.landmark, s.range, s.bearing])
    steps = [{"measurements": measurements[k], "loop_closures": closures[k], "motion": list(m[1])}
             for k, m in enumerate(motions) if m is not None]
    notes: list[str] = []
    settings: dict[str, Any] = {
        "model": "se2",
        "initial_pose": list(read.vertices.get(ids[0], (0.0, 0.0, 0.0))),
        "prior_noise": PRIOR_NOISE,
        "motion_noise": _one_sigma("odometry edges", [(m[0].line, m[0].sigmas) for m in motions if m], notes),
    }
    if closure_sigmas:
        settings["loop_closure_noise"] = _one_sigma("loop-closure edges", closure_sigmas, notes)
    used = [s for s in read.sightings if index[s.pose] != last]
    if used:
        settings["measurement_noise"] = _one_sigma("sightings", [(s.line, s.sigmas) for s in used], notes)
    if read.not_diagonal:
        notes.append(f"{read.not_diagonal} edges have a noise matrix that is not diagonal: their sigmas are "
                     "from its diagonal alone (the SE(2) model takes diagonal sigmas)")
    if read.anisotropic:
        notes.append(f"{read.anisotropic} LANDMARK lines have an x-y covariance that is not isotropic: "
                     "sigmas 1 and 1, as GTSAM's load2D")
    for what, count in sorted(dropped.items()):
        notes.append(f"{count} {what if count > 1 else what[:-1]} at the last pose left out (no step to carry it)")
    for tag, count in sorted(read.skipped.items()):
        notes.append(f"{count} {tag} lines skipped (as GTSAM's load2D skips them)")
    return PoseGraph(steps, settings, tuple(notes))
