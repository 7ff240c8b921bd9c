"""Field campaigns (autoland/field/, `autoland field`): the campaign folder, measured touchdowns
(`field measure`, the prompt, the stored file), the report's Table 1 per config variant; and a
campaign of simulated lock-step flights whose report agrees with the flights' own files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.cli import main
from autoland.config import section_to_dict
from autoland.control.outcome import on_marker_verdict
from autoland.field.campaign import (
    flight_folders,
    fly_lockstep,
    new_flight_folder,
    read_campaign,
    write_config,
    write_summary,
)
from autoland.field.measure import (
    MAX_DISTANCE_CM,
    Measurement,
    MeasurementError,
    checked,
    measure_path,
    prompt_measurement,
    read_measurement,
    write_measurement,
)
from autoland.field.report import build_field_report, config_difference, group_variants, markdown_field_table
from autoland.params import load_config

KP_OVERRIDE = {"control": {"predictive": {"kp": 1.2}}}


def _config(**overrides):
    overrides.setdefault("control", {})["strategy"] = "predictive"
    overrides.setdefault("station", {})["lockstep_frame_stride"] = 2  # half the frames: faster, still lands
    return load_config(overrides=overrides)


def _fake_flight(campaign: Path, config, *, duration_s=9.0, result="landed", on_marker=True, vision_hz=30.0,
                 measured: tuple[float, float] | None = None, simulated=False) -> Path:
    """A flight folder as `field fly` leaves it, without flying: an empty .mcap stands for the recording."""
    folder = new_flight_folder(campaign)
    write_config(folder, config)
    summary = {"landed": result == "landed", "on_marker": on_marker, "final_error_m": 0.02, "yaw_error_deg": 1.0,
               "duration_s": duration_s, "vision_hz": vision_hz, "result": result}
    if simulated:
        summary["sim_truth"] = {"distance_m": 0.01, "yaw_deg": 0.5, "descent_speed_m_s": 0.3, "cause": "emergency"}
    write_summary(folder, summary)
    recording = folder / "flight-20260101-000000.mcap"
    recording.write_bytes(b"")
    if measured is not None:
        write_measurement(recording, checked(*measured))
    return recording


def _report_json(campaign: Path, *extra: str) -> dict:
    result = CliRunner().invoke(main, ["field", "report", str(campaign), "--json", *extra])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


# ------------------------------------------------------------------------------ measurements


def test_field_measure_round_trip_and_replace(tmp_path):
    recording = _fake_flight(tmp_path / "c", _config())
    run = CliRunner().invoke(main, ["field", "measure", str(recording), "--distance-cm", "3.5", "--yaw-deg", "-4",
                                    "--note", "left skid on the edge"])
    assert run.exit_code == 0, run.output
    stored = read_measurement(measure_path(recording))
    assert (stored.distance_cm, stored.yaw_deg, stored.note, stored.source) == (3.5, -4.0, "left skid on the edge",
                                                                                "operator")
    assert stored.distance_m == pytest.approx(0.035)
    assert measure_path(recording).name == recording.stem + ".measure.json"
    # Its flight folder names it too; a second measurement replaces the first.
    again = CliRunner().invoke(main, ["field", "measure", str(recording.parent), "--distance-cm", "6",
                                      "--yaw-deg", "1"])
    assert again.exit_code == 0 and "replaced" in again.output
    assert read_measurement(measure_path(recording)).distance_cm == 6.0


@pytest.mark.parametrize(("args", "field", "value"), [
    (["--distance-cm", "abc", "--yaw-deg", "1"], "--distance-cm", "abc"),
    (["--distance-cm", "-2", "--yaw-deg", "1"], "--distance-cm", "-2"),
    (["--distance-cm", "2", "--yaw-deg", "200"], "--yaw-deg", "200"),
    (["--distance-cm", "nan", "--yaw-deg", "1"], "--distance-cm", "nan"),
])
def test_field_measure_bad_value_is_one_line_naming_file_field_value(tmp_path, args, field, value):
    recording = _fake_flight(tmp_path / "c", _config())
    run = CliRunner().invoke(main, ["field", "measure", str(recording), *args])
    assert run.exit_code == 1
    assert run.output.count("\n") == 1 and run.output.startswith("autoland: error: ")
    assert str(recording) in run.output and field in run.output and value in run.output
    assert not measure_path(recording).exists()


def test_field_measure_needs_a_recording(tmp_path):
    run = CliRunner().invoke(main, ["field", "measure", str(tmp_path / "nope.mcap"), "--distance-cm", "1",
                                    "--yaw-deg", "1"])
    assert run.exit_code == 1 and run.output.count("\n") == 1 and "no such recording" in run.output


def test_a_bad_stored_measurement_names_file_and_field(tmp_path):
    recording = _fake_flight(tmp_path / "c", _config(), measured=(1.0, 1.0))
    measure_path(recording).write_text(json.dumps({"distance_cm": "far", "yaw_deg": 1}), encoding="utf-8")
    run = CliRunner().invoke(main, ["field", "report", str(tmp_path / "c"), "--predict-trials", "0"])
    assert run.exit_code == 1 and run.output.count("\n") == 1
    assert str(measure_path(recording)) in run.output and "distance_cm" in run.output and "far" in run.output


@pytest.mark.parametrize(("name", "text", "expected"), [
    ("summary.json", "{not json", "not JSON"),
    ("summary.json", "[1, 2]", "expected a JSON object"),
    ("config.yaml", "control: [unclosed", "not YAML"),
    ("config.yaml", "- a list", "expected a mapping"),
])
def test_a_damaged_flight_folder_is_one_line_naming_the_file(tmp_path, name, text, expected):
    recording = _fake_flight(tmp_path / "c", _config(), measured=(1.0, 1.0))
    (recording.parent / name).write_text(text, encoding="utf-8")
    run = CliRunner().invoke(main, ["field", "report", str(tmp_path / "c"), "--predict-trials", "0"])
    assert run.exit_code == 1 and run.output.count("\n") == 1, run.output
    assert str(recording.parent / name) in run.output and expected in run.output


_TEXT = st.one_of(st.text(max_size=30), st.floats(allow_nan=True, allow_infinity=True), st.integers(), st.none(),
                  st.booleans())


@settings(max_examples=200, deadline=None)
@given(distance=_TEXT, yaw=_TEXT)
def test_checked_accepts_in_range_numbers_and_rejects_the_rest_in_one_line(distance, yaw):
    try:
        measurement = checked(distance, yaw, where="F.mcap", names=("--distance-cm", "--yaw-deg"))
    except MeasurementError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("F.mcap: ")
        assert "--distance-cm" in text or "--yaw-deg" in text
        return
    assert math.isfinite(measurement.distance_cm) and 0 <= measurement.distance_cm <= MAX_DISTANCE_CM
    assert math.isfinite(measurement.yaw_deg) and -180 <= measurement.yaw_deg <= 180
    if isinstance(distance, str):
        assert measurement.distance_cm == float(distance.strip())


@settings(max_examples=100, deadline=None)
@given(data=st.dictionaries(st.sampled_from(["distance_cm", "yaw_deg", "note", "source", "measured_utc", "x"]),
                            _TEXT, max_size=6))
def test_reading_any_json_object_gives_a_measurement_or_one_line(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("m") / "F.measure.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    try:
        measurement = read_measurement(path)
    except MeasurementError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))
        return
    assert isinstance(measurement, Measurement)
    assert {"distance_cm", "yaw_deg"} <= set(data)


@settings(max_examples=100, deadline=None)
@given(distance=st.floats(0, MAX_DISTANCE_CM), yaw=st.floats(-180, 180),
       note=st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF), max_size=40))
def test_write_then_read_is_the_same_measurement(tmp_path_factory, distance, yaw, note):
    recording = tmp_path_factory.mktemp("r") / "F.mcap"
    measurement = checked(distance, yaw, note=note, measured_utc="2026-01-01T00:00:00+00:00")
    write_measurement(recording, measurement)
    assert read_measurement(measure_path(recording)) == measurement


def test_prompt_asks_again_after_a_bad_value_and_skips_on_enter():
    told: list[str] = []
    answers = iter(["two", "2.5", "190", "-3", " wind from the left "])
    measurement = prompt_measurement(lambda q: next(answers), told.append, where="F.mcap")
    assert measurement is not None
    assert (measurement.distance_cm, measurement.yaw_deg, measurement.note) == (2.5, -3.0, "wind from the left")
    assert len(told) == 2 and "two" in told[0] and "190" in told[1]
    assert prompt_measurement(lambda q: "\n", told.append, where="F.mcap") is None  # Enter: measure later
    assert prompt_measurement(lambda q: None, told.append, where="F.mcap") is None  # end of input


# ------------------------------------------------------------------------------ report


def test_config_difference_names_each_changed_key():
    base = {"control": {"predictive": {"kp": 1.0, "kd": 1.1}, "strategy": "predictive"}, "marker": {"id": 586}}
    other = {"control": {"predictive": {"kp": 1.2, "kd": 1.1}, "strategy": "pid"}, "marker": {"id": 586}, "x": [1]}
    assert config_difference(base, other) == ['control.predictive.kp: 1.0 -> 1.2',
                                              'control.strategy: "predictive" -> "pid"', "x: absent -> [1]"]
    assert config_difference(base, base) == []


def test_report_on_an_empty_or_missing_folder_is_one_line(tmp_path):
    for folder in (tmp_path, tmp_path / "missing"):
        run = CliRunner().invoke(main, ["field", "report", str(folder)])
        assert run.exit_code == 1 and run.output.count("\n") == 1, run.output
        assert run.output.startswith("autoland: error: ") and str(folder) in run.output


def test_unmeasured_flights_are_listed_and_left_out(tmp_path):
    campaign = tmp_path / "c"
    base, tuned = _config(), _config(**KP_OVERRIDE)
    _fake_flight(campaign, base, duration_s=10.0, measured=(2.0, 1.0))
    _fake_flight(campaign, base, duration_s=99.0)  # unmeasured: its 99 s must not count
    _fake_flight(campaign, base, duration_s=12.0, measured=(7.0, 1.0))  # too far: a failure
    _fake_flight(campaign, tuned, duration_s=8.0, measured=(1.0, 2.0), on_marker=True)
    _fake_flight(campaign, tuned, duration_s=7.0, measured=(1.0, 9.0), on_marker=True)  # yaw: a failure
    _fake_flight(campaign, tuned, result="marker_lost", duration_s=5.0, measured=(1.0, 1.0), on_marker=False)
    report = _report_json(campaign, "--predict-trials", "0")
    assert report["unmeasured"] == ["flight-002"]
    v1, v2 = report["variants"]
    assert v1["name"] == "base" and v2["name"] == "control.predictive.kp: 1.0 -> 1.2"
    assert v1["flights"] == ["flight-001", "flight-002", "flight-003"]
    assert (v1["measured"]["tests"], v1["measured"]["successes"]) == (2, 1)
    assert v1["measured"]["landing_time_s_mean"] == 10.0 and v1["measured"]["final_error_m_mean"] == 0.02
    assert v1["measured"]["failures"] == {"final error > 5 cm": 1}
    assert (v2["measured"]["tests"], v2["measured"]["successes"]) == (3, 1)
    assert v2["measured"]["failures"] == {"marker_lost": 1, "yaw error > 5 deg": 1}
    assert v2["measured"]["station_agreed"] == 2  # it said "on the marker" at 9 deg: wrong once
    assert v1["predicted"] is None and v2["predicted"] is None
    table = CliRunner().invoke(main, ["field", "report", str(campaign), "--predict-trials", "0"]).stdout
    assert "unmeasured, left out of the table: flight-002" in table
    assert "| 1 | The number of autolanding tests | 20 | 2 | – | 3 | – |" in table


def test_the_report_criteria_come_from_its_config(tmp_path):
    campaign = tmp_path / "c"
    _fake_flight(campaign, _config(), measured=(6.0, 1.0))
    loose_yaml = tmp_path / "loose.yaml"
    loose_yaml.write_text("control:\n  outcome:\n    on_marker_error_m: 0.08\n", encoding="utf-8")
    assert _report_json(campaign, "--predict-trials", "0")["variants"][0]["measured"]["successes"] == 0
    loose = _report_json(campaign, "--predict-trials", "0", "--config", str(loose_yaml))
    assert loose["variants"][0]["measured"]["successes"] == 1 and loose["criteria"]["on_marker_error_m"] == 0.08


def test_simulated_and_real_flights_of_one_config_are_two_variants(tmp_path):
    campaign = tmp_path / "c"
    _fake_flight(campaign, _config(), measured=(1.0, 1.0))
    _fake_flight(campaign, _config(), measured=(1.0, 1.0), simulated=True)
    variants = group_variants(read_campaign(campaign))
    assert [(v.simulated, v.name, len(v.flights)) for v in variants] == [(False, "base", 1), (True, "base", 1)]
    table = markdown_field_table(build_field_report(read_campaign(campaign), _config().control.outcome))
    assert "V1 flown" in table and "V2 (sim) flown" in table


def test_field_fly_refuses_the_options_the_campaign_sets(tmp_path):
    for args in (["--summary-json", str(tmp_path / "s.json")], ["--no-record"], ["--dry-run"]):
        run = CliRunner().invoke(main, ["field", "fly", str(tmp_path / "c"), "--sim", *args])
        assert run.exit_code == 1 and run.output.count("\n") == 1 and args[0] in run.output
    run = CliRunner().invoke(main, ["field", "fly", str(tmp_path / "c"), "--lockstep", "--host", "10.0.0.9"])
    assert run.exit_code == 1 and "--host" in run.output
    assert flight_folders(tmp_path / "c") == []


# ------------------------------------------------------------------------------ flown campaigns


def _expected_from_files(campaign: Path, criteria) -> dict[str, dict]:
    """Per variant (by its flights' config.yaml), Table 1's numbers from summary.json and the
    measurement files alone, computed here independently of autoland/field/report.py."""
    groups: dict[str, list[tuple[dict, dict]]] = {}
    for folder in sorted(campaign.glob("flight-*")):
        config = yaml.safe_load((folder / "config.yaml").read_text(encoding="utf-8"))
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        measure = json.loads(next(folder.glob("*.measure.json")).read_text(encoding="utf-8"))
        groups.setdefault(json.dumps(config, sort_keys=True), []).append((summary, measure))
    expected = {}
    for i, flights in enumerate(groups.values()):
        good = [(s, m) for s, m in flights if s["result"] == "landed"
                and all(on_marker_verdict(m["distance_cm"] / 100, m["yaw_deg"], criteria))]
        expected[f"V{i + 1}"] = {
            "tests": len(flights),
            "successes": len(good),
            "final_error_m_mean": sum(m["distance_cm"] / 100 for _, m in good) / len(good) if good else None,
            "landing_time_s_mean": sum(s["duration_s"] for s, _ in good) / len(good) if good else None,
        }
    return expected


@pytest.mark.slow
def test_a_campaign_of_five_simulated_flights_with_two_configs(tmp_path):
    campaign = tmp_path / "campaign"
    base, tuned = _config(), _config(**KP_OVERRIDE)
    flights = [fly_lockstep(campaign, config, seed=seed)
               for config, seed in ((base, 0), (base, 1), (base, 2), (tuned, 3), (tuned, 4))]
    for flight in flights:
        # Each folder: the recording, the effective config (the recording's own), the summary with
        # the simulated truth, and the measurement that truth gives.
        assert flight.recording is not None and flight.recording.stat().st_size > 0
        assert flight.exit_code == (0 if flight.summary["on_marker"] else 7)
        assert flight.measurement is not None and flight.measurement.source == "sim_truth"
        truth = flight.summary["sim_truth"]
        assert flight.measurement.distance_cm == pytest.approx(100 * truth["distance_m"], abs=1e-6)
        assert flight.measurement.yaw_deg == truth["yaw_deg"]
    assert flights[0].config == section_to_dict(base) and flights[3].config == section_to_dict(tuned)
    # The operator re-measures flight 2 farther than the criteria: the report must follow the measurement.
    remeasure = CliRunner().invoke(main, ["field", "measure", str(flights[1].recording), "--distance-cm", "6.5",
                                          "--yaw-deg", "2"])
    assert remeasure.exit_code == 0, remeasure.output

    report = _report_json(campaign, "--predict-trials", "1", "--seed", "7", "--plot", str(tmp_path / "td.png"))
    expected = _expected_from_files(campaign, base.control.outcome)
    assert [v["name"] for v in report["variants"]] == ["base", "control.predictive.kp: 1.0 -> 1.2"]
    assert [v["flights"] for v in report["variants"]] == [[f.name for f in flights[:3]], [f.name for f in flights[3:]]]
    for variant in report["variants"]:
        got, want = variant["measured"], expected[f"V{variant['index']}"]
        assert (got["tests"], got["successes"]) == (want["tests"], want["successes"])
        for key in ("final_error_m_mean", "landing_time_s_mean"):
            assert (got[key] is None) == (want[key] is None)
            if want[key] is not None:
                assert got[key] == pytest.approx(want[key], abs=1e-3)
        predicted = variant["predicted"]
        assert predicted["trials"] == 1 and predicted["seed"] == 7 and predicted["strategy"] == "predictive"
    assert expected["V1"]["successes"] <= 2  # flight-002 was re-measured off the marker
    assert report["variants"][0]["measured"]["failures"].get("final error > 5 cm", 0) >= 1
    assert report["unmeasured"] == []
    assert (tmp_path / "td.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_field_fly_sim_fills_a_flight_folder_in_real_time(tmp_path):
    from autoland.record.reader import read_recording

    campaign = tmp_path / "campaign"
    run = CliRunner().invoke(main, ["field", "fly", str(campaign), "--sim", "--strategy", "predictive"])
    assert run.exit_code in (0, 7), run.output  # fly's own exit code: on the marker, or not by its estimate
    (flight,) = read_campaign(campaign)
    assert flight.summary["result"] == "landed" and run.exit_code == (0 if flight.summary["on_marker"] else 7)
    assert flight.name == "flight-001" and flight.recording is not None
    assert read_recording(flight.recording).config() == flight.config  # config.yaml is what the recording holds
    assert "sim_truth" in flight.summary
    assert flight.measurement is not None and flight.measurement.source == "sim_truth"
    assert flight.measurement.distance_cm == pytest.approx(100 * flight.summary["sim_truth"]["distance_m"])
