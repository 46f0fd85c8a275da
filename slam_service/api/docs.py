"""``/docs`` (Swagger UI) from files installed with the service, not from a CDN.

FastAPI's own page loads its scripts from a CDN and is blank offline, which is
where robots and labs often are. The assets here are the ones the
``fastapi-offline`` package ships (Swagger UI 5, updated with its releases);
nothing on the page asks for an address off this service. There is no
``/redoc``: ReDoc loads its logo from redoc.ly whatever it is given, and
``/docs`` and ``/openapi.json`` already say everything it would.
"""

from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, HTTPException, Request
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse

ASSETS = Path(fastapi_offline.__file__).with_name("static")
FILES = frozenset({"swagger-ui-bundle.js", "swagger-ui.css", "favicon.png"})
OAUTH2_REDIRECT = "/docs/oauth2-redirect"
OPENAPI = "/openapi.json"
# Swagger UI's validator badge is an image from validator.swagger.io: off, as every other outside request.
SWAGGER_PARAMETERS = {"validatorUrl": None}

router = APIRouter(include_in_schema=False)


@router.get(OPENAPI)
async def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())  # FastAPI builds it once and keeps it


@router.get("/docs")
async def swagger_ui(request: Request) -> HTMLResponse:
    root = request.scope.get("root_path", "")  # behind a path prefix, as FastAPI's own page
    assets = f"{root}/docs/assets"
    return get_swagger_ui_html(
        openapi_url=root + OPENAPI,
        title=f"{request.app.title} - Swagger UI",
        swagger_js_url=f"{assets}/swagger-ui-bundle.js",
        swagger_css_url=f"{assets}/swagger-ui.css",
        swagger_favicon_url=f"{assets}/favicon.png",
        oauth2_redirect_url=OAUTH2_REDIRECT,
        swagger_ui_parameters={**SWAGGER_PARAMETERS, **(request.app.swagger_ui_parameters or {})},
    )


@router.get(OAUTH2_REDIRECT)
async def swagger_ui_oauth2_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/docs/assets/{name}")
async def asset(name: str) -> FileResponse:
    if name not in FILES:
        raise HTTPException(404, f"no file {name!r}")
    return FileResponse(ASSETS / name)
