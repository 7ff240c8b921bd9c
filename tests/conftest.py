"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

# Real AR.Drone captures, part of the repository (tests/data/captures/README.md: origin and licences).
CAPTURES_DIR = Path(__file__).resolve().parent / "data" / "captures"


@pytest.fixture
def ardrone_fixtures() -> Path:
    """The folder of real AR.Drone captures."""
    if not CAPTURES_DIR.is_dir():
        pytest.fail(f"the real AR.Drone captures are missing: {CAPTURES_DIR} is not a folder")
    return CAPTURES_DIR


# Modules whose tests run threads, sockets or processes on the wall clock (the simulated drone in real time,
# the link, the live view, a Dask cluster on loopback). On a starved shared machine a stalled thread can miss a
# timing window, so each of their tests is run once more after a failure (pytest-rerunfailures; the summary
# lists every rerun as R). The lock-step, pure and parser tests are never rerun: they are deterministic.
WALL_CLOCK_MODULES = frozenset({
    "test_drone_config", "test_e2e", "test_faults_recording", "test_faults_sim", "test_faults_sim_at_log",
    "test_field_fly", "test_fly", "test_fly_recording_fault", "test_foxglove_channels", "test_foxglove_flight",
    "test_link", "test_link_faults", "test_protocol_conformance", "test_realtime_actions", "test_record",
    "test_replay_flights", "test_sim_protocol", "test_sim_server", "test_sim_server_cli", "test_trials_cluster",
})
RERUNS_ON_THE_WALL_CLOCK = 1
_UNKNOWN = sorted(m for m in WALL_CLOCK_MODULES if not (Path(__file__).parent / f"{m}.py").is_file())
if _UNKNOWN:
    raise RuntimeError(f"tests/conftest.py: WALL_CLOCK_MODULES names no test file: {_UNKNOWN}")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.stem in WALL_CLOCK_MODULES:
            item.add_marker(pytest.mark.flaky(reruns=RERUNS_ON_THE_WALL_CLOCK, reruns_delay=1))


def fixture_file(name: str) -> Path:
    """One capture by file name; a missing capture fails the test, it is never skipped."""
    path = CAPTURES_DIR / name
    if not path.is_file():
        pytest.fail(f"real AR.Drone capture {name} is missing from {CAPTURES_DIR}")
    return path
