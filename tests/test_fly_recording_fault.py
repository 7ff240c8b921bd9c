"""A recording that fails during a flight (the file cannot grow: a full disk) is shown at once,
reported in the summary, and does not stop the flight."""

from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys

import pytest

FILE_LIMIT_BYTES = 256 * 1024  # RLIMIT_FSIZE: writes past it fail with EFBIG, as on a full disk


def _file_size_limited() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failing write, not a killed process
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_LIMIT_BYTES, FILE_LIMIT_BYTES))


@pytest.mark.timeout(120)
def test_a_recording_that_fails_mid_flight_is_shown_at_once_and_the_flight_goes_on(tmp_path):
    config = tmp_path / "short.yaml"
    config.write_text("station:\n  dry_run_s: 6.0\n")
    summary_path = tmp_path / "summary.json"
    run = subprocess.run(
        [sys.executable, "-B", "-m", "autoland", "fly", "--sim", "--dry-run", "--config", str(config),
         "--record-dir", str(tmp_path / "flights"), "--summary-json", str(summary_path)],
        capture_output=True, text=True, timeout=110, preexec_fn=_file_size_limited,
    )
    assert run.returncode == 0, run.stderr[-2000:]  # the dry run went on to its end
    lines = run.stderr.splitlines()
    failed = [i for i, line in enumerate(lines) if line.startswith("warning: recording failed:")]
    assert len(failed) == 1, run.stderr[-2000:]
    assert "File too large" in lines[failed[0]]
    done = [i for i, line in enumerate(lines) if line.startswith("DONE:")]
    assert done and failed[0] < done[0], "shown while flying, not only after the flight"
    assert any(line.startswith("DRY_RUN") and line.endswith("REC FAILED") for line in lines[failed[0]:done[0]])
    summary = json.loads(summary_path.read_text())
    recording = summary["recording"]
    assert recording["path"].endswith(".mcap") and recording["path"].startswith(str(tmp_path))
    assert recording["complete"] is False and "File too large" in recording["error"]
