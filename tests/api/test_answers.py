"""How an answer is written: compact UTF-8 JSON whose floats read back as the very floats, never NaN or
Infinity; checked against Python's own json module (the reference encoder Starlette's JSONResponse uses)."""

from __future__ import annotations

import json
import math
import random
import struct

import pytest

from slam_service.api.routes import encode
from tests.conftest import AppFactory
from tests.helpers import SETTINGS, new_session


def floats(count: int, seed: int) -> list[float]:
    """Floats of every exponent and sign, subnormals included: any 64-bit pattern that is finite."""
    rng = random.Random(seed)
    out: list[float] = []
    while len(out) < count:
        x = struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
        if math.isfinite(x):
            out.append(x)
    return [*out, 0.0, -0.0, 1e-7, 1e16, 1e22, 5e-324, 0.1, 123456789.125]


def test_every_float_reads_back_bit_for_bit() -> None:
    xs = floats(20_000, 1)
    back = json.loads(encode(xs))
    assert [struct.pack("<d", x) for x in back] == [struct.pack("<d", x) for x in xs]


def test_an_answer_is_json_as_pythons_encoder_reads_and_writes_it() -> None:
    body = {"seq": 3, "pose": (1.5, -2.25), "landmarks": {"7": (0.1, 3.0), "é→ü": (1e-7, -1e22), "\x1f\"/": (2.0, 0.5)},
            "poses": [[0.0, 0.0], [1.0, 2.0]], "associations": ["7", None, "~3.1"]}
    text = encode(body)
    assert json.loads(text) == json.loads(json.dumps(body))
    assert b" " not in text.replace(b'" ', b"")  # compact: no blank between items
    assert "é→ü".encode() in text  # UTF-8, not escaped


def test_a_landmark_named_nan_or_infinity_is_written_as_named() -> None:
    body = {"landmarks": {"NaN": (1.0, 2.0), "Infinity": (3.0, 4.0), "-Infinity": (5.0, 6.0)}}
    assert json.loads(encode(body)) == {"landmarks": {"NaN": [1.0, 2.0], "Infinity": [3.0, 4.0],
                                                      "-Infinity": [5.0, 6.0]}}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_float_that_json_cannot_hold_is_refused_not_written(bad: float) -> None:
    with pytest.raises(ValueError, match="JSON"):
        encode({"pose": (1.0, bad)})


def test_a_step_answer_and_the_estimate_are_json_of_the_same_floats(app: AppFactory) -> None:
    http = app().client()
    sid = new_session(http)
    step = {"measurements": [[1, 19.46, 23.84], [2, -13.2, 11.71]], "motion": [-12.26, -15.8]}
    answer = http.post(f"/sessions/{sid}/steps", json={"seq": 0, **step})
    assert answer.headers["content-type"] == "application/json"
    assert answer.json()["landmarks"] == http.get(f"/sessions/{sid}/estimate").json()["landmarks"]
    assert answer.json()["landmarks"]["1"] == [SETTINGS["world_size"] / 2 + 19.46, SETTINGS["world_size"] / 2 + 23.84]
