"""A stand-in for the service's SE(2) sessions, for the map page's tests and benchmark.

It serves the real pages and the SE(2) contract of ``GET /sessions/{id}``
(``"model": "se2"``, no world_size) and ``GET /sessions/{id}/estimate`` (poses
``[x, y, θ]``, ``loop_closures`` ``[[j, k], ...]``; with ``covariance=true`` the
newest pose's 3x3 and each landmark's 2x2) from a dict, on loopback. Once the
service serves SE(2) sessions, the tests should run against it instead.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import uvicorn
from fastapi import FastAPI, HTTPException
from fastapi.responses import JSONResponse

from slam_service.api.view import router as view_router

SID = "se2-session"


SE2_SETTINGS = {"name": "an SE(2) robot", "model": "se2", "motion_noise": [0.1, 0.1, 0.01]}


class StandIn:
    """A session's settings and estimate over HTTP on loopback, beside the service's own pages."""

    def __init__(self, estimate: dict[str, Any], settings: dict[str, Any] = SE2_SETTINGS) -> None:
        self.estimate = estimate
        app = FastAPI()
        app.include_router(view_router)

        @app.get("/sessions/{sid}")
        def session(sid: str) -> dict[str, Any]:
            self._known(sid)
            counts = {"steps": self.estimate["steps"], "poses": len(self.estimate["poses"])}
            return {"id": sid, **settings, "counts": counts}

        @app.get("/sessions/{sid}/estimate")
        def session_estimate(sid: str, covariance: bool = False) -> JSONResponse:  # as is: 10,000 poses encode in ms
            self._known(sid)
            answer = self.estimate if covariance else {k: v for k, v in self.estimate.items() if k != "covariance"}
            return JSONResponse(answer)

        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started:
            assert time.monotonic() < deadline, "the stand-in did not start"
            time.sleep(0.01)
        port = self.server.servers[0].sockets[0].getsockname()[1]
        self.url = f"http://127.0.0.1:{port}"

    @staticmethod
    def _known(sid: str) -> None:
        if sid != SID:
            raise HTTPException(404, f"no session {sid!r}")

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)
