"""The map pages in a real browser (Debian's chromium, driven by Playwright) against a real service.

Skipped only off CI when chromium or Playwright is missing; in CI (CI set) that fails.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import httpx
import pytest

from clients.robot import make_data
from slam_service.testing import SlamService
from tests.api.map_page import (
    drag,
    map_size,
    overlap,
    overlapping,
    pixel_of,
    screen_boxes,
    settled,
    shown_label_boxes,
    view_box,
    wheel,
    world_at,
)
from tests.conftest import ServiceFactory

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext, Page, Route

pytest_plugins = ("tests.browser",)  # its fixtures: browser, refused
# the browser tests one after another in one worker: a page's timing suffers when Chromiums share two cores
pytestmark = pytest.mark.xdist_group("browser")

SECRET = "view-test-secret"
AUTH = {"Authorization": f"Bearer {SECRET}"}
SCREENSHOT_COPY = Path("/tmp/view.png")  # for a person to look at after a run
CHI2_95 = 5.991464547107979


@pytest.fixture
def svc(service: ServiceFactory) -> SlamService:
    # Keys are configured so that the pages are tested as they will run on a network.
    return service(env={"SLAM_API_KEYS": f"viewer:{SECRET}"})


def open_page(browser: BrowserContext, url: str, errors: list[str], key: str | None = SECRET) -> Page:
    """The page as a user sees it who gave ``key`` earlier in this tab (None: who gave none)."""
    page = browser.new_page()
    if key:
        page.add_init_script(f"sessionStorage.setItem('slam-service-key', {key!r})")
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    page.goto(url)
    return page


def new_session(http: httpx.Client, name: str, **settings: Any) -> str:
    answer = http.post("/sessions", json={"world_size": 100.0, "name": name, **settings}, headers=AUTH)
    assert answer.status_code == 201, answer.text
    return answer.json()["id"]


def post(http: httpx.Client, path: str, body: Any) -> dict[str, Any]:
    answer = http.post(path, json=body, headers=AUTH)
    assert answer.status_code == 200, answer.text
    return answer.json()


def drawn_landmarks(page: Page) -> dict[str, float]:
    """landmark id -> the x radius of its ellipse, as drawn."""
    return page.eval_on_selector_all(
        "[data-landmark]",
        "gs => Object.fromEntries(gs.map(g => [g.dataset.landmark, +g.querySelector('ellipse').getAttribute('rx')]))",
    )


def test_the_map_draws_the_session_and_follows_it_live(
    browser: BrowserContext, svc: SlamService, tmp_path: Path
) -> None:
    world = make_data(N=20, num_landmarks=5, seed=4)
    errors: list[str] = []
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "notebook world")
        post(http, f"/sessions/{sid}/data", world.data[:8])
        page = open_page(browser, f"{svc.url}/sessions/{sid}/view", errors)
        page.wait_for_selector('#trajectory[data-poses="9"]')
        first = http.get(f"/sessions/{sid}/estimate?covariance=true", headers=AUTH).json()
        assert set(drawn_landmarks(page)) == set(first["landmarks"])

        for seq, (measurements, motion) in enumerate(world.data[8:], start=8):
            post(http, f"/sessions/{sid}/steps", {"seq": seq, "measurements": measurements, "motion": motion})
        page.wait_for_selector('#trajectory[data-poses="20"]')  # pushed: the newest pose at once
        page.wait_for_selector('#map[data-fetched="19"]')  # then, the pushes paused, the whole estimate
        final = http.get(f"/sessions/{sid}/estimate?covariance=true", headers=AUTH).json()

    drawn = drawn_landmarks(page)
    assert len(drawn) == len(final["landmarks"]) == 5 and set(drawn) == set(final["landmarks"])
    for ident, radius in drawn.items():  # each ellipse is the 95% region of the service's covariance
        variance = final["covariance"]["landmarks"][ident][0][0]
        assert radius == pytest.approx(math.sqrt(CHI2_95 * variance), rel=1e-6)
    x, y = map(float, cast(str, page.get_attribute("#robot", "data-pose")).split())
    assert (x, y) == pytest.approx(tuple(final["poses"][-1]), abs=1e-9)
    # The data in the world (up to 10 m beyond its edges, where estimates of poses at the edge stray): the
    # world's square is drawn and in view, and so is every point.
    assert all(-10 <= v <= 110 for point in drawn_points(final) for v in point)
    assert page.locator("#grid .world").count() == 1
    assert contains(view_box(page), [(0, 0), (100, 100), *drawn_points(final)])
    # 20 poses and 5 landmarks: small enough for Ω and ξ, 50 variables each, with their values
    page.wait_for_selector('#omega[data-rows="50"][data-annotated="true"]')
    assert page.get_attribute("#xi", "data-rows") == "50"
    assert page.text_content("#status") == "live"

    shot = page.screenshot(path=tmp_path / "view.png", full_page=True)
    SCREENSHOT_COPY.write_bytes(shot)
    assert errors == []


def contains(box: Any, points: Any) -> bool:
    left, top, width, height = box
    return all(left <= x <= left + width and top <= -y <= top + height for x, y in points)


def drawn_points(estimate: dict[str, Any]) -> list[Any]:
    return [point[:2] for point in estimate["poses"]] + list(estimate["landmarks"].values())


def assert_fits(page: Page, points: Any) -> None:
    """The view holds every point, and the points span most of it one way (a 6% margin each side)."""
    left, top, width, height = view_box(page)
    w, h = map_size(page)
    assert width / height == pytest.approx(w / h, rel=1e-9)  # one scale both ways: pixels map to points exactly
    assert contains((left, top, width, height), points)
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    assert max((max(xs) - min(xs)) / width, (max(ys) - min(ys)) / height) > 0.85


def test_the_map_fits_the_data_not_the_world_when_the_data_leaves_it(browser: BrowserContext, svc: SlamService) -> None:
    errors: list[str] = []
    steps = [[[[k, 10.0, 20.0]], [60.0, 0.0]] for k in range(5)]  # from (50, 50) to (350, 50), a landmark above each
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "out of the world")
        post(http, f"/sessions/{sid}/data", steps)
        estimate = http.get(f"/sessions/{sid}/estimate", headers=AUTH).json()
    assert max(x for x, _ in estimate["poses"]) > 300
    page = open_page(browser, f"{svc.url}/sessions/{sid}/view", errors)
    page.wait_for_selector('#trajectory[data-poses="6"]', state="attached")  # a straight line: no height, "hidden"
    assert page.locator("#grid .world").count() == 0  # no 0-100 square in the middle of the data
    assert_fits(page, drawn_points(estimate))
    assert page.get_attribute("#map", "data-view") == "fit"
    assert errors == []


def test_the_wheel_zooms_about_the_pointer_a_drag_pans_and_fit_goes_back(
    browser: BrowserContext, svc: SlamService
) -> None:
    errors: list[str] = []
    world = make_data(N=12, num_landmarks=4, seed=3)
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "zoom")
        post(http, f"/sessions/{sid}/data", world.data[:10])
        page = open_page(browser, f"{svc.url}/sessions/{sid}/view", errors)
        page.wait_for_selector('#trajectory[data-poses="11"]')
        settled(page)
        fitted = view_box(page)

        under = world_at(page, 300, 200)
        wheel(page, 300, 200, -400)
        zoomed = view_box(page)
        assert zoomed[2] < fitted[2] / 1.5 and page.get_attribute("#map", "data-view") == "free"
        assert world_at(page, 300, 200) == pytest.approx(under, abs=1e-9 * fitted[2])  # it stays under the pointer

        under = world_at(page, 300, 200)
        drag(page, (300, 200), (420, 260))
        assert world_at(page, 420, 260) == pytest.approx(under, abs=1e-9 * fitted[2])  # it moved with the pointer
        assert view_box(page)[2:] == pytest.approx(zoomed[2:])
        panned = view_box(page)

        # A new step while the user looks somewhere: the view stays where the user put it.
        measurements, motion = world.data[10]
        post(http, f"/sessions/{sid}/steps", {"seq": 10, "measurements": measurements, "motion": motion})
        page.wait_for_selector('#trajectory[data-poses="12"]')
        assert view_box(page) == pytest.approx(panned)
        estimate = http.get(f"/sessions/{sid}/estimate", headers=AUTH).json()

    page.click("#fit")
    page.wait_for_selector('#map[data-view="fit"]')
    assert contains(view_box(page), drawn_points(estimate)) and view_box(page)[2] >= fitted[2] * (1 - 1e-9)
    wheel(page, 500, 400, 300)  # zoomed out, then double-clicked: fitted again
    page.dblclick("#map")
    page.wait_for_selector('#map[data-view="fit"]')
    assert contains(view_box(page), drawn_points(estimate))
    assert errors == []


def test_labels_thin_out_when_zoomed_out_and_come_back_when_zoomed_in(
    browser: BrowserContext, svc: SlamService
) -> None:
    errors: list[str] = []
    # 40 landmarks 1 m apart on an 8 x 5 grid: at the world's scale (about 8 px a metre) their ids would pile up.
    grid = [(i, 8.0 + i % 8, 5.0 + i // 8) for i in range(40)]
    steps = [[[[i, dx, dy] for i, dx, dy in grid], [0.1, 0.0]] for _ in range(3)]
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "crowded")
        post(http, f"/sessions/{sid}/data", steps)
        estimate = http.get(f"/sessions/{sid}/estimate", headers=AUTH).json()
    page = open_page(browser, f"{svc.url}/sessions/{sid}/view", errors)
    page.wait_for_selector('#landmarks [data-landmark="39"]')
    settled(page)  # the labels are thinned for the view the page settles on
    shown = shown_label_boxes(page)
    assert 0 < len(shown) < 40 and int(cast(str, page.get_attribute("#landmarks", "data-labels"))) == len(shown)
    assert overlapping(shown) == []
    crosses = screen_boxes(page, ".landmark .x")
    assert len(crosses) == 40 and not any(overlap(label, x) for label in shown for x in crosses)  # no id hides an x

    xs, ys = zip(*estimate["landmarks"].values(), strict=True)
    centre = pixel_of(page, (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2)
    while map_size(page)[0] / view_box(page)[2] < 40:  # closer, to about 40 px a metre (e^0.75 a turn)
        wheel(page, *centre, -500)
    left, top, width, height = view_box(page)
    assert contains((left, top, width, height), estimate["landmarks"].values())
    shown = shown_label_boxes(page)
    assert len(shown) == 40 and overlapping(shown) == []
    assert not any(overlap(label, x) for label in shown for x in screen_boxes(page, ".landmark .x"))
    assert errors == []


def test_the_list_links_to_each_sessions_map(browser: BrowserContext, svc: SlamService) -> None:
    errors: list[str] = []
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        ids = {new_session(http, name): name for name in ("first robot", "second robot")}
        second = next(sid for sid, name in ids.items() if name == "second robot")
        post(http, f"/sessions/{second}/data", make_data(N=6, num_landmarks=2, seed=1).data)
    page = open_page(browser, f"{svc.url}/", errors)
    page.wait_for_selector("tr[data-session]")
    assert set(page.eval_on_selector_all("tr[data-session]", "rows => rows.map(r => r.dataset.session)")) == set(ids)
    assert page.text_content(f'tr[data-session="{second}"] td:nth-child(4)') == "point, world 100, noise 2 / 2 (seed)"
    page.click("text=second robot")
    page.wait_for_selector('#trajectory[data-poses="6"]')
    assert page.url == f"{svc.url}/sessions/{second}/view"
    assert page.text_content("#title") == "second robot"
    assert errors == []


def test_the_pages_ask_for_the_key_and_send_it_only_in_a_header(browser: BrowserContext, svc: SlamService) -> None:
    """The service refuses the page's data requests without the key; the router only watches."""
    seen: list[tuple[str, str | None]] = []

    def watch(route: Route) -> None:
        request = route.request
        seen.append((request.url, request.headers.get("authorization")))
        return route.continue_()

    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "keyed")
        post(http, f"/sessions/{sid}/data", make_data(N=5, num_landmarks=2, seed=2).data)
    browser.route(lambda url: url.startswith(f"{svc.url}/sessions") and not url.endswith("/view"), watch)
    page = open_page(browser, f"{svc.url}/sessions/{sid}/view", [], key=None)
    page.wait_for_selector("#key-form:not([hidden])")
    assert "needs an access key" in cast(str, page.text_content("#key-form"))
    page.fill("#key-form input", "a wrong key")
    page.click("#key-form button")
    page.wait_for_selector("#key-form:not([hidden]) >> text=refused")
    page.fill("#key-form input", SECRET)
    page.click("#key-form button")
    page.wait_for_selector('#trajectory[data-poses="5"]')
    assert page.is_hidden("#key-form")

    assert seen and all(SECRET not in url and "wrong" not in url for url, _ in seen)
    assert seen[0][1] is None  # the first request went without a key: the page held none
    assert seen[-1][1] == f"Bearer {SECRET}"


def test_a_session_too_large_for_dense_omega_says_so(browser: BrowserContext, service: ServiceFactory) -> None:
    svc = service(env={"SLAM_API_KEYS": f"viewer:{SECRET}", "SLAM_INFORMATION_LIMIT": "10"})
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "too large")
        post(http, f"/sessions/{sid}/data", make_data(N=12, num_landmarks=2, seed=5).data)
    page = open_page(browser, f"{svc.url}/sessions/{sid}/view", [])
    page.wait_for_selector('#trajectory[data-poses="12"]')
    page.wait_for_selector("#information:not([hidden])")
    assert "Not drawn" in cast(str, page.text_content("#information .note"))
    assert "up to 10" in cast(str, page.text_content("#information"))
    assert page.is_hidden("#omega") and page.is_hidden("#xi")


def test_a_missing_session_says_so(browser: BrowserContext, svc: SlamService) -> None:
    page = open_page(browser, f"{svc.url}/sessions/no-such-session/view", [])
    page.wait_for_selector("#status.error")
    assert "no such session" in cast(str, page.text_content("#status"))


def test_the_pages_are_served_without_a_key_and_hold_no_data(svc: SlamService) -> None:
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "private name")
        for path in ("/", f"/sessions/{sid}/view", "/static/view.js", "/static/style.css"):
            answer = http.get(path)
            assert answer.status_code == 200, path
            assert sid not in answer.text and "private name" not in answer.text
        assert http.get("/static/../routes.py").status_code == 404
        assert http.get("/static/view.html").status_code == 404  # pages only at their own addresses


@pytest.mark.parametrize("height", [480, 700, 1100])
def test_omega_and_xi_are_in_sight_beside_the_map_at_any_window_height(
    browser: BrowserContext, svc: SlamService, height: int
) -> None:
    errors: list[str] = []
    world = make_data(N=8, num_landmarks=4, seed=2)
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = new_session(http, "small")
        post(http, f"/sessions/{sid}/data", world.data)
    page = open_page(browser, f"{svc.url}/sessions/{sid}/view", errors)
    page.set_viewport_size({"width": 1300, "height": height})
    page.wait_for_selector('#omega[data-annotated="true"]')
    window, scroll, heatmaps, shown = page.evaluate("""() => {
        const box = document.querySelector('.heatmaps').getBoundingClientRect();
        return [innerHeight, document.scrollingElement.scrollHeight, [box.top, box.bottom],
                getComputedStyle(document.getElementById('omega')).display];
    }""")
    top, bottom = heatmaps
    assert shown != "none" and top < window and bottom <= window  # the heatmaps' box: all in the window
    assert scroll <= window  # the page itself does not scroll: nothing below the fold
    _, map_height = map_size(page)
    assert map_height > 0.35 * window  # and the map keeps most of what is left
    assert errors == []
