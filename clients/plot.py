"""The world drawn as the notebook's ``display_world`` did, with the estimate on top.

A light grid on a grey square, the robot as a red ``o``, landmarks as ``x``
(the true ones purple, as in the notebook); here also the estimated landmarks and
both trajectories. Poses with a heading (SE(2)) get a short arrow along it, and
loop closures are faint segments between the two estimated poses they join
(made-up ones, when a simulation says which, in red; those the service rejected
under a wide grey band). matplotlib is an optional
extra (the ``plot`` and ``test`` extras carry it).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .report import Pose, Result

if TYPE_CHECKING:
    from matplotlib.figure import Figure

NOTEBOOK_FACE = "#EAEAF2"  # seaborn's "dark" style, which the notebook used
MAX_CELLS = 120  # minor grid lines per axis; the notebook drew one per unit of a 100 world
MAX_ARROWS = 150  # heading arrows a trajectory: more would be a smear on 7,000 poses
ARROW = 0.02  # a heading arrow's length, as a share of the view's span


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _bounds(result: Result, world_size: float | None) -> tuple[float, float, float, float]:
    """The world square when known and the data stays in it, else the data's extent
    (with the square, if any) and a margin."""
    points = list(result.estimated_poses) + list(result.estimated_landmarks.values())
    points += list(result.true_poses or []) + list((result.true_landmarks or {}).values())
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    if world_size is not None:
        if all(0.0 <= v <= world_size for v in xs + ys):
            return 0.0, world_size, 0.0, world_size
        xs, ys = [*xs, 0.0, world_size], [*ys, 0.0, world_size]
    margin = 0.05 * max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    return min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin


def heading_arrows(poses: Sequence[Pose], length: float) -> list[tuple[float, float, float, float]]:
    """(x, y, dx, dy): an arrow of ``length`` along θ, for at most MAX_ARROWS poses evenly
    spread (always the last); none for poses without a heading."""
    if not poses or len(poses[0]) < 3:
        return []
    every = max(1, math.ceil(len(poses) / MAX_ARROWS))
    chosen = list(poses[::every]) + ([poses[-1]] if (len(poses) - 1) % every else [])
    return [(x, y, length * math.cos(t), length * math.sin(t)) for x, y, t in chosen]


Segments = list[list[tuple[float, ...]]]


def loop_closure_segments(result: Result) -> tuple[Segments, Segments]:
    """(segments of the loop closures, of the made-up ones) between estimated poses j and k."""
    poses, false = result.estimated_poses, set(result.false_loop_closures or ())
    segments: tuple[Segments, Segments] = ([], [])
    for j, k in result.loop_closures:
        segments[(j, k) in false].append([tuple(poses[j][:2]), tuple(poses[k][:2])])
    return segments


def rejected_segments(result: Result) -> Segments:
    """Segments of the loop closures the service judged outliers, between estimated poses j and k."""
    poses = result.estimated_poses
    return [[tuple(poses[j][:2]), tuple(poses[k][:2])] for j, k in result.rejected_loop_closures or ()]


def _cell(span: float) -> float:
    """A round grid spacing (1, 2, 5 × 10^k) giving at most MAX_CELLS cells."""
    raw = span / MAX_CELLS
    if raw <= 1.0:
        return 1.0  # one cell per unit, as the notebook
    scale = 10.0 ** math.floor(math.log10(raw))
    return next(m * scale for m in (1.0, 2.0, 5.0, 10.0) if m * scale >= raw)


def require(path: str | Path | None = None) -> None:
    """Raise PlotUnavailable now, rather than after a long run, if drawing cannot work:
    no matplotlib, or a file suffix it has no format for (no suffix: PNG)."""
    try:
        from matplotlib.backend_bases import FigureCanvasBase
    except ImportError:
        # into the very Python that runs slam-drive, however it was installed (a venv, the test extra)
        raise PlotUnavailable(f"--plot needs matplotlib: {sys.executable} -m pip install matplotlib") from None
    suffix = Path(path).suffix.lstrip(".").lower() if path is not None else ""
    formats = FigureCanvasBase.get_supported_filetypes()
    if suffix and suffix not in formats:
        raise PlotUnavailable(f"--plot {path}: matplotlib writes {', '.join(sorted(formats))}, not .{suffix}")


def draw(result: Result, path: str | Path, *, world_size: float | None = None) -> None:
    """Write the picture to ``path`` (PNG, or any format matplotlib infers from the suffix)."""
    require(path)
    figure(result, world_size=world_size).savefig(path, dpi=80, bbox_inches="tight")


def figure(result: Result, *, world_size: float | None = None) -> Figure:
    """The picture as a matplotlib Figure (not yet written anywhere)."""
    require()
    # a bare Figure (no pyplot) draws to a file without touching any display
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.ticker import MultipleLocator

    x0, x1, y0, y1 = _bounds(result, world_size)
    fig = Figure(figsize=(10, 10))
    ax = fig.subplots()
    ax.set_facecolor(NOTEBOOK_FACE)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.xaxis.set_minor_locator(MultipleLocator(_cell(x1 - x0)))
    ax.yaxis.set_minor_locator(MultipleLocator(_cell(y1 - y0)))
    ax.grid(which="minor", ls="-", lw=0.5, color="white")
    ax.grid(which="major", ls="-", lw=1.5, color="white")
    ax.set_axisbelow(True)

    # while poses are few, a dot for each; when many, thin lines that leave the landmarks visible
    few = len(result.estimated_poses) <= 200
    lw, ms = (1.2, 5) if few else (0.5, 0)
    true_lc, false_lc = loop_closure_segments(result)
    if true_lc:
        ax.add_collection(LineCollection(true_lc, colors="darkorange", linewidths=0.8, alpha=0.4,
                                         label=f"loop closures ({len(true_lc)})"))
    if false_lc:
        ax.add_collection(LineCollection(false_lc, colors="red", linewidths=0.8, alpha=0.5, linestyles="dashed",
                                         label=f"made-up loop closures ({len(false_lc)})"))
    rejected = rejected_segments(result)
    if rejected:  # under the others, wide and pale: a made-up one the service rejected shows red in grey
        ax.add_collection(LineCollection(rejected, colors="0.55", linewidths=3.0, alpha=0.35, zorder=0.5,
                                         label=f"rejected by the service ({len(rejected)})"))
    length = ARROW * max(x1 - x0, y1 - y0)

    def arrows(poses: Sequence[Pose], colour: str, label: str | None) -> None:
        found = heading_arrows(poses, length)
        if found:
            x, y, dx, dy = zip(*found, strict=False)
            ax.quiver(x, y, dx, dy, angles="xy", scale_units="xy", scale=1.0, color=colour,
                      width=0.0025, headwidth=4, label=label, zorder=3)

    if result.true_poses:
        tx, ty = [p[0] for p in result.true_poses], [p[1] for p in result.true_poses]
        ax.plot(tx, ty, ".-", color="0.35", lw=lw, ms=ms, label="true trajectory")
        arrows(result.true_poses, "0.25", None)
    ex, ey = [p[0] for p in result.estimated_poses], [p[1] for p in result.estimated_poses]
    ax.plot(ex, ey, ".--", color="tab:blue", lw=lw, ms=ms, label="estimated trajectory")
    arrows(result.estimated_poses, "navy", "estimated headings")
    if result.true_landmarks:
        lx, ly = zip(*result.true_landmarks.values(), strict=False)
        ax.scatter(lx, ly, marker="x", s=160, linewidths=2.5, color="purple", label="true landmarks")
    if result.estimated_landmarks:
        lx, ly = zip(*result.estimated_landmarks.values(), strict=False)
        ax.scatter(lx, ly, marker="x", s=110, linewidths=2, color="tab:green", label="estimated landmarks")
    # the robot where it truly is, as the notebook drew it; else where it is thought to be
    robot, label = ((result.true_poses[-1], "robot (final pose)") if result.true_poses
                    else (result.estimated_poses[-1], "robot (estimated final pose)"))
    ax.plot(*robot[:2], "o", ms=16, mfc="none", mec="red", mew=3, label=label)
    if result.true_poses:
        ax.plot(*result.estimated_poses[-1][:2], "o", ms=8, color="red", alpha=0.5, label="estimated final pose")

    ax.set_title(f"session {result.session}: {len(result.estimated_poses)} poses, "
                 f"{len(result.estimated_landmarks)} landmarks")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return fig
