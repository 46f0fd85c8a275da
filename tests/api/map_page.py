"""The map page as a test reads it: from its viewBox, its size and what it shows, not from its own code."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:
    from playwright.sync_api import Page


def view_box(page: Page) -> tuple[float, float, float, float]:
    """The map's viewBox: (left, top, width, height) in SVG units, where a world point (x, y) is at (x, -y)."""
    left, top, width, height = map(float, cast(str, page.get_attribute("#map", "viewBox")).split())
    return left, top, width, height


def map_size(page: Page) -> tuple[float, float]:
    """The map's drawing area in pixels (inside its border)."""
    width, height = page.eval_on_selector(  # fractions included: the layout gives the map what is left
        "#map", "m => { const r = m.getBoundingClientRect(); return [r.width - 2 * m.clientLeft, "
        "r.height - 2 * m.clientTop]; }")
    return float(width), float(height)


def world_at(page: Page, px: float, py: float) -> tuple[float, float]:
    """The world point under pixel (px, py) of the map (the viewBox has the element's aspect)."""
    left, top, width, height = view_box(page)
    w, h = map_size(page)
    return left + px * width / w, -(top + py * height / h)


def pixel_of(page: Page, x: float, y: float) -> tuple[float, float]:
    """The map's pixel that shows world point (x, y)."""
    left, top, width, height = view_box(page)
    w, h = map_size(page)
    return (x - left) * w / width, (-y - top) * h / height


def _on_page(page: Page, px: float, py: float) -> tuple[float, float]:
    left, top = page.eval_on_selector(
        "#map", "m => { const r = m.getBoundingClientRect(); return [r.left + m.clientLeft, r.top + m.clientTop]; }"
    )
    return left + px, top + py


def settled(page: Page, quiet: float = 0.25, limit: float = 10.0) -> str | None:
    """The map's viewBox once it has not changed for ``quiet`` seconds: the page may still fit the view to
    its layout after the first draw, which a loaded machine can delay past the first look."""
    last = page.get_attribute("#map", "viewBox")
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        page.wait_for_timeout(quiet * 1000)
        now = page.get_attribute("#map", "viewBox")
        if now == last:
            break
        last = now
    return last


def _wait_for_new_view(page: Page, before: str | None) -> None:
    page.wait_for_function("before => document.getElementById('map').getAttribute('viewBox') !== before", arg=before)


def wheel(page: Page, px: float, py: float, delta: float) -> None:
    """Turn the wheel by ``delta`` (negative: zoom in) over pixel (px, py) of the map; wait for the new view."""
    before = settled(page)
    page.mouse.move(*_on_page(page, px, py))
    page.mouse.wheel(0, delta)
    _wait_for_new_view(page, before)


def drag(page: Page, start: tuple[float, float], end: tuple[float, float]) -> None:
    """Drag the map from pixel ``start`` to pixel ``end``; wait for the new view."""
    before = settled(page)
    page.mouse.move(*_on_page(page, *start))
    page.mouse.down()
    page.mouse.move(*_on_page(page, *end), steps=5)
    page.mouse.up()
    _wait_for_new_view(page, before)


def screen_boxes(page: Page, selector: str) -> list[tuple[float, float, float, float]]:
    """The screen boxes (left, top, right, bottom) of what ``selector`` selects, as the browser laid them out."""
    return [
        tuple(box)
        for box in page.eval_on_selector_all(
            selector,
            "es => es.map(e => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; })",
        )
    ]


def shown_label_boxes(page: Page) -> list[tuple[float, float, float, float]]:
    """The screen boxes of the landmark labels the page shows."""
    return screen_boxes(page, ".landmark text:not(.thinned)")


def overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]  # touching edges do not count


def overlapping(boxes: list[tuple[float, float, float, float]]) -> list[tuple[int, int]]:
    """Pairs of boxes that overlap."""
    return [(i, j) for i, a in enumerate(boxes) for j, b in enumerate(boxes[:i]) if overlap(a, b)]
