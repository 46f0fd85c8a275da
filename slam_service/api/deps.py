"""What routes get from the app: its settings, its sessions (set up in the lifespan), who asks."""

from __future__ import annotations

from fastapi import Depends, Request
from fastapi.security import HTTPBearer

from ..config import Config
from ..limits import Limits
from ..sessions import Registry

# Only for the OpenAPI document (the "Authorize" button of /docs); Keys reads the header.
_bearer = HTTPBearer(auto_error=False, description="a secret of SLAM_API_KEYS, unless the service runs open")


# async: a plain attribute read, so it need not cost a trip to the thread pool
async def registry(request: Request) -> Registry:
    return request.app.state.registry


async def config(request: Request) -> Config:
    return request.app.state.config


async def limits(request: Request) -> Limits:
    return request.app.state.config.limits


async def tenant(request: Request, _: object = Depends(_bearer)) -> str:
    """The tenant of the request's key (401 without one); the open service's with no keys configured."""
    found = request.app.state.keys.tenant(request.headers.get("authorization"))
    request.state.tenant = found  # for the request's log line
    return found
