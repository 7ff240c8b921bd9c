"""`autoland plot`: the panels are there and the lines are the file's data."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from autoland.bench.recorder_load import synthetic_flight
from autoland.cli import main
from autoland.params import load_config
from autoland.record.metadata import flight_metadata
from autoland.record.plot import TIME_PANELS, VIDEO_GAP_S, flight_series, plot_flight
from autoland.record.reader import read_recording
from autoland.record.recorder import FlightRecorder


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = tmp_path_factory.mktemp("plot") / "flight.mcap"
    with FlightRecorder(path, flight_metadata(load_config())) as rec:
        synthetic_flight(rec, duration_s=20.0, seed=9)
    return path


def _lines(fig):
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


def test_figure_has_the_panels_and_draws_the_recorded_values(flight):
    recording = read_recording(flight)
    fig = plot_flight(recording)
    labels = {ax.get_label() for ax in fig.axes}
    assert set(TIME_PANELS) | {"top", "vx_command", "vy_command", "vz_command"} <= labels
    lines = _lines(fig)
    t0 = min(m.t_s for m in recording.messages)
    estimates = recording.values("estimate")
    est_x = lines["estimate_x"]
    assert np.allclose(est_x.get_xdata(), [v["t_s"] - t0 for _, v in estimates])
    assert np.allclose(est_x.get_ydata(), [v["position_g_m"][0] for _, v in estimates])
    assert np.allclose(lines["real_vy"].get_ydata(), [v["velocity_g_m_s"][1] for _, v in estimates])
    fixes = [v for _, v in recording.values("marker") if v["seen"]]
    assert np.allclose(lines["vision_z"].get_ydata(), [v["position_g_m"][2] for v in fixes])
    assert np.allclose(lines["vision_yaw"].get_ydata(), np.degrees([v["yaw_rad"] for v in fixes]))
    nav = recording.values("navdata")
    assert np.allclose(lines["imu_z"].get_ydata(), [v["height_m"] for _, v in nav])
    frames = recording.values("marker")
    assert list(lines["marker_seen"].get_ydata()) == [1.0 if v["seen"] else 0.0 for _, v in frames]
    assert np.allclose(lines["top_estimate"].get_xdata(), [v["position_g_m"][0] for _, v in estimates])
    # The state timeline: one shaded span per recorded transition in every time panel.
    transitions = recording.values("transition")
    x_panel = next(ax for ax in fig.axes if ax.get_label() == "x")
    assert len(x_panel.patches) == len(transitions)


def test_commanded_velocity_follows_the_pcmd_signs(flight):
    recording = read_recording(flight)
    lines = _lines(plot_flight(recording))
    controls = recording.values("control")
    # Synthetic yaw is 0.3 rad then 0; check a sample where the estimate's yaw is ~0.
    i = next(k for k, (_, v) in enumerate(controls) if v["t_s"] - controls[0][1]["t_s"] > 18.0)
    pitch = controls[i][1]["command"]["pitch"]
    assert lines["command_vx"].get_ydata()[i] == pytest.approx(-pitch, abs=1e-9)


def test_cli_writes_a_png(flight, tmp_path):
    out = tmp_path / "fig.png"
    result = CliRunner().invoke(main, ["plot", str(flight), "-o", str(out)])
    assert result.exit_code == 0, result.output
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000


def test_cli_plot_errors_are_one_line(tmp_path):
    runner = CliRunner()
    text = tmp_path / "notes.mcap"
    text.write_text("not a flight")
    result = runner.invoke(main, ["plot", str(text), "-o", str(tmp_path / "x.png")])
    assert result.exit_code == 1 and result.output.strip().count("\n") == 0
    assert "not an MCAP recording" in result.output
    empty = tmp_path / "raw_only.mcap"
    with FlightRecorder(empty, {}) as rec:
        rec.raw("navdata_in", 1.0, b"\x88\x77\x66\x55")
    result = runner.invoke(main, ["plot", str(empty), "-o", str(tmp_path / "y.png")])
    assert result.exit_code == 1 and "no derived channels" in result.output


def test_plot_of_a_recorded_sim_flight_shows_its_data_and_the_video_stall():
    recording = read_recording(Path(__file__).resolve().parent / "data" / "marker_lost.mcap")
    series = flight_series(recording)
    fig = plot_flight(recording)
    lines = _lines(fig)
    fixes = [v for _, v in recording.values("marker") if v["seen"]]
    assert np.allclose(lines["vision_x"].get_ydata(), [v["position_g_m"][0] for v in fixes])
    assert np.allclose(lines["estimate_z"].get_ydata(), [v["position_g_m"][2] for _, v in recording.values("estimate")])
    times = sorted(v["t_capture_s"] for _, v in recording.values("marker"))
    stalls = [(a, b) for a, b in pairwise(times) if b - a > VIDEO_GAP_S]
    assert len(series.video_gaps) == len(stalls) >= 1 and max(b - a for a, b in series.video_gaps) > 1.0
    assert [state for _, _, state in series.states] == [v["state"] for _, v in recording.values("transition")]
    assert series.touchdown_t is not None and series.outcome == "landed"
