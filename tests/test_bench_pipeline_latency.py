"""`autoland bench latency` on a tiny sample: a short real-time dry run against the simulated drone."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from autoland.bench import latency
from autoland.cli import main
from autoland.params import load_config


@pytest.mark.slow
def test_dry_run_latency_splits_into_its_parts(tmp_path):
    out = tmp_path / "latency.json"
    result = CliRunner().invoke(main, ["bench", "latency", "--flights", "1", "--dry-run-s", "1.2", "--json", str(out)])
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    stats = document["latency"]
    assert stats["n"] >= 15  # ~30 fps over real sockets for a second
    assert stats["p50_ms"] <= stats["p95_ms"] <= stats["max_ms"]
    parts = document["parts"]
    assert set(parts) == set(latency.PARTS) and parts["vision"]["n"] >= 0.9 * stats["n"]
    # Each frame's latency is the sum of its parts, so the means add up.
    if parts["vision"]["n"] == stats["n"]:
        assert sum(parts[name]["mean_ms"] for name in latency.PARTS) == pytest.approx(stats["mean_ms"], abs=0.01)
    # The control loop takes a result at the latest one control period after it is ready.
    assert parts["wait_tick"]["max_ms"] <= 1000 * load_config().station.control_period_s + 50
    assert document["event_driven_bound"]["p95_ms"] <= stats["max_ms"]
    assert document["flights"][0]["frames_processed"] >= stats["n"]
    assert "arrival → datagram sent" in result.output
