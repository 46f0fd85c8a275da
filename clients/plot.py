"""The world drawn as the notebook's ``display_world`` did, with the estimate on top.

A light grid on a grey square, the robot as a red ``o``, landmarks as ``x``
(the true ones purple, as in the notebook); here also the estimated landmarks and
both trajectories. matplotlib is an optional extra (``pip install .[plot]``).
"""

from __future__ import annotations

import math
from pathlib import Path

from .report import Result

NOTEBOOK_FACE = "#EAEAF2"  # seaborn's "dark" style, which the notebook used
MAX_CELLS = 120  # minor grid lines per axis; the notebook drew one per unit of a 100 world


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _bounds(result: Result, world_size: float | None) -> tuple[float, float, float, float]:
    """The world square when known, else the data's extent with a margin."""
    if world_size is not None:
        return 0.0, world_size, 0.0, world_size
    points = list(result.estimated_poses) + list(result.estimated_landmarks.values())
    points += list(result.true_poses or []) + list((result.true_landmarks or {}).values())
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    margin = 0.05 * max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    return min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin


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
        raise PlotUnavailable("--plot needs matplotlib: pip install 'slam-service[plot]'") from None
    suffix = Path(path).suffix.lstrip(".").lower() if path is not None else ""
    formats = FigureCanvasBase.get_supported_filetypes()
    if suffix and suffix not in formats:
        raise PlotUnavailable(f"--plot {path}: matplotlib writes {', '.join(sorted(formats))}, not .{suffix}")


def draw(result: Result, path: str | Path, *, world_size: float | None = None) -> None:
    """Write the picture to ``path`` (PNG, or any format matplotlib infers from the suffix)."""
    require(path)
    # a bare Figure (no pyplot) draws to a file without touching any display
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
    if result.true_poses:
        tx, ty = zip(*result.true_poses)
        ax.plot(tx, ty, ".-", color="0.35", lw=lw, ms=ms, label="true trajectory")
    ex, ey = zip(*result.estimated_poses)
    ax.plot(ex, ey, ".--", color="tab:blue", lw=lw, ms=ms, label="estimated trajectory")
    if result.true_landmarks:
        lx, ly = zip(*result.true_landmarks.values())
        ax.scatter(lx, ly, marker="x", s=160, linewidths=2.5, color="purple", label="true landmarks")
    if result.estimated_landmarks:
        lx, ly = zip(*result.estimated_landmarks.values())
        ax.scatter(lx, ly, marker="x", s=110, linewidths=2, color="tab:green", label="estimated landmarks")
    # the robot where it truly is, as the notebook drew it; else where it is thought to be
    robot, label = ((result.true_poses[-1], "robot (final pose)") if result.true_poses
                    else (result.estimated_poses[-1], "robot (estimated final pose)"))
    ax.plot(*robot, "o", ms=16, mfc="none", mec="red", mew=3, label=label)
    if result.true_poses:
        ax.plot(*result.estimated_poses[-1], "o", ms=8, color="red", alpha=0.5, label="estimated final pose")

    ax.set_title(f"session {result.session}: {len(result.estimated_poses)} poses, "
                 f"{len(result.estimated_landmarks)} landmarks")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.savefig(path, dpi=80, bbox_inches="tight")
