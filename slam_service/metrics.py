"""The service's counters, written out in Prometheus's text format (version 0.0.4).

By hand rather than with prometheus-client: five series, and the format is a
few lines of text; the client library would add a dependency and a global
registry for no more than this.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterable
from http import HTTPStatus

# Seconds. A step takes a fraction of a millisecond; a replay or an fsync much longer.
BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0)
STEP_ROUTE = ("POST", "/sessions/{session_id}/steps")


def reason(status: int, limit: str | None) -> str:
    """Why a request was refused: the limit's variable, else its status in words."""
    if limit:
        return f"SLAM_{limit.upper()}"
    try:
        return HTTPStatus(status).phrase.lower().replace(" ", "_")
    except ValueError:
        return str(status)


def _labels(**labels: object) -> str:
    quoted = (f'{k}="{v!s}"' for k, v in labels.items())  # values are ours: routes, methods, names
    return "{" + ",".join(quoted) + "}"


class Metrics:
    def __init__(self) -> None:
        self._lock = threading.Lock()  # counted from the event loop and the thread pool alike
        self._steps = 0
        self._step_counts = [0] * len(BUCKETS)  # not cumulative: the render adds them up
        self._step_sum = 0.0
        self._step_total = 0
        self._requests: Counter[tuple[str, str, int]] = Counter()
        self._rejected: Counter[tuple[int, str]] = Counter()

    def applied(self, steps: int) -> None:
        """``steps`` new steps are in a session (retries are not counted)."""
        with self._lock:
            self._steps += steps

    def request(self, method: str, route: str, status: int, seconds: float, limit: str | None) -> None:
        self.requests(method, route, [(status, seconds, limit)])

    def requests(self, method: str, route: str, answers: Iterable[tuple[int, float, str | None]]) -> None:
        """Count answers of one route, each (status, seconds, the limit that refused it): a stream's batch
        under one take of the lock."""
        step_route = (method, route) == STEP_ROUTE
        with self._lock:
            for status, seconds, limit in answers:
                self._requests[method, route, status] += 1
                if status >= 400:
                    self._rejected[status, reason(status, limit)] += 1
                if step_route and status == 200:
                    self._step_total += 1
                    self._step_sum += seconds
                    for i, bound in enumerate(BUCKETS):
                        if seconds <= bound:
                            self._step_counts[i] += 1
                            break

    def render(self, sessions: int, engines: int = 0, engine_bytes: int = 0) -> str:
        with self._lock:
            lines = [
                "# HELP slam_sessions Sessions in the store, of every tenant.",
                "# TYPE slam_sessions gauge",
                f"slam_sessions {sessions}",
                "# HELP slam_engines Sessions whose engine this process holds in memory.",
                "# TYPE slam_engines gauge",
                f"slam_engines {engines}",
                "# HELP slam_engine_bytes Bytes the engines this process holds take, as they count them.",
                "# TYPE slam_engine_bytes gauge",
                f"slam_engine_bytes {engine_bytes}",
                "# HELP slam_steps_applied_total Steps stored and applied (a retry is not one).",
                "# TYPE slam_steps_applied_total counter",
                f"slam_steps_applied_total {self._steps}",
                "# HELP slam_step_duration_seconds Time to answer POST .../steps with 200, body read to answer.",
                "# TYPE slam_step_duration_seconds histogram",
            ]
            cumulative = 0
            for bound, count in zip(BUCKETS, self._step_counts, strict=False):
                cumulative += count
                lines.append(f"slam_step_duration_seconds_bucket{_labels(le=f'{bound:g}')} {cumulative}")
            lines += [
                f'slam_step_duration_seconds_bucket{{le="+Inf"}} {self._step_total}',
                f"slam_step_duration_seconds_sum {self._step_sum!r}",
                f"slam_step_duration_seconds_count {self._step_total}",
                "# HELP slam_requests_total Requests answered, by method, route template and status.",
                "# TYPE slam_requests_total counter",
            ]
            for (method, route, status), n in sorted(self._requests.items()):
                lines.append(f"slam_requests_total{_labels(method=method, route=route, status=status)} {n}")
            lines += [
                "# HELP slam_rejected_requests_total Requests answered 4xx or 5xx, by status and reason "
                "(the limit's variable for a limit).",
                "# TYPE slam_rejected_requests_total counter",
            ]
            for (status, why), n in sorted(self._rejected.items()):
                lines.append(f"slam_rejected_requests_total{_labels(status=status, reason=why)} {n}")
        return "\n".join(lines) + "\n"
