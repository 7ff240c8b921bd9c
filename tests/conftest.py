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


def fixture_file(name: str) -> Path:
    """One capture by file name; a missing capture fails the test, it is never skipped."""
    path = CAPTURES_DIR / name
    if not path.is_file():
        pytest.fail(f"real AR.Drone capture {name} is missing from {CAPTURES_DIR}")
    return path
