"""`autoland export`: one file per channel, values as recorded."""

from __future__ import annotations

import base64
import csv
import json

import pytest
from click.testing import CliRunner

from autoland.bench.recorder_load import synthetic_flight
from autoland.cli import main
from autoland.record.export import export_recording, flatten
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "flight.mcap"
    with FlightRecorder(path, {"purpose": "export test"}) as rec:
        written = synthetic_flight(rec, duration_s=4.0, seed=5)
    return path, written


def test_flatten_nested_values():
    assert flatten({"a": {"b": [1, 2]}, "c": None, "d": []}) == {"a.b.0": 1, "a.b.1": 2, "c": None, "d": ""}


def test_csv_has_one_file_per_channel_with_every_message(flight, tmp_path):
    path, written = flight
    recording = read_recording(path)
    files = export_recording(recording, tmp_path, "csv")
    assert set(files) == set(recording.channels)
    with open(files["/estimate"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == written["estimate"]
    recorded = recording.values("estimate")
    assert [float(r["position_g_m.0"]) for r in rows] == [v["position_g_m"][0] for _, v in recorded]
    assert [float(r["log_t_s"]) for r in rows] == [t for t, _ in recorded]
    with open(files["/raw/navdata_in"], newline="") as f:
        raw_rows = list(csv.DictReader(f))
    assert [bytes.fromhex(r["data_hex"]) for r in raw_rows] == [m.data for m in recording.topic("navdata_in")]
    with open(files["/control"], newline="") as f:
        control = next(csv.DictReader(f))
    assert control["command.hover"] in ("true", "false") and "command.pitch" in control


def test_jsonl_round_trips_raw_bytes_and_json(flight, tmp_path):
    path, written = flight
    recording = read_recording(path)
    files = export_recording(recording, tmp_path, "jsonl")
    lines = [json.loads(line) for line in files["/raw/video_in"].read_text().splitlines()]
    assert [base64.b64decode(r["data_base64"]) for r in lines] == [m.data for m in recording.topic("video_in")]
    markers = [json.loads(line) for line in files["/marker"].read_text().splitlines()]
    assert len(markers) == written["marker"]
    assert [{k: v for k, v in m.items() if k != "log_t_s"} for m in markers] == [
        v for _, v in recording.values("marker")
    ]


def test_cli_export_and_its_errors(flight, tmp_path):
    path, _ = flight
    runner = CliRunner()
    result = runner.invoke(main, ["export", str(path), "--format", "jsonl", "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "navdata.jsonl").is_file() and (tmp_path / "out" / "raw_at_out.jsonl").is_file()
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"\x89PNG not an mcap")
    result = runner.invoke(main, ["export", str(bogus), "-o", str(tmp_path / "out2")])
    assert result.exit_code == 1
    assert result.output.strip().count("\n") == 0 and "not an MCAP recording" in result.output
