"""What routes get from the app: its settings, its sessions (set up in the lifespan), who asks."""

from __future__ import annotations

from fastapi import Request
from fastapi.security import HTTPBearer

from ..config import Config
from ..sessions import Registry, TenantSessions


# async: a plain attribute read, so it need not cost a trip to the thread pool
async def registry(request: Request) -> Registry:
    return request.app.state.registry


async def config(request: Request) -> Config:
    return request.app.state.config


class Key(HTTPBearer):
    """The request's API key as the OpenAPI document shows it (the "Authorize" button of
    /docs), checked by the service's own Keys: one dependency for the key and the
    sessions it reaches, since every dependency costs each request its resolution.
    """

    async def __call__(self, request: Request) -> TenantSessions:  # type: ignore[override]
        """The sessions of the key's tenant (401 without a key); the open service's with no keys configured."""
        tenant = request.app.state.keys.tenant(request.headers.get("authorization"))
        request.state.tenant = tenant  # for the request's log line
        return request.app.state.registry.of(tenant)


sessions = Key(
    scheme_name="HTTPBearer", auto_error=False, description="a secret of SLAM_API_KEYS, unless the service runs open"
)
