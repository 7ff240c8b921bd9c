from __future__ import annotations

import subprocess
import sys

import pytest

from autoland.config import ConfigError
from autoland.params import load_config


def _write(tmp_path, text):
    path = tmp_path / "user.yaml"
    path.write_text(text)
    return path


def test_defaults_load_with_the_papers_gains():
    config = load_config()
    assert (config.control.approach.kp, config.control.approach.ki, config.control.approach.kd) == (0.4, 0.001, 0.01)
    assert config.marker.id == 586 and config.marker.size_m == 0.13


def test_user_file_overrides_one_key(tmp_path):
    config = load_config(_write(tmp_path, "control:\n  climb_height_m: 2.0\n"))
    assert config.control.climb_height_m == 2.0
    assert config.control.approach.kp == 0.4


@pytest.mark.parametrize(
    "text, expected",
    [
        ("control:\n  bogus: 1\n", "control.bogus: unknown key"),
        ("control:\n  climb_height_m: high\n", "control.climb_height_m: expected a number, got 'high'"),
        ("control:\n  approach: {kp: -0.4}\n", "control.approach.kp: must be >= 0, got -0.4"),
        ("marker:\n  size_m: 0\n", "marker.size_m: must be > 0, got 0"),
        ("vision:\n  pose_solver: magic\n", "vision.pose_solver: expected one of"),
        ("estimator:\n  height_weight_vision: 0.5\n", "weights must sum to 1"),
        ("- a list\n", "expected a mapping at the top level"),
        ("control: [\n", "not valid YAML"),
    ],
)
def test_mistakes_are_one_line_naming_file_and_key(tmp_path, text, expected):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert expected in message
    assert str(path) in message
    assert "\n" not in message


def test_cli_prints_a_config_error_as_one_line(tmp_path):
    path = _write(tmp_path, "control:\n  bogus: 1\n")
    result = subprocess.run(
        [sys.executable, "-m", "autoland", "config", "show", "--config", str(path)],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode != 0
    assert result.stderr.strip().count("\n") == 0
    assert "control.bogus: unknown key" in result.stderr
    assert "Traceback" not in result.stderr
