"""The map page in a real browser, through the real service: rejected loop closures drawn apart (and toggled),
landmarks the service made up drawn as such.

The sessions are the worlds of tests/api/test_outliers.py (a wrong loop closure the test made) and
tests/api/test_association.py (sightings without ids), so what must be drawn is known without the engine.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import httpx
import pytest

from tests.api import test_association, test_outliers
from tests.conftest import ServiceFactory

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext, Page

pytest_plugins = ("tests.browser",)  # its fixtures: browser, refused
pytestmark = pytest.mark.xdist_group("browser")  # the browser tests one after another in one worker


def segments(page: Page, selector: str) -> list[tuple[float, ...]]:
    """The path's segments "Mx yLx y" as (x0, y0, x1, y1) in world units (the page draws (x, -y))."""
    d = cast(str, page.get_attribute(selector, "d"))
    out: list[tuple[float, ...]] = []
    for part in d.split("M")[1:]:
        (x0, y0), (x1, y1) = (map(float, point.split()) for point in part.split("L"))
        out.append((x0, -y0, x1, -y1))
    return out


def stroke(page: Page, selector: str) -> list[str]:
    return page.eval_on_selector(selector, "e => [getComputedStyle(e).stroke, getComputedStyle(e).strokeDasharray]")


def test_rejected_loop_closures_are_drawn_apart_and_toggled(browser: BrowserContext, service: ServiceFactory) -> None:
    svc = service()
    sent = test_outliers.steps()
    sid = httpx.post(f"{svc.url}/sessions", json=test_outliers.TLS).json()["id"]
    last = 80  # the rest is posted with the page open: the push draws it
    assert httpx.post(f"{svc.url}/sessions/{sid}/data", json=sent[:last], timeout=120).status_code == 200
    errors: list[str] = []
    page = browser.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{svc.url}/sessions/{sid}/view")
    page.wait_for_selector(f'#trajectory[data-poses="{last + 1}"]')
    for k in range(last, len(sent)):
        assert httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": k, **sent[k]}, timeout=60).status_code == 200
    page.wait_for_selector(f'#map[data-fetched="{len(sent)}"]')
    estimate = httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()
    poses = estimate["poses"]
    j, k = test_outliers.FALSE_CLOSURE
    assert estimate["outliers"]["loop_closures"] == [[j, k]]

    (drawn,) = segments(page, "#rejected-closures")  # the one wrong closure, dashed, apart from the others
    assert drawn == pytest.approx((*poses[j][:2], *poses[k][:2]), abs=1e-3)
    assert page.get_attribute("#rejected-closures", "data-count") == "1"
    assert len(segments(page, "#loop-closures")) == len(estimate["loop_closures"]) - 1
    assert page.get_attribute("#loop-closures", "data-count") == str(len(estimate["loop_closures"]) - 1)
    assert (j, k) not in {(round(s[0], 3), round(s[1], 3)) for s in segments(page, "#loop-closures")}
    rejected, accepted = stroke(page, "#rejected-closures"), stroke(page, "#loop-closures")
    assert rejected[0] != accepted[0] and rejected[1] != "none" and accepted[1] == "none"

    k, name = test_outliers.WRONG_SIGHTING  # the wrong sighting: from its pose to the landmark it named, dotted
    assert estimate["outliers"]["measurements"] == [[k, name]]
    (sighting,) = segments(page, "#rejected-sightings")
    assert sighting == pytest.approx((*poses[k][:2], *estimate["landmarks"][name]), abs=1e-3)
    assert stroke(page, "#rejected-sightings")[1] not in ("none", rejected[1])

    assert page.is_visible("#rejected-toggle") and page.locator(".legend .outliers:visible").count() == 2
    assert "1 loop closures, 1 sightings" in cast(str, page.text_content("#stats"))
    page.uncheck("#rejected-toggle input")
    assert page.is_hidden("#rejected-closures") and page.is_hidden("#rejected-sightings")
    assert page.is_visible("#loop-closures")
    page.check("#rejected-toggle input")
    assert page.is_visible("#rejected-closures") and page.is_visible("#rejected-sightings")
    page.uncheck("#loops-toggle input")  # the other toggle leaves the rejected ones alone
    assert page.is_hidden("#loop-closures") and page.is_visible("#rejected-closures")
    assert page.is_hidden(".legend .made-up")  # every landmark here is the client's own
    page.screenshot(path="/tmp/view-outliers.png")
    assert errors == []


def test_a_session_that_decides_no_outliers_shows_no_rejected_toggle(
    browser: BrowserContext, service: ServiceFactory
) -> None:
    svc = service()
    sid = httpx.post(f"{svc.url}/sessions", json={"model": "se2"}).json()["id"]
    assert httpx.post(f"{svc.url}/sessions/{sid}/data", json=test_outliers.steps()[:50], timeout=60).status_code == 200
    page = browser.new_page()
    page.goto(f"{svc.url}/sessions/{sid}/view")
    page.wait_for_selector('#map[data-fetched="50"]')
    assert page.is_hidden("#rejected-toggle") and page.locator(".legend .outliers:visible").count() == 0
    assert page.get_attribute("#rejected-closures", "data-count") == "0"
    assert page.get_attribute("#rejected-sightings", "data-count") == "0"
    assert page.get_attribute("#loop-closures", "data-count") == "3"  # steps 40 and 45: three closures, all drawn


@pytest.mark.parametrize(("settings", "steps"), [(test_association.SETTINGS, test_association.STEPS),
                                                  (test_association.SE2, test_association.SE2_STEPS)],
                         ids=["point", "se2"])
def test_landmarks_the_service_made_up_are_drawn_as_such(
    browser: BrowserContext, service: ServiceFactory, settings: dict[str, Any], steps: list[dict[str, Any]]
) -> None:
    svc = service()
    sid = httpx.post(f"{svc.url}/sessions", json=settings).json()["id"]
    for k, step in enumerate(steps):
        assert httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": k, **step}).status_code == 200
    landmarks = httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()["landmarks"]
    named = {m[0] for step in steps for m in step["measurements"] if m[0] is not None}
    assert named == {"k"}  # the client named k; the service made up the others (~step.sighting)
    made_up_ids = sorted(set(landmarks) - named)
    assert len(made_up_ids) >= 2 and all(i.startswith("~") for i in made_up_ids)
    errors: list[str] = []
    page = browser.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{svc.url}/sessions/{sid}/view")
    page.wait_for_selector(f'#map[data-fetched="{len(steps)}"]')
    made_up = page.eval_on_selector_all("#landmarks .made-up", "gs => gs.map(g => g.dataset.landmark)")
    assert sorted(made_up) == made_up_ids
    assert page.locator('[data-landmark="k"].made-up').count() == 0
    assert page.locator(f'[data-landmark="{made_up_ids[0]}"] .ring').count() == 1
    assert page.locator('[data-landmark="k"] .ring').count() == 0
    mine, theirs = (page.eval_on_selector(f'[data-landmark="{i}"] .x', "x => getComputedStyle(x).stroke")
                    for i in ("k", made_up_ids[0]))
    assert mine != theirs
    assert page.is_visible(".legend .made-up")
    assert f"{len(made_up_ids)} landmarks" in cast(str, page.text_content("#stats"))
    assert "made up by the service" in cast(str, page.text_content(f'[data-landmark="{made_up_ids[-1]}"] title'))
    page.screenshot(path="/tmp/view-made-up.png")
    assert errors == []
