"""The picture: headings, loop closures and the view, read back from the figure's artists."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from clients.plot import (
    MAX_ARROWS,
    PlotUnavailable,
    _bounds,
    draw,
    figure,
    heading_arrows,
    require,
)
from clients.report import Result

pytest.importorskip("matplotlib")


def se2_result(n: int = 50, **kwargs: Any) -> Result:
    poses = [(10 + 0.5 * k, 20 + 5 * math.sin(k / 5), k / 5) for k in range(n)]
    base = {"session": "s", "estimated_poses": poses, "estimated_landmarks": {"3": (15.0, 22.0)},
            "true_poses": [(x + 0.1, y, t) for x, y, t in poses], "true_landmarks": {"3": (15.0, 21.0)},
            "loop_closures": [(0, 30), (5, 40), (2, 45)], "false_loop_closures": [(5, 40)]}
    return Result(**{**base, **kwargs})


def collections_labelled(fig: Any, prefix: str) -> list[Any]:
    return [c for c in fig.axes[0].collections if str(c.get_label()).startswith(prefix)]


def test_headings_are_arrows_along_theta() -> None:
    arrows = heading_arrows([(1.0, 2.0, math.pi / 2), (0.0, 0.0, 0.0)], 0.5)
    np.testing.assert_allclose(arrows, [(1.0, 2.0, 0.0, 0.5), (0.0, 0.0, 0.5, 0.0)], atol=1e-15)
    assert heading_arrows([(1.0, 2.0)], 0.5) == []  # the point model has none
    many = heading_arrows([(float(k), 0.0, 0.0) for k in range(7001)], 1.0)
    assert len(many) <= MAX_ARROWS + 1 and many[-1][:2] == (7000.0, 0.0)


def test_loop_closures_are_segments_between_estimated_poses_made_up_ones_apart() -> None:
    r = se2_result()
    fig = figure(r)
    (true_lc,) = collections_labelled(fig, "loop closures")
    (false_lc,) = collections_labelled(fig, "made-up")
    p = r.estimated_poses
    np.testing.assert_allclose(true_lc.get_segments(), [[p[0][:2], p[30][:2]], [p[2][:2], p[45][:2]]])
    np.testing.assert_allclose(false_lc.get_segments(), [[p[5][:2], p[40][:2]]])
    assert true_lc.get_alpha() < 0.5  # faint
    assert collections_labelled(fig, "rejected") == []  # a session that decided none
    (rejected,) = collections_labelled(figure(se2_result(rejected_loop_closures=[(5, 40), (0, 30)])), "rejected")
    np.testing.assert_allclose(rejected.get_segments(), [[p[5][:2], p[40][:2]], [p[0][:2], p[30][:2]]])
    assert rejected.get_label() == "rejected by the service (2)"
    (headings,) = collections_labelled(fig, "estimated headings")
    np.testing.assert_allclose(headings.X, [x for x, _, _ in p])
    turn = np.arctan2(headings.V, headings.U) - [t for _, _, t in p]
    np.testing.assert_allclose(np.sin(turn), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cos(turn), 1.0)


def test_the_view_fits_the_data_when_it_leaves_the_world_square() -> None:
    inside = se2_result()
    assert _bounds(inside, 100.0) == (0.0, 100.0, 0.0, 100.0)
    outside = se2_result(estimated_poses=[(x, y + 200, t) for x, y, t in inside.estimated_poses])
    x0, x1, _y0, y1 = _bounds(outside, 100.0)
    assert y1 > 220 and x0 <= 0 and x1 >= 100


def test_the_se2_picture_is_written(tmp_path: Path) -> None:
    path = tmp_path / "se2.png"
    draw(se2_result(), path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_unknown_format_is_refused_before_drawing(tmp_path: Path) -> None:
    with pytest.raises(PlotUnavailable, match=r"not \.bmpx"):
        require(tmp_path / "x.bmpx")
    require(tmp_path / "x.svg")
    require(tmp_path / "no-suffix")  # PNG


def test_without_matplotlib_the_hint_installs_it_into_the_python_that_runs_slam_drive(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.backend_bases", None)  # import fails: as if not installed
    with pytest.raises(PlotUnavailable) as missing:
        require("x.png")
    assert str(missing.value) == f"--plot needs matplotlib: {sys.executable} -m pip install matplotlib"
    assert "slam-service[plot]" not in str(missing.value)
