"""`autoland decode navdata|video` on the real captures, and its one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from autoland.cli import main
from conftest import fixture_file

FULL = "felixge_node-ar-drone__navdata.bin"
INFLIGHT_DEMO = "frezik_UAV-Pilot__nav_data_dump_js_inflight_demo_500B.bin"
BOOTSTRAP = "bklang_ARbDrone__bootup_packet.bin"
DRONE1_FLYING = "bklang_ARbDrone__flying_packet.bin"
PAVE_68 = "felixge_node-ar-drone__pave-68.bin"
DUMP = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump.bin"
DUMP_BAD = "frezik_UAV-Pilot-ARDrone__ardrone_video_stream_dump_bad_pave.bin"


def run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def assert_one_line_error(result, *fragments: str) -> None:
    assert result.exit_code != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("autoland: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0]
    assert "Traceback" not in result.output + result.stderr


def test_navdata_json_has_exactly_the_documented_fields():
    result = run("decode", "navdata", "--json", str(fixture_file(FULL)))
    assert result.exit_code == 0
    (line,) = result.stdout.strip().splitlines()
    record = json.loads(line)
    assert set(record) == {"sequence", "state", "flags", "vision_flag", "checksum_ok", "demo", "options"}
    assert record["sequence"] == 300711
    assert record["state"] == 0x4F8000D0
    assert "COMMAND_ACK" in record["flags"] and "FLYING" not in record["flags"]
    assert record["vision_flag"] == 1 and record["checksum_ok"] is True
    assert record["demo"] == {
        "ctrl_state_major": 2, "ctrl_state_minor": 0, "battery_pct": 50, "theta_mdeg": 2974.0,
        "phi_mdeg": 550.0, "psi_mdeg": 1933.0, "altitude_mm": 0, "vx_mm_s": pytest.approx(0.0585, abs=1e-4),
        "vy_mm_s": pytest.approx(-0.8818, abs=1e-4), "vz_mm_s": 0.0,
    }  # fmt: skip
    assert record["options"] == list(range(28))


def test_navdata_json_one_object_per_datagram_over_several_files():
    files = [str(fixture_file(name)) for name in (INFLIGHT_DEMO, BOOTSTRAP, DRONE1_FLYING)]
    result = run("decode", "navdata", "--json", *files)
    records = [json.loads(line) for line in result.stdout.strip().splitlines()]
    assert [r["sequence"] for r in records] == [6069, 1, 2621]
    assert records[1]["demo"] is None and records[1]["options"] == []
    assert records[0]["demo"]["altitude_mm"] == 534


def test_navdata_readable_summary():
    result = run("decode", "navdata", str(fixture_file(FULL)), str(fixture_file(DRONE1_FLYING)))
    assert result.exit_code == 0
    assert "sequence 300711" in result.stdout and "0x4F8000D0" in result.stdout
    assert "landed (2/0), battery 50 %" in result.stdout and "theta 2.974 deg" in result.stdout
    assert "27 gps" in result.stdout
    assert "2 raw_measures (raw, 40 B)" in result.stdout  # AR.Drone 1.0 size kept raw


def test_video_json_on_the_68_byte_header_capture():
    result = run("decode", "video", "--json", str(fixture_file(PAVE_68)))
    assert result.exit_code == 0
    report = json.loads(result.stdout)
    assert set(report) == {"frames", "decoded", "resyncs", "bytes_skipped", "width", "height", "headers"}
    assert (report["frames"], report["decoded"], report["width"], report["height"]) == (5, 5, 640, 360)
    assert (report["resyncs"], report["bytes_skipped"]) == (0, 0)
    assert [h["header_size"] for h in report["headers"]] == [68] * 5
    assert report["headers"][0]["frame_type"] == 1 and report["headers"][0]["frame_number"] == 245401
    assert "payload" not in report["headers"][0]


def test_video_json_reports_the_resync_of_the_corrupted_capture():
    clean = json.loads(run("decode", "video", "--json", str(fixture_file(DUMP))).stdout)
    bad = json.loads(run("decode", "video", "--json", str(fixture_file(DUMP_BAD))).stdout)
    assert (clean["frames"], clean["decoded"], clean["resyncs"]) == (24, 24, 0)
    assert (bad["frames"], bad["resyncs"], bad["bytes_skipped"]) == (23, 1, 12325)
    assert bad["headers"] == clean["headers"][1:]


def test_video_readable_summary():
    result = run("decode", "video", str(fixture_file(DUMP)))
    assert result.exit_code == 0
    assert "24 frames, 24 decoded (640x360 gray)" in result.stdout
    assert "273 bytes at the end are an incomplete frame" in result.stdout
    assert "#17081 IDR 12257 B" in result.stdout


def test_bad_files_are_one_line_errors(tmp_path):
    assert_one_line_error(run("decode", "navdata", str(tmp_path / "missing.bin")), "missing.bin", "cannot read")
    assert_one_line_error(run("decode", "navdata", str(tmp_path)), "cannot read")
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    assert_one_line_error(run("decode", "navdata", str(empty)), "empty.bin", "empty")
    assert_one_line_error(run("decode", "video", str(empty)), "empty.bin", "no PaVE frame")
    corrupted = bytearray(fixture_file(FULL).read_bytes())
    corrupted[100] ^= 1
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(corrupted))
    assert_one_line_error(run("decode", "navdata", str(bad)), "bad.bin", "checksum", "byte 2112")
    assert_one_line_error(run("decode", "navdata", str(fixture_file(PAVE_68))), "magic", "byte 0")
    assert_one_line_error(run("decode", "video", str(fixture_file(FULL))), "no PaVE frame")


def test_the_installed_command_exits_non_zero_without_a_traceback(tmp_path):
    process = subprocess.run(
        [sys.executable, "-m", "autoland", "decode", "video", str(tmp_path / "nothing.bin")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert process.returncode == 1
    assert process.stderr.startswith("autoland: error: ") and process.stderr.count("\n") == 1
    assert "Traceback" not in process.stderr
