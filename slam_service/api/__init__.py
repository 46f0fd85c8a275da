"""The HTTP interface (FastAPI): app factory, routes, wire schemas, error answers."""

from .app import create_app

__all__ = ["create_app"]
