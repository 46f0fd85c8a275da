"""/docs renders in a real browser with no network beyond loopback (tests.browser refuses the rest)."""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import httpx
import pytest

from tests.conftest import ServiceFactory

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext

pytest_plugins = ("tests.browser",)  # its fixtures: browser, refused
# the browser tests one after another in one worker: a page's timing suffers when Chromiums share two cores
pytestmark = pytest.mark.xdist_group("browser")


def operations(url: str) -> set[tuple[str, str]]:
    paths = httpx.get(f"{url}/openapi.json").json()["paths"]
    return {(method.upper(), path) for path, item in paths.items() for method in item}


def test_swagger_ui_renders_every_operation_offline(
    browser: BrowserContext, refused: list[str], service: ServiceFactory
) -> None:
    svc = service()
    expected = operations(svc.url)
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{svc.url}/docs")
    page.wait_for_selector(".opblock-summary-path")
    shown = page.eval_on_selector_all(
        ".opblock",
        "blocks => blocks.map(b => [b.querySelector('.opblock-summary-method').textContent,"
        " b.querySelector('.opblock-summary-path').dataset.path])",
    )
    assert {tuple(pair) for pair in shown} == expected and len(shown) == len(expected)
    assert "Online Graph SLAM" in cast(str, page.text_content(".information-container"))
    page.screenshot(path="/tmp/docs.png")
    assert refused == [] and errors == []


def test_there_is_no_redoc(service: ServiceFactory) -> None:
    assert httpx.get(f"{service().url}/redoc").status_code == 404  # its logo would come from redoc.ly


def test_the_docs_assets_are_served_from_the_installed_package(service: ServiceFactory) -> None:
    svc = service()
    with httpx.Client(base_url=svc.url) as http:
        page = http.get("/docs").text
        assert "cdn" not in page.lower() and "/docs/assets/swagger-ui-bundle.js" in page
        script = http.get("/docs/assets/swagger-ui-bundle.js")
        assert script.status_code == 200 and "SwaggerUIBundle" in script.text
        assert http.get("/docs/assets/../docs.py").status_code == 404
        assert http.get("/docs/assets/core.py").status_code == 404
