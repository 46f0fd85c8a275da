import json
import os
from pathlib import Path

import pytest

DATA = Path(os.environ.get("SLAM_DATA", Path(__file__).resolve().parents[4] / "shared" / "data")) / "se2"
if not DATA.exists():
    DATA = Path("/work/shared/data/se2")

SETTINGS_KEYS = ("model", "initial_pose", "prior_noise", "motion_noise", "measurement_noise", "loop_closure_noise")


def load(name: str) -> tuple[dict, list[dict]]:
    path = DATA / f"{name}.jsonl"
    if not path.exists():
        pytest.skip(f"{path} not found")
    header, *lines = path.read_text().splitlines()
    raw = json.loads(header)
    return {k: raw[k] for k in SETTINGS_KEYS if k in raw}, [json.loads(line) for line in lines]
