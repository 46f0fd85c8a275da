"""A table of bad requests against the app in process: each a documented 4xx, none changes anything.

Every field of every route gets the wrong type, NaN, ±Infinity, numbers beyond a
double (1e400, a 400-digit integer) and beyond any world (1e300), negative, zero
and tiny where a value must be positive, empty, too long, too many, missing, and
an extra field; every body gets malformed JSON, raw ``NaN``/``Infinity`` as its
whole text, more than 4 MiB, and the wrong content type; then unknown routes and
wrong methods. After each, the session's estimate,
its step count and the list of sessions are as before.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import httpx

from tests.conftest import AppFactory
from tests.helpers import SETTINGS, new_session

NAN, INF = float("nan"), float("inf")
STEP = {"seq": 1, "measurements": [[1, 1.0, 2.0]], "motion": [1.0, 1.0]}  # the next step, if it were valid
MISSING = object()


class Raw(str):
    """A JSON token written as is: numbers that Python cannot hold as such (1e400, 400 digits)."""


def encode(value: object) -> bytes:
    """JSON as Python writes it (NaN and Infinity included), with each :class:`Raw` token verbatim."""
    raws: list[str] = []

    def mark(v: object) -> object:
        if isinstance(v, Raw):
            raws.append(str(v))
            return f"@raw{len(raws) - 1}@"
        if isinstance(v, list):
            return [mark(x) for x in v]
        if isinstance(v, dict):
            return {k: mark(x) for k, x in v.items()}
        return v

    text = json.dumps(mark(value))
    for i, raw in enumerate(raws):
        text = text.replace(f'"@raw{i}@"', raw)
    return text.encode()


HUGE = {"1e400": Raw("1e400"), "-1e400": Raw("-1e400"), "400-digit int": Raw("1" + "0" * 400)}
NOT_FINITE = {"NaN": NAN, "Infinity": INF, "-Infinity": -INF, **HUGE}
NOT_A_NUMBER = {"string": "1.0", "object": {"x": 1}, "list": [1.0], "bool": True}
NUMBER = {**NOT_A_NUMBER, **NOT_FINITE, "1e300": 1e300}  # 1e300: finite, but no world (SLAM_MAX_COORDINATE)
POSITIVE = {**NUMBER, "negative": -1.0, "zero": 0}
NOISE = {**POSITIVE, "1e-300": 1e-300}  # a weight of 1e300 would swamp every other (SLAM_MIN_NOISE)
BIG_BODY = b"[" + b" " * (4 * 1024 * 1024) + b"]"  # above SLAM_MAX_BODY_BYTES, 4 MiB
# (null is not here: in the point model it is a sighting without an id, which the service decides)
LANDMARK_ID = {
    "empty": "", "float": 1.5, "bool": True, "list": [1], "object": {}, "NaN": NAN,
    "too long": "x" * 129, "lone surrogate": "\ud800", "the service's own form": "~0.1",
}
PAIR = {
    "string": "1,1", "object": {"x": 1}, "number": 1.0, "empty": [], "one": [1.0], "three": [1.0, 1.0, 1.0],
}
BODY_TEXTS = {  # whole bodies that are not a JSON object or list at all
    "raw NaN": b"NaN", "raw Infinity": b"Infinity", "raw -Infinity": b"-Infinity", "raw 1e400": b"1e400",
    "empty": b"", "truncated": b'{"measurements": [', "single quotes": b"{'seq': 0}",
    "trailing garbage": b'{"seq": 0} x', "not UTF-8": b'{"name": "\xff\xfe"}',
    "nested 100000 deep": b"[" * 100_000 + b"]" * 100_000, "5000-digit int": b"1" * 5000,
}
WRONG_TYPES = {"text/plain": "text/plain", "form": "application/x-www-form-urlencoded", "xml": "application/xml"}


@dataclass(frozen=True)
class Case:
    label: str
    method: str
    path: str  # "{sid}" is the session's id
    body: bytes | None = None
    status: int = 422
    names: str | None = None  # what the message must name: the field, where there is one
    content_type: str = "application/json"


def replaced(base: dict[str, Any], field: str, value: object) -> dict[str, Any]:
    """``base`` with ``field`` set to ``value`` (removed if MISSING)."""
    body = {k: v for k, v in base.items() if k != field}
    return body if value is MISSING else {**body, field: value}


def field_cases(
    route: str, path: str, base: dict[str, Any], field: str, values: dict[str, Any], names: str | None = None
) -> Iterator[Case]:
    for label, value in values.items():
        body = encode(replaced(base, field, value))
        yield Case(f"{route} {field}: {label}", "POST", path, body, names=names or field)


def session_cases() -> Iterator[Case]:
    route, path = "create session", "/sessions"
    yield from field_cases(route, path, SETTINGS, "world_size", {**POSITIVE, "null": None})
    for field in ("motion_noise", "measurement_noise"):
        yield from field_cases(route, path, SETTINGS, field, {**NOISE, "null": None})
    models = {"unknown": "laplace", "empty": "", "number": 1, "list": ["seed"], "null": None}
    yield from field_cases(route, path, SETTINGS, "noise_model", models)
    yield from field_cases(route, path, SETTINGS, "initial_pose", {**PAIR, "nested": [[1.0], [2.0]]})
    for i in (0, 1):
        for label, value in NUMBER.items():
            pose: list[object] = [50.0, 50.0]
            pose[i] = value
            body = encode({**SETTINGS, "initial_pose": pose})
            yield Case(f"{route} initial_pose[{i}]: {label}", "POST", path, body, names="initial_pose")
    names = {"too long": "n" * 201, "number": 1, "list": ["a"], "object": {}, "bool": True, "lone surrogate": "\ud800"}
    yield from field_cases(route, path, SETTINGS, "name", names)
    yield from field_cases(route, path, SETTINGS, "colour", {"extra field": "red"})
    yield from body_cases(route, path, [1, "x", None, []])


def step_cases() -> Iterator[Case]:
    route, path = "step", "/sessions/{sid}/steps"
    seqs = {
        "negative": -1, "fraction": 1.5, "string": "1", "bool": True, "list": [1], "object": {},
        "NaN": NAN, "Infinity": INF, "1e400": Raw("1e400"),
    }
    yield from field_cases(route, path, STEP, "seq", seqs)
    measurements = {
        "string": "none", "object": {}, "number": 1, "null": None, "missing": MISSING, "not lists": [1],
        "empty item": [[]],
    }
    measurements |= {"too few": [[1, 1.0]], "too many": [[1, 1.0, 2.0, 3.0, 4.0]], "a string item": ["1,1,2"]}
    yield from field_cases(route, path, STEP, "measurements", measurements)
    for label, value in LANDMARK_ID.items():
        body = {**STEP, "measurements": [[1, 1.0, 2.0], [value, 1.0, 2.0]]}
        yield Case(f"{route} measurements[1][0]: {label}", "POST", path, encode(body), names="measurements[1][0]")
    for index, values in ((1, NUMBER), (2, NUMBER), (3, NOISE)):
        for label, value in values.items():
            item: list[Any] = [1, 1.0, 2.0, 1.0]
            item[index] = value
            body = {**STEP, "measurements": [item[: max(3, index + 1)]]}
            field = f"measurements[0][{index}]"
            yield Case(f"{route} {field}: {label}", "POST", path, encode(body), names=field)
    yield from field_cases(route, path, STEP, "motion", {**PAIR, "null": None, "missing": MISSING})
    for i in (0, 1):
        for label, value in NUMBER.items():
            motion: list[object] = [1.0, 1.0]
            motion[i] = value
            content = encode({**STEP, "motion": motion})
            yield Case(f"{route} motion[{i}]: {label}", "POST", path, content, names=f"motion[{i}]")
    yield from field_cases(route, path, STEP, "motion_noise", NOISE)
    many = {**STEP, "measurements": [[i, 1.0, 1.0] for i in range(1001)]}
    yield Case(f"{route} measurements: too many (1001)", "POST", path, encode(many), 413, "SLAM_MAX_MEASUREMENTS")
    yield from field_cases(route, path, STEP, "moton_noise", {"extra field": 1.0})
    for label, include in {"unknown": "everything", "empty": "", "twice, one bad": "poses&include=x"}.items():
        yield Case(f"{route} ?include: {label}", "POST", f"{path}?include={include}", encode(STEP), names="include")
    yield from body_cases(route, path, [[], 1, "x", None])


def data_cases() -> Iterator[Case]:
    route, path = "data", "/sessions/{sid}/data"
    good = [[[1, 1.0, 2.0]], [1.0, 1.0]]
    entries = {
        "a number": 1, "an object": {}, "empty": [], "one part": [[]], "three parts": [[], [1.0, 1.0], 1.0],
        "NaN dx": [[[1, NAN, 2.0]], [1.0, 1.0]], "1e400 motion": [[], [1.0, Raw("1e400")]],
        "string motion": [[], "1,1"], "empty landmark id": [[["", 1.0, 2.0]], [1.0, 1.0]],
    }
    for label, entry in entries.items():
        # the bad entry after a good one: the good one must not be stored either (all or none)
        yield Case(f"{route} data[1]: {label}", "POST", path, encode([good, entry]), names="data[1]")
    many = [[[], [1.0, 1.0]]] * 10_001
    yield Case(f"{route}: too many steps (10001)", "POST", path, encode(many), 413, "SLAM_MAX_DATA_STEPS")
    yield from body_cases(route, path, [{}, 1, "x", None])


def body_cases(route: str, path: str, not_the_type: list[Any]) -> Iterator[Case]:
    """Bodies of the wrong JSON type, that are no JSON, or that come as another content type."""
    for value in not_the_type:
        yield Case(f"{route} body: {json.dumps(value)}", "POST", path, encode(value), names="body")
    for label, text in BODY_TEXTS.items():
        yield Case(f"{route} body: {label}", "POST", path, text, names="body")
    yield Case(f"{route} body: above 4 MiB", "POST", path, BIG_BODY, 413, "SLAM_MAX_BODY_BYTES")
    valid = encode(STEP if "steps" in path else [] if "data" in path else SETTINGS)
    for label, kind in WRONG_TYPES.items():
        yield Case(f"{route} content type: {label}", "POST", path, valid, 415, "content-type: application/json",
                   content_type=kind)


def query_and_route_cases() -> Iterator[Case]:
    for label, value in {"not a boolean": "maybe", "empty": "", "number": "2"}.items():
        path = f"/sessions/{{sid}}/estimate?covariance={value}"
        yield Case(f"estimate ?covariance: {label}", "GET", path, names="covariance")
    for path in ("/nope", "/sessions/{sid}/nope", "/sessions/{sid}/steps/0", "/session", "/static/nope.js"):
        yield Case(f"unknown route {path}", "GET", path, status=404)
    unknown = "/sessions/" + "0" * 32
    for method, path in [("GET", unknown), ("GET", unknown + "/estimate"), ("POST", unknown + "/data")]:
        yield Case(f"unknown session {method} {path[-9:]}", method, path, encode([]) if method == "POST" else None, 404)
    wrong = [
        ("PUT", "/sessions"), ("PATCH", "/sessions/{sid}"), ("POST", "/sessions/{sid}"),
        ("GET", "/sessions/{sid}/steps"), ("PUT", "/sessions/{sid}/steps"), ("DELETE", "/sessions/{sid}/steps"),
        ("GET", "/sessions/{sid}/data"), ("POST", "/sessions/{sid}/estimate"), ("DELETE", "/sessions/{sid}/estimate"),
        ("POST", "/sessions/{sid}/information"),
        ("POST", "/healthz"), ("DELETE", "/sessions"),
    ]
    for method, path in wrong:
        yield Case(f"wrong method {method} {path}", method, path, encode({}) if method != "GET" else None, 405)


def cases() -> list[Case]:
    return [*session_cases(), *step_cases(), *data_cases(), *query_and_route_cases()]


def state(http: httpx.Client, sid: str) -> tuple[Any, ...]:
    return (
        http.get(f"/sessions/{sid}/estimate").json(),
        http.get(f"/sessions/{sid}").json()["counts"],
        [s["id"] for s in http.get("/sessions").json()],
    )


def problem(http: httpx.Client, sid: str, case: Case) -> str | None:
    """What is wrong with the service's answer to ``case``, or None."""
    headers = {"content-type": case.content_type} if case.body is not None else {}
    answer = http.request(case.method, case.path.format(sid=sid), content=case.body, headers=headers)
    try:
        detail, code = answer.json()["detail"], answer.json()["code"]
    except (ValueError, KeyError, TypeError):
        return f"{answer.status_code}, no JSON detail and code: {answer.text[:200]!r}"
    if not isinstance(code, str) or not code:
        return f"no code: {code!r}"
    if answer.status_code != case.status:
        return f"{answer.status_code} (not {case.status}): {detail}"[:300]
    if not isinstance(detail, str) or not detail:
        return f"no message: {detail!r}"
    if case.names and case.names not in detail:
        return f"message does not name {case.names!r}: {detail}"[:300]
    return None


def test_every_bad_request_is_a_documented_4xx_and_changes_nothing(
    app: AppFactory, figure: Callable[[str, object, str], None]
) -> None:
    table = cases()
    assert len({case.label for case in table}) == len(table)  # each row says what it tries
    with app().client(timeout=30.0) as http:
        sid = new_session(http)
        assert http.post(f"/sessions/{sid}/steps", json={**STEP, "seq": 0}).status_code == 200
        before = state(http, sid)
        failures = []
        for case in table:
            found = [problem(http, sid, case)]
            after = state(http, sid)
            if after != before:
                found.append("changed the session or the list of sessions")
                before = after  # so that the rows after it are judged on their own
            if any(found):
                failures.append(f"{case.label}: " + "; ".join(filter(None, found)))
        # afterwards the session still takes its next step
        assert http.post(f"/sessions/{sid}/steps", json=STEP).status_code == 200
    refused = len(table) - len(failures)
    figure("bad_requests", len(table), f"bad requests tried: {len(table)}, refused as documented: {refused}")
    assert not failures, f"{len(failures)} of {len(table)} bad requests were answered wrongly:\n" + "\n".join(failures)
