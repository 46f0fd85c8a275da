"""The map page of SE(2) sessions in a real browser: through the service, and against a stand-in.

The stand-in (tests/api/stand_in.py) serves an estimate made up in the test,
so that what the page draws can be checked against known poses, covariances and
loop closures (and a 7,000-pose trajectory without 7,000 steps through the
engine); the last test draws a real SE(2) session as the service estimates it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, cast

import httpx
import numpy as np
import pytest

from tests.api.map_page import map_size, pixel_of, settled, view_box, wheel
from tests.api.stand_in import SID, StandIn
from tests.conftest import ServiceFactory

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext, Page

pytest_plugins = ("tests.browser",)  # its fixtures: browser, refused
# the browser tests one after another in one worker: a page's timing suffers when Chromiums share two cores
pytestmark = pytest.mark.xdist_group("browser")

CHI2_95 = 5.991464547107979
POSE_COVARIANCE = [[0.09, 0.04, 0.002], [0.04, 0.05, 0.001], [0.002, 0.001, 0.0004]]


def circuit(laps: int, per_lap: int = 200) -> dict[str, Any]:
    """A robot driving laps of a 60 m x 40 m ellipse, heading along it; a loop closure every 5th pose of later laps."""
    t = np.arange(laps * per_lap) * 2 * math.pi / per_lap
    x, y = 30 + 30 * np.cos(t), 20 + 20 * np.sin(t)
    theta = np.arctan2(20 * np.cos(t), -30 * np.sin(t))  # the tangent's direction
    theta = (theta + math.pi) % (2 * math.pi) - math.pi
    poses = np.column_stack([x, y, theta]).tolist()
    closures = [[k - per_lap, k] for k in range(per_lap, len(poses), 5)]
    landmarks = {str(i): [30 + 38 * math.cos(i * 0.5), 20 + 28 * math.sin(i * 0.5)] for i in range(12)}
    return {
        "steps": len(poses) - 1,
        "poses": poses,
        "landmarks": landmarks,
        "loop_closures": closures,
        "covariance": {"pose": POSE_COVARIANCE, "landmarks": {i: [[0.2, 0.0], [0.0, 0.2]] for i in landmarks}},
    }


@pytest.fixture
def stand_in() -> Iterator[StandIn]:
    server = StandIn(circuit(laps=2))
    yield server
    server.stop()


def open_map(browser: BrowserContext, url: str, errors: list[str]) -> Page:
    page = browser.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{url}/sessions/{SID}/view")
    return page


def in_view(page: Page, points: Any) -> list[Any]:
    left, top, width, height = view_box(page)
    return [p for p in points if left <= p[0] <= left + width and top <= -p[1] <= top + height]


def test_an_se2_session_is_drawn_with_its_headings_and_loop_closures(
    browser: BrowserContext, stand_in: StandIn
) -> None:
    errors: list[str] = []
    estimate = stand_in.estimate
    page = open_map(browser, stand_in.url, errors)
    page.wait_for_selector('#trajectory[data-poses="400"]')
    settled(page)  # the view may still fit itself to the layout: the screen positions below are read after
    x, y, theta = estimate["poses"][-1]
    assert list(map(float, cast(str, page.get_attribute("#robot", "data-pose")).split())) == pytest.approx(
        [x, y, theta])

    # The arrow's tip, as the browser puts it on screen, points along θ (y up).
    origin, tip = page.eval_on_selector(
        "#robot path",
        "p => { const m = p.getScreenCTM(); return [[m.e, m.f], [m.a * 12 + m.e, m.b * 12 + m.f]]; }",
    )
    assert math.atan2(-(tip[1] - origin[1]), tip[0] - origin[0]) == pytest.approx(theta, abs=1e-6)
    assert math.dist(origin, tip) == pytest.approx(12, rel=1e-6)  # drawn in pixels, whatever the zoom
    corner = page.eval_on_selector(
        "#map", "m => { const r = m.getBoundingClientRect(); return [r.left + m.clientLeft, r.top + m.clientTop]; }"
    )
    assert pixel_of(page, x, y) == pytest.approx((origin[0] - corner[0], origin[1] - corner[1]), abs=1e-3)  # float32

    # The pose's 95% ellipse comes from the xy block of its 3x3 covariance.
    xy = np.array(POSE_COVARIANCE)[:2, :2]
    radii = sorted(float(cast(str, page.get_attribute("#robot ellipse", key))) for key in ("rx", "ry"))
    assert radii == pytest.approx(sorted(np.sqrt(CHI2_95 * np.linalg.eigvalsh(xy))), rel=1e-9)

    # Loop closures: one faint segment each, hidden and shown again by the toggle.
    assert page.get_attribute("#loop-closures", "data-count") == str(len(estimate["loop_closures"])) == "40"
    assert cast(str, page.get_attribute("#loop-closures", "d")).count("M") == 40
    page.uncheck("#loops-toggle input")
    assert page.is_hidden("#loop-closures")
    page.check("#loops-toggle input")
    assert page.is_visible("#loop-closures")

    # No world square: the view fits the data.
    points = [p[:2] for p in estimate["poses"]] + list(estimate["landmarks"].values())
    assert page.locator("#grid .world").count() == 0 and len(in_view(page, points)) == len(points)
    assert page.is_visible(".legend .se2") and page.is_hidden(".legend .point")
    assert "θ" in cast(str, page.text_content("#stats")) and page.text_content("#status") == "live"

    # The page follows the session: a new pose is drawn.
    stand_in.estimate = {**estimate, "steps": 400, "poses": [*estimate["poses"], [x + 1, y, 0.0]]}
    page.wait_for_selector('#trajectory[data-poses="401"]')
    assert list(map(float, cast(str, page.get_attribute("#robot", "data-pose")).split())) == pytest.approx(
        [x + 1, y, 0.0])
    page.screenshot(path="/tmp/view-se2.png")
    assert errors == []


def ellipse_state(page: Page, selector: str) -> list[str]:
    """The ellipse's computed fill, and its class."""
    return page.eval_on_selector(selector, "e => [getComputedStyle(e).fill, e.getAttribute('class') ?? '']")


def test_an_ellipse_wider_than_the_whole_map_is_an_outline_and_the_stats_say_so(browser: BrowserContext) -> None:
    estimate = circuit(laps=1)  # a 60 m x 40 m map
    big = [[900.0, 0.0, 0.0], [0.0, 600.0, 0.0], [0.0, 0.0, 17.0]]  # 95% semi-axes 73 m and 60 m
    landmarks = {i: [[0.2, 0.0], [0.0, 0.2]] for i in estimate["landmarks"]}
    landmarks["0"] = [[900.0, 0.0], [0.0, 900.0]]
    server = StandIn({**estimate, "covariance": {"pose": big, "landmarks": landmarks}})
    try:
        errors: list[str] = []
        page = open_map(browser, server.url, errors)
        page.wait_for_selector("#robot ellipse.unbounded")
        fill, _ = ellipse_state(page, "#robot ellipse")
        assert fill == "none"  # no tint over the map: its outline only
        radii = sorted(float(cast(str, page.get_attribute("#robot ellipse", key))) for key in ("rx", "ry"))
        assert radii == pytest.approx(sorted(np.sqrt(CHI2_95 * np.array([600.0, 900.0]))), rel=1e-9)  # as it is
        assert "wider than the whole map" in cast(str, page.text_content("#stats"))
        assert ellipse_state(page, '[data-landmark="0"] ellipse') == ["none", "unbounded"]
        fill, kind = ellipse_state(page, '[data-landmark="1"] ellipse')  # a small one keeps its tint
        assert fill != "none" and "unbounded" not in kind
        page.screenshot(path="/tmp/view-se2-unbounded.png")
        assert errors == []
    finally:
        server.stop()


def test_an_ellipse_within_the_map_keeps_its_tint(browser: BrowserContext, stand_in: StandIn) -> None:
    page = open_map(browser, stand_in.url, [])
    page.wait_for_selector('#trajectory[data-poses="400"]')
    fill, kind = ellipse_state(page, "#robot ellipse")
    assert fill != "none" and "unbounded" not in kind
    assert "wider than the whole map" not in cast(str, page.text_content("#stats"))


def heading_marks(page: Page) -> list[tuple[float, float, float]]:
    """Each heading mark's origin (world units) and its length in pixels, read from its path."""
    d = cast(str, page.get_attribute("#headings", "d"))
    width = view_box(page)[2] / map_size(page)[0]  # world units a pixel
    marks = []
    for arrow in d.split("M")[1::2]:  # every arrow is "M origin L tip" then "M back L tip L back"
        start, tip = (tuple(map(float, part.split())) for part in arrow.split("L"))
        marks.append((start[0], -start[1], math.dist(start, tip) / width))
    return marks


def test_headings_along_the_trajectory_are_thinned_by_the_zoom(browser: BrowserContext, stand_in: StandIn) -> None:
    errors: list[str] = []
    poses = stand_in.estimate["poses"]
    page = open_map(browser, stand_in.url, errors)
    page.wait_for_selector('#trajectory[data-poses="400"]')
    fitted = heading_marks(page)
    assert 10 < len(fitted) < 200  # two laps on top of each other: at most one a lap's stretch of 30 px
    assert int(cast(str, page.get_attribute("#headings", "data-count"))) == len(fitted)
    assert all(length == pytest.approx(11, rel=1e-6) for *_, length in fitted)

    x, y, _ = poses[50]
    wheel(page, *pixel_of(page, x, y), -1200)  # e^1.8: six times closer
    zoomed = heading_marks(page)
    visible = in_view(page, poses[:-1])
    assert 0 < len(zoomed) <= len(visible) < len(poses) - 1
    assert len(zoomed) / len(visible) > len(fitted) / (len(poses) - 1)  # closer: a larger share of the poses
    assert all(length == pytest.approx(11, rel=1e-6) for *_, length in zoomed)  # still 11 px long
    page.wait_for_selector("#map:not(.moving)")  # the view settled: the loop closures left out while it moved are back
    assert page.is_visible("#loop-closures")
    assert errors == []


def test_a_trajectory_of_7000_poses_stays_visible(browser: BrowserContext) -> None:
    """One path does not add up its overlaps: its opacity must not fall with the number of poses."""
    t = np.linspace(0, 40 * math.pi, 7000)
    poses = np.column_stack([100 * np.cos(t) * (1 + t / 200), 100 * np.sin(t)]).tolist()  # point-model poses
    covariance = {"pose": [[1, 0], [0, 1]], "landmarks": {}}
    estimate = {"steps": 6999, "poses": poses, "landmarks": {}, "covariance": covariance}
    stand_in = StandIn(estimate, {"name": "7000 poses", "world_size": 100.0})
    try:
        page = browser.new_page()
        page.goto(f"{stand_in.url}/sessions/{SID}/view")
        page.wait_for_selector('#trajectory[data-poses="7000"]')
        opacity, width = page.eval_on_selector(
            "#trajectory", "t => [getComputedStyle(t).strokeOpacity, getComputedStyle(t).strokeWidth]"
        )
        assert float(opacity) >= 0.5 and float(width.removesuffix("px")) >= 1
        assert page.is_visible("#trajectory") and page.is_hidden("#trajectory-coarse")

        # While the view moves, a trajectory through every 5th pose (and the newest) stands in for it.
        path = cast(str, page.get_attribute("#trajectory-coarse", "d"))
        coarse = [tuple(map(float, point.split())) for point in path[1:].split("L")]
        expected = [*poses[::5], poses[-1]] if 6999 % 5 else poses[::5]
        assert len(coarse) == len(expected) <= 1501
        flipped = [v for x, y in expected for v in (x, -y)]  # drawn at (x, -y)
        assert [v for point in coarse for v in point] == pytest.approx(flipped, abs=1e-3)
        page.eval_on_selector("#map", "m => m.classList.add('moving')")  # as the camera does while it moves
        assert page.is_hidden("#trajectory") and page.is_visible("#trajectory-coarse")
    finally:
        stand_in.stop()


def test_a_real_se2_session_is_drawn_as_the_service_estimates_it(
    browser: BrowserContext, service: ServiceFactory
) -> None:
    """Through the service itself: the page draws the poses, heading and loop closures /estimate gives."""
    svc = service()
    settings = {"model": "se2", "motion_noise": [0.05, 0.05, 0.01], "measurement_noise": [0.2, 0.02]}
    sid = httpx.post(f"{svc.url}/sessions", json=settings).json()["id"]
    turn = 2 * math.pi / 40  # laps of 40 steps, 1 m each, a loop closure to the same place a lap before
    steps = [{"measurements": [[k % 7, 5.0 + k % 3, 0.3]], "motion": [1.0, 0.0, turn],
              "loop_closures": [[k - 40, 0.0, 0.0, 0.0]] if k >= 40 and k % 5 == 0 else []} for k in range(100)]
    assert httpx.post(f"{svc.url}/sessions/{sid}/data", json=steps, timeout=60).status_code == 200
    estimate = httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()
    errors: list[str] = []
    page = browser.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{svc.url}/sessions/{sid}/view")
    page.wait_for_selector('#trajectory[data-poses="101"]')
    drawn = list(map(float, cast(str, page.get_attribute("#robot", "data-pose")).split()))
    assert drawn == pytest.approx(estimate["poses"][-1])
    assert page.get_attribute("#loop-closures", "data-count") == str(len(estimate["loop_closures"])) == "12"
    assert page.locator("#grid .world").count() == 0 and page.is_visible(".legend .se2")
    # GET /information is 409 for SE(2) (no linear Ω, ξ): the page says so beside the map, not as a failure
    page.wait_for_selector("#information:not([hidden]), #status.error")
    assert page.get_attribute("#status", "class") != "error", page.text_content("#status")
    assert "Not drawn: the se2 model has no linear Ω and ξ" in cast(str, page.text_content("#information .note"))
    assert errors == []
