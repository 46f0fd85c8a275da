import json
from pathlib import Path
from typing import Any

import pytest

VICTORIA_PARK = Path(__file__).resolve().parents[2] / "data" / "victoria_park_linear.jsonl"


@pytest.fixture(scope="session")
def victoria_park() -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(header, steps) of the real data set that ships with the project (data/)."""
    header, *lines = VICTORIA_PARK.read_text().splitlines()
    return json.loads(header), [json.loads(line) for line in lines]
