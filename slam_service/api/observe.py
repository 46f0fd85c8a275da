"""Every request counted in the metrics and, with SLAM_ACCESS_LOG, logged as one JSON line.

The line holds the time, the method, the route's template, the status, the
duration, the tenant and the limit that refused it: never a header or a raw path
(a client could put anything there, a key too), so never a key.

It is written straight to stderr, which Python line-buffers (one write a request, or a stream's batch):
the logging module's record and handler cost about as much as the engine's whole step.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..metrics import Metrics

_encode = json.JSONEncoder(separators=(",", ":")).encode  # one encoder: json.dumps with options makes one a call
UNMATCHED = "(unmatched)"  # the route of a request no route took (or refused before routing)


def observed(
    metrics: Metrics, access_log: bool, method: str, route: str, answers: Sequence[tuple[int, float, str | None]],
    tenant: str | None,
) -> None:
    """Count answers of one route, each (status, seconds, the limit that refused it), in the metrics and,
    with the access log on, write their lines: a request's one, or a stream's batch at once."""
    metrics.requests(method, route, answers)
    if access_log:
        now = round(time.time(), 3)
        lines = []
        for status, seconds, limit in answers:
            line = {"time": now, "method": method, "path": route, "status": status,
                    "ms": round(seconds * 1000, 3), "tenant": tenant}
            if limit:
                line["limit"] = f"SLAM_{limit.upper()}"
            lines.append(_encode(line) + "\n")
        sys.stderr.write("".join(lines))


class Observe:
    def __init__(self, app: ASGIApp, metrics: Metrics, access_log: bool) -> None:
        self.app = app
        self.metrics = metrics
        self.access_log = access_log

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = 500  # if the app raises, the server answers 500 outside of here

        async def sending(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, sending)
        finally:
            seconds = time.perf_counter() - started
            route = getattr(scope.get("route"), "path", UNMATCHED)
            state = scope.get("state", {})
            observed(self.metrics, self.access_log, scope["method"], route, [(status, seconds, state.get("rejected"))],
                     state.get("tenant"))
