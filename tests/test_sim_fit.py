"""`autoland sim fit`: the flight model fitted back from flights of the simulated drone, and the
sensor fits on the real TUD flight (tests/data/tud/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from autoland.cli import main
from autoland.cli.sim_fit import sim_fit_command
from autoland.params import load_config
from autoland.sim.fit.excitation import fly_excitation
from autoland.sim.fit.identify import assumptions_from, identify
from autoland.sim.fit.readers import (
    read_mocap_csv,
    read_navdata_csv,
    read_recording_flight,
    read_recording_flight_and_config,
    write_flight_csv,
)
from autoland.sim.fit.report import overlay, write_report
from autoland.sim.world import SimWorld

DATA = Path(__file__).resolve().parent / "data"
TUD = DATA / "tud"

# Drawn off the defaults, each a key under sim: (autoland/sim/flight_model.py reads them)
DRAWN = (
    ("dynamics", "tilt_gain_rad_per_unit"),
    ("dynamics", "tilt_time_constant_s"),
    ("dynamics", "command_dead_time_s"),
    ("dynamics", "velocity_per_sin_tilt_m_s"),
    ("dynamics", "velocity_time_constant_s"),
    ("dynamics", "climb_rate_per_gaz_m_s"),
    ("dynamics", "vertical_time_constant_s"),
    ("flight", "altitude_hold_gain_1_s"),
    ("control_yaw_rad_s",),
    ("dynamics", "yaw_rate_time_constant_s"),
    ("dynamics", "hover_brake_time_constant_s"),
    ("sensors", "flow_scale"),
    ("sensors", "flow_noise_m_s"),
    ("sensors", "height_noise_m"),
    ("sensors", "height_lag_s"),
)


def _get(mapping: dict, path: tuple[str, ...]):
    for key in path:
        if key not in mapping:
            return None
        mapping = mapping[key]
    return mapping


def _attr(params, path: tuple[str, ...]):
    for key in path:
        params = getattr(params, key)
    return params


def _drawn_overrides(seed: int) -> dict:
    """Every DRAWN constant of the default config times a factor drawn in [0.75, 1.25]."""
    rng = np.random.default_rng(seed)
    defaults = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "default.yaml").read_text())["sim"]
    sim: dict = {}
    for path in DRAWN:
        node = sim
        for key in path[:-1]:
            node = node.setdefault(key, {})
        node[path[-1]] = float(_get(defaults, path)) * float(rng.uniform(0.75, 1.25))
    return {"sim": sim}


def test_round_trip_fits_back_every_drawn_constant_within_10_percent(tmp_path):
    overrides = _drawn_overrides(seed=31)
    overrides["sim"]["sensors"]["flow_scale_error"] = 0.0  # the drone's flow scale is then the drawn one
    config = load_config(overrides=overrides)
    data = fly_excitation(SimWorld(config, seed=31), seed=31, amplitude=0.15)
    result = identify(data, assumptions_from(load_config().sim))  # starts from the defaults, not the truth
    files = write_report(result, tmp_path, plots=False)
    tree, _ = overlay(result)
    fitted = load_config(files["overlay"])  # the overlay loads as a config
    for path in DRAWN:
        assert _get(tree["sim"], path) is not None, f"{path} not identified: {[a.reason for a in result.axes]}"
        truth = _get(overrides["sim"], path)
        assert _attr(fitted.sim, path) == pytest.approx(truth, rel=0.10), (path, truth)
    # the dead time fitted is the link's delay and the firmware's: the overlay keeps the firmware's part
    total = result.identified()["dead_time_s"].value
    assert total == pytest.approx(config.sim.scenario.command_delay_s + config.sim.dynamics.command_dead_time_s,
                                  rel=0.05)


def test_an_axis_without_excitation_is_left_out_and_said_so(tmp_path):
    config = load_config()
    data = fly_excitation(SimWorld(config, seed=3), seed=3, yaw_amplitude=0.0, steps_per_axis=4)
    result = identify(data, assumptions_from(config.sim))
    yaw = result.axis("yaw")
    assert yaw is not None and not yaw.identified and "no excitation" in yaw.reason
    tree, _ = overlay(result)
    assert "control_yaw_rad_s" not in tree["sim"]
    assert "yaw_rate_time_constant_s" not in tree["sim"].get("dynamics", {})
    assert "tilt_gain_rad_per_unit" in tree["sim"]["dynamics"]  # the other axes still are
    files = write_report(result, tmp_path, plots=False)
    report = json.loads(files["json"].read_text())
    assert any(line.startswith("yaw: no excitation") for line in report["left_out"])
    assert "yaw: no excitation" in files["markdown"].read_text()


def test_tud_flight_sensor_figures_within_20_percent_of_the_measured_ones():
    """docs: ardrone-real-flights figures for this flight: ultrasound residual 7.5 mm, lag 45-70 ms;
    optical flow residual 2.3 / 3.6 cm/s, scale 0.77 / 0.85."""
    nav = read_navdata_csv(TUD / "navdata_excerpt.csv")
    pose = read_mocap_csv(TUD / "optitrack_excerpt.csv")
    from autoland.sim.fit.sensors import fit_altitude, fit_flow

    altitude = fit_altitude(nav, pose)
    flow_x, flow_y = fit_flow(nav, pose)
    assert altitude.identified and flow_x.identified and flow_y.identified

    def value(fit, name):
        estimate = fit.estimate(name)
        assert estimate is not None
        return estimate.value

    assert value(altitude, "height_noise_m") == pytest.approx(0.0075, rel=0.2)
    assert 0.8 * 0.045 <= value(altitude, "height_lag_s") <= 1.2 * 0.070
    # the residual as the figures take it (one bias for the flight), and the simulator's white noise
    # (the bias allowed to wander, as the simulated one does)
    assert value(flow_x, "flow_residual_one_bias_x_m_s") == pytest.approx(0.023, rel=0.2)
    assert value(flow_y, "flow_residual_one_bias_y_m_s") == pytest.approx(0.036, rel=0.2)
    assert value(flow_x, "flow_noise_x_m_s") == pytest.approx(0.023, rel=0.2)
    assert value(flow_y, "flow_noise_y_m_s") == pytest.approx(0.036, rel=0.2)
    assert value(flow_x, "flow_scale_x") == pytest.approx(0.77, rel=0.2)
    assert value(flow_y, "flow_scale_y") == pytest.approx(0.85, rel=0.2)


def test_cli_fits_the_tud_csv_pair_and_writes_overlay_and_report(tmp_path):
    out = tmp_path / "fit"
    result = CliRunner().invoke(sim_fit_command, [
        "--navdata", str(TUD / "navdata_excerpt.csv"), "--mocap", str(TUD / "optitrack_excerpt.csv"),
        "-o", str(out),
    ])
    assert result.exit_code == 0, result.output
    assert "altitude: fitted" in result.output
    for name in ("sim_fit.yaml", "fit_report.md", "fit_report.json", "fit_altitude.png", "fit_flow_x.png"):
        assert (out / name).is_file(), name
    config = load_config(out / "sim_fit.yaml")
    assert config.sim.sensors.height_noise_m == pytest.approx(0.0075, rel=0.2)
    assert config.sim.sensors.height_lag_s == pytest.approx(0.0575, rel=0.5)  # 45-70 ms
    assert config.sim.sensors.flow_scale == pytest.approx(0.81, rel=0.2)  # 0.77 / 0.85
    report = json.loads((out / "fit_report.json").read_text())
    assert {a["axis"] for a in report["axes"]} >= {"altitude", "flow x", "flow y"}
    assert "tilt" not in {a["axis"] for a in report["axes"]}  # no commands: no command response


def test_cli_fits_a_flight_csv_of_commands_beside_motion_capture(tmp_path):
    config = load_config()
    data = fly_excitation(SimWorld(config, seed=5), seed=5, steps_per_axis=4)
    path = tmp_path / "flight.csv"
    assert write_flight_csv(data, path) > 1000
    out = tmp_path / "fit"
    result = CliRunner().invoke(main, ["sim", "fit", "--flight", str(path), "-o", str(out), "--no-plots"])
    assert result.exit_code == 0, result.output
    fitted = load_config(out / "sim_fit.yaml")
    dynamics = config.sim.dynamics
    assert fitted.sim.dynamics.tilt_gain_rad_per_unit == pytest.approx(dynamics.tilt_gain_rad_per_unit, rel=0.02)
    assert fitted.sim.dynamics.velocity_per_sin_tilt_m_s == pytest.approx(dynamics.velocity_per_sin_tilt_m_s,
                                                                          rel=0.05)
    report = json.loads((out / "fit_report.json").read_text())
    assert "altitude" not in {a["axis"] for a in report["axes"]}  # no navdata: no sensors
    assert "sim.dynamics.tilt_gain_rad_per_unit" in result.output


def test_autoland_sim_fit_is_a_sub_command_of_sim(tmp_path):
    result = CliRunner().invoke(main, ["sim", "fit", "--help"])
    assert result.exit_code == 0 and "--navdata" in result.output and "--flight" in result.output


def test_cli_refuses_without_data_and_names_a_bad_file(tmp_path):
    runner = CliRunner()
    nothing = runner.invoke(sim_fit_command, ["-o", str(tmp_path)])
    assert nothing.exit_code != 0 and "nothing to fit" in nothing.output
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0.0,1,2,3,0,0,0,1\n0.1,1,2,oops,0,0,0,1\n")
    refused = runner.invoke(sim_fit_command, ["--mocap", str(bad), "-o", str(tmp_path / "o")])
    assert refused.exit_code != 0
    assert f"{bad}: line 3: field z_m: 'oops' is not a number" in refused.output


def test_a_recorded_simulated_landing_is_fitted_back_to_the_drone_it_flew():
    """tests/data/clean.mcap was flown by the simulated drone of its recorded config: fitted with the
    recording's own assumptions (its flow scale, its link delay), its flight model comes back."""
    data, recorded = read_recording_flight_and_config(DATA / "clean.mcap")
    sim = recorded["sim"]
    dynamics = sim["dynamics"]
    result = identify(data, assumptions_from(load_config(base=recorded).sim))
    found = result.identified()
    assert found["tilt_gain_rad"].value == pytest.approx(dynamics["tilt_gain_rad_per_unit"], rel=0.05)
    assert found["tilt_time_constant_s"].value == pytest.approx(dynamics["tilt_time_constant_s"], rel=0.10)
    dead_time_s = sim["scenario"]["command_delay_s"] + dynamics["command_dead_time_s"]  # link + firmware
    assert found["dead_time_s"].value == pytest.approx(dead_time_s, rel=0.10)
    assert found["yaw_rate_rad_s"].value == pytest.approx(sim["control_yaw_rad_s"], rel=0.05)
    assert found["velocity_time_constant_s"].value == pytest.approx(dynamics["velocity_time_constant_s"], rel=0.10)


def test_recording_gives_the_pcmds_sent_and_the_navdata():
    data = read_recording_flight(DATA / "clean.mcap")
    assert data.commands is not None and data.navdata is not None and data.pose is None
    assert data.commands.hover.any() and (~data.commands.hover).any()  # hovers and flown commands
    assert np.all(np.abs(data.commands.pitch) <= 1.0)
    assert data.navdata.airborne.any() and data.navdata.height_m.max() > 0.8
