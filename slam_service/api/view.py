"""The map pages: ``GET /`` (the sessions) and ``GET /sessions/{id}/view`` (one map).

They are HTML and scripts only and hold no data, so they are served without a
key; the scripts ask the user for the key and send it with their data requests.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

STATIC = Path(__file__).with_name("static")
ASSETS = frozenset(path.name for path in STATIC.iterdir() if path.suffix in (".css", ".js"))
HEADERS = {
    "Cache-Control": "no-cache",  # revalidate, so an upgraded service never runs yesterday's script
    # Landmark ids come from clients; should one ever reach the page as markup, it could not run.
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:",  # data: for the empty favicon
}

router = APIRouter(include_in_schema=False)


def _file(name: str) -> FileResponse:
    return FileResponse(STATIC / name, headers=HEADERS)


@router.get("/")
async def sessions_page() -> FileResponse:
    return _file("index.html")


@router.get("/sessions/{session_id}/view")
async def session_page(session_id: str) -> FileResponse:
    return _file("view.html")  # the script reads the id from its own address


@router.get("/static/{name}")
async def asset(name: str) -> FileResponse:
    if name not in ASSETS:
        raise HTTPException(404, f"no file {name!r}")
    return _file(name)
