from __future__ import annotations

import pytest

from slam_service.config import Config, ConfigError


def test_environment_then_flags() -> None:
    env = {"SLAM_HOST": "0.0.0.0", "SLAM_PORT": "9000", "SLAM_DB": "env.db", "SLAM_SYNC": "full",
           "SLAM_INFORMATION_LIMIT": "50", "SLAM_ACCESS_LOG": "yes"}
    config = Config.from_env(env, db="flag.db", port=None)
    assert config == Config("0.0.0.0", 9000, "flag.db", "full", 50, True)
    assert Config.from_env({}) == Config()


@pytest.mark.parametrize("name,value", [
    ("SLAM_PORT", "eighty"), ("SLAM_PORT", "70000"), ("SLAM_SYNC", "sometimes"),
    ("SLAM_INFORMATION_LIMIT", "0"), ("SLAM_ACCESS_LOG", "maybe"),
])
def test_bad_values_name_their_variable(name: str, value: str) -> None:
    with pytest.raises(ConfigError, match=name):
        Config.from_env({name: value})
