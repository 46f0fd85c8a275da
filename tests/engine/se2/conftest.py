import json
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[3] / "data" / "se2"  # the data sets that ship with the project

SETTINGS_KEYS = ("model", "initial_pose", "prior_noise", "motion_noise", "measurement_noise", "loop_closure_noise")


def load(name: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    header, *lines = (DATA / f"{name}.jsonl").read_text().splitlines()
    raw = json.loads(header)
    return {k: raw[k] for k in SETTINGS_KEYS if k in raw}, [json.loads(line) for line in lines]
