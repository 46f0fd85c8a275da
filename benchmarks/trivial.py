"""The yardstick for benchmarks/service.py: a FastAPI endpoint that does no SLAM.

``POST /steps?landmarks=n`` takes a step body of the service's schema and answers
with a body shaped and sized like the service's answer for n landmarks. It is
served by the same ``serve`` as slam-service, so the two differ only in the work.
"""

from __future__ import annotations

import argparse
import random
from functools import cache

from fastapi import FastAPI, Query
from fastapi.responses import JSONResponse

from slam_service.api.schemas import StepIn
from slam_service.cli import serve

app = FastAPI(title="trivial")


@cache
def landmarks(n: int) -> dict[str, list[float]]:
    rng = random.Random(n)  # floats of full precision, as the estimates are
    return {str(1000 + i): [rng.uniform(-300.0, 300.0), rng.uniform(-300.0, 300.0)] for i in range(n)}


@app.get("/healthz")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


@app.post("/steps")
async def step(body: StepIn, n: int = Query(0, alias="landmarks")) -> JSONResponse:
    return JSONResponse({"seq": body.seq, "pose": body.motion, "landmarks": landmarks(n)})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=0)
    args = p.parse_args()
    serve(app, args.host, args.port, name="trivial")


if __name__ == "__main__":
    main()
