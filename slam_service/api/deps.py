"""What routes get from the app: its settings and its sessions (set up in the lifespan)."""

from __future__ import annotations

from fastapi import Request

from ..config import Config
from ..sessions import Registry


# async: a plain attribute read, so it need not cost a trip to the thread pool
async def registry(request: Request) -> Registry:
    return request.app.state.registry


async def config(request: Request) -> Config:
    return request.app.state.config
