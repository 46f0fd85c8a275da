"""Debian's chromium driven by Playwright, for the map's tests and its benchmark.

``playwright install`` cannot download browsers here, so the system's chromium
is launched, with a fresh profile and nothing that would phone home.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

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


@contextmanager
def chromium(profile: Path, timeout_ms: float = 20_000) -> Iterator:
    """A Playwright BrowserContext on a fresh profile in ``profile``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=ARGS, viewport={"width": 1300, "height": 900}
        )
        context.set_default_timeout(timeout_ms)
        try:
            yield context
        finally:
            context.close()
