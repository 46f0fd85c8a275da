"""Debian's chromium driven by Playwright, for the pages' tests and the map's benchmark.

``playwright install`` cannot download browsers here, so the system's chromium
is launched, with a fresh profile and nothing that would phone home. Every
request off loopback is refused and recorded, so that a page that needs the
internet (a CDN, a font) fails its test here as it would fail a robot offline.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import pytest

if TYPE_CHECKING:
    from playwright.sync_api import Route

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def missing() -> str | None:
    """Why the browser cannot run here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    if not os.access(CHROMIUM, os.X_OK):
        return f"{CHROMIUM} is missing (apt-get install -y chromium)"
    return None


LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})


@contextmanager
def chromium(profile: Path, timeout_ms: float = 20_000, refused: list[str] | None = None) -> Iterator[Any]:
    """A Playwright BrowserContext on a fresh profile in ``profile``; requests off loopback go into ``refused``."""
    from playwright.sync_api import sync_playwright

    refused = [] if refused is None else refused

    def loopback_only(route: Route) -> None:
        url = route.request.url
        if urlsplit(url).hostname in LOOPBACK:
            route.fallback()  # to a test's own route, if it set one, else to the server
        else:
            refused.append(url)
            route.abort("internetdisconnected")

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=ARGS, viewport={"width": 1300, "height": 900}
        )
        context.set_default_timeout(timeout_ms)
        context.route("**/*", loopback_only)
        try:
            yield context
        finally:
            context.close()


@pytest.fixture
def refused() -> list[str]:
    """What the test's pages asked for off loopback (refused)."""
    return []


@pytest.fixture
def browser(tmp_path: Path, refused: list[str]) -> Iterator[Any]:
    """The browser for a test (import this fixture); skipped off CI when it cannot run, failed in CI.

    A page that asked for anything off loopback fails the test's teardown.
    """
    why = missing()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the browser test: {why}")
        pytest.skip(why)
    with chromium(tmp_path / "profile", refused=refused) as context:
        yield context
    assert refused == [], f"a page asked for addresses off loopback: {refused}"

