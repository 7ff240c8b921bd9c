"""A field campaign: one folder, one numbered sub-folder per flight.

    CAMPAIGN/
      flight-001/
        config.yaml                     the effective config the flight ran with (the recording holds it too)
        summary.json                    the flight summary (`autoland fly --summary-json`)
        flight-YYYYmmdd-HHMMSS.mcap     the recording (autoland/record/recorder.py)
        flight-YYYYmmdd-HHMMSS.measure.json   the measured touchdown (autoland/field/measure.py)
      flight-002/
        ...

`autoland field fly` fills a folder with `autoland fly` itself (a real drone, or `--sim` in real
time); `fly_lockstep` here flies the simulated drone in simulated time and writes the same files
(for rehearsing a campaign and for the tests). `read_campaign` reads a folder back for the report.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from autoland.config import section_to_dict
from autoland.control.autopilot import Autopilot
from autoland.errors import AutolandError
from autoland.field.measure import (
    Measurement,
    MeasurementError,
    from_sim_truth,
    measure_path,
    read_measurement,
    write_measurement,
)
from autoland.record.metadata import flight_metadata
from autoland.record.recorder import FlightRecorder, flight_file_path
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.station.summary import exit_code, sim_truth

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

FLIGHT_PREFIX = "flight-"
CONFIG_NAME = "config.yaml"
SUMMARY_NAME = "summary.json"
_FLIGHT_FOLDER = re.compile(r"^flight-(\d{3,})$")


class CampaignError(AutolandError, ValueError):
    """A campaign folder or one of its files cannot be used; str() is one line naming it."""


@dataclass
class CampaignFlight:
    name: str  # flight-001
    folder: Path
    recording: Path | None  # the .mcap (None: none was written)
    summary: dict[str, Any]
    config: dict[str, Any]  # the effective config, as a mapping
    measurement: Measurement | None
    exit_code: int | None = None  # what `autoland fly` exits with for it (known only right after the flight)

    @property
    def simulated(self) -> bool:
        """A simulated drone flew it (its summary has the simulated world's `sim_truth`)."""
        return "sim_truth" in self.summary


def flight_folders(campaign: str | Path) -> list[Path]:
    """The numbered flight folders of a campaign, in flight order."""
    campaign = Path(campaign)
    if not campaign.is_dir():
        return []
    found = [(number, p) for p in campaign.iterdir() if p.is_dir() and (number := flight_number(p.name)) is not None]
    return [p for _, p in sorted(found)]


def flight_number(name: str) -> int | None:
    """3 for "flight-003"; None for any other name."""
    match = _FLIGHT_FOLDER.match(name)
    return int(match.group(1)) if match else None


def new_flight_folder(campaign: str | Path) -> Path:
    """The next numbered flight folder (created, with the campaign folder if need be)."""
    campaign = Path(campaign)
    try:
        campaign.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CampaignError(f"{campaign}: cannot create the campaign folder: {exc.strerror or exc}") from None
    folders = flight_folders(campaign)
    number = (flight_number(folders[-1].name) or 0) + 1 if folders else 1
    while True:
        folder = campaign / f"{FLIGHT_PREFIX}{number:03d}"
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            number += 1
        except OSError as exc:
            raise CampaignError(f"{folder}: cannot create the flight folder: {exc.strerror or exc}") from None


def write_config(folder: Path, config: AutolandConfig) -> Path:
    path = folder / CONFIG_NAME
    path.write_text(yaml.safe_dump(section_to_dict(config), sort_keys=False), encoding="utf-8")
    return path


def write_summary(folder: Path, summary: dict) -> Path:
    path = folder / SUMMARY_NAME
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return path


def recording_of(folder: Path) -> Path | None:
    """The flight's recording (the newest .mcap in its folder), or None."""
    recordings = sorted(folder.glob("*.mcap"))
    return recordings[-1] if recordings else None


def _read_json_object(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CampaignError(f"{path}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise CampaignError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def read_flight(folder: Path) -> CampaignFlight:
    summary_path = folder / SUMMARY_NAME
    if not summary_path.is_file():
        raise CampaignError(f"{summary_path}: missing (a flight folder holds its summary)")
    summary = _read_json_object(summary_path)
    config_path = folder / CONFIG_NAME
    try:
        config = yaml.safe_load(config_path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"{config_path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise CampaignError(f"{config_path}: not YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(config, dict):
        raise CampaignError(f"{config_path}: expected a mapping, got {type(config).__name__}")
    recording = recording_of(folder)
    measurement = None
    if recording is not None and measure_path(recording).exists():
        try:
            measurement = read_measurement(measure_path(recording))
        except MeasurementError as exc:
            raise CampaignError(str(exc)) from None
    return CampaignFlight(folder.name, folder, recording, summary, config, measurement)


def read_campaign(campaign: str | Path) -> list[CampaignFlight]:
    """Every flight of a campaign folder, in order; a folder that is not there is one line."""
    campaign = Path(campaign)
    if not campaign.is_dir():
        raise CampaignError(f"{campaign}: no such campaign folder")
    return [read_flight(folder) for folder in flight_folders(campaign)]


def fly_lockstep(campaign: str | Path, config: AutolandConfig, *, seed: int = 0, strategy: str | None = None,
                 max_sim_time_s: float | None = None) -> CampaignFlight:
    """One flight of the simulated drone in simulated time (station/lockstep.py) into the next
    flight folder: its recording, config, summary (with `sim_truth`, as `fly --sim` writes it) and
    the measurement the simulated touchdown gives. The world is `SimWorld(config, seed)`, the one
    `autoland fly --sim --sim-seed SEED` flies in real time."""
    strategy = strategy or config.control.strategy
    folder = new_flight_folder(campaign)
    write_config(folder, config)
    world = SimWorld(config, seed)
    autopilot = Autopilot(config, strategy)
    metadata = flight_metadata(config, drone={"simulated": True, "seed": seed, "marker_id": config.marker.id},
                               mode="lockstep", strategy=strategy)
    recorder = FlightRecorder.from_params(flight_file_path(folder), metadata, config.record)
    try:
        result = LockstepRuntime(config, world, autopilot, recorder=recorder).run(max_time_s=max_sim_time_s)
    finally:
        stats = recorder.close()
    outcome = result.outcome
    summary = dict(result.summary)
    summary.update({
        "result": None if outcome is None else outcome.result,
        "result_reason": None if outcome is None else outcome.reason,
        "recording": {"path": str(recorder.path), "complete": stats.dropped == 0, "error": recorder.error},
        "sim_truth": sim_truth(result.touchdown),
    })
    write_summary(folder, summary)
    measurement = from_sim_truth(summary["sim_truth"])
    if measurement is not None:
        write_measurement(recorder.path, measurement)
    flight = read_flight(folder)
    flight.exit_code = exit_code(outcome)
    return flight
