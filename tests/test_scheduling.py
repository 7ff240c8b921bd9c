"""Predictive's gain schedule and the margins of its loop (control/scheduling.py, trials/margins.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.control.scheduling import command_scale, extra_loop_delay_s, gain_factor, pd_loop_margins
from autoland.params import load_config
from autoland.trials.margins import RESIDUAL_DELAY_S, MarginsInputError, drone_loop, summarise

REPO = Path(__file__).resolve().parents[1]
NOMINAL_B = 17.8 * 0.2094  # K x tilt per unit: 3.73 m/s
CONFIG = load_config()


@pytest.mark.parametrize(("b", "tau_v", "delay", "crossover", "phase", "gain"), [
    # docs/control.md, "Margins": the identified rows of its table.
    (3.73, 1.72, 0.05, 2.47, 76.0, 22.0),
    (3.73 * 1.15, 1.5, 0.08, 3.20, 71.0, 16.0),
    (3.73 * 0.85, 2.6, 0.08, 1.52, 66.0, 23.0),
])
def test_margins_reproduce_the_documented_table(b, tau_v, delay, crossover, phase, gain):
    margins = pd_loop_margins(1.0, 1.1, b, tau_v, delay)
    assert margins.crossover_rad_s == pytest.approx(crossover, abs=0.01)
    assert margins.phase_margin_deg == pytest.approx(phase, abs=0.6)
    assert margins.gain_margin_db == pytest.approx(gain, abs=0.6)
    assert margins.stable


def test_margins_fall_with_delay_and_gain_until_unstable():
    phases = [pd_loop_margins(1.0, 1.1, NOMINAL_B, 1.72, delay).phase_margin_deg for delay in (0.0, 0.1, 0.2, 0.4)]
    assert phases == sorted(phases, reverse=True)
    gains = [pd_loop_margins(1.0, 1.1, NOMINAL_B * k, 1.72, 0.1).gain_margin_db for k in (1.0, 2.0, 4.0)]
    assert gains == sorted(gains, reverse=True)
    assert not pd_loop_margins(1.0, 1.1, NOMINAL_B * 3.3, 2.6, 0.5).stable
    # No delay: the phase never reaches -180 deg.
    assert pd_loop_margins(1.0, 1.1, NOMINAL_B, 1.72, 0.0).gain_margin_db == math.inf


def test_a_loop_that_never_crosses_one_is_refused():
    with pytest.raises(ValueError, match="does not cross 1"):
        pd_loop_margins(1e-6, 1e-6, 1e-3, 1.0, 0.1)


def test_the_schedule_stays_within_its_floor_and_one():
    assert gain_factor(0.0, 0.2, 0.9) == 1.0
    assert gain_factor(-0.1, 0.2, 0.9) == 1.0  # a faster drone keeps the designed gains
    assert gain_factor(0.02, 0.2, 0.5) == pytest.approx(0.2 / 0.22)
    assert gain_factor(0.4, 0.2, 0.9) == 0.9
    assert gain_factor(0.4, 0.2, 0.9, schedule=False) == 1.0
    assert command_scale(0.2094, 3 * 0.2094, (0.25, 2.0)) == pytest.approx(1 / 3)
    assert command_scale(0.2094, 0.05, (0.25, 2.0)) == 2.0  # a drone that barely tilts: at most twice
    assert command_scale(0.2094, 2.0, (0.25, 2.0)) == 0.25
    assert extra_loop_delay_s(0.3, 0.17, 0.1, 0.1, 0.4) == pytest.approx(0.27)
    assert extra_loop_delay_s(0.9, 0.3, 0.1, 0.1, 0.4) == 0.4
    assert extra_loop_delay_s(0.0, 0.0, 0.1, 0.1, 0.4) == -0.1


def _record(dead=0.2, tilt=0.2094, tilt_tau=0.1, k=17.8, tau_v=1.72, identified=None) -> dict:
    truth = {"dead_time_s": dead, "tilt_gain_rad": tilt, "tilt_time_constant_s": tilt_tau,
             "velocity_gain_m_s": k, "velocity_time_constant_s": tau_v}
    values = dict(truth, **(identified or {}))
    return {"strategy": "predictive", "index": 0,
            "identification": {name: {"identified": True, "value": values[name], "truth": truth[name]}
                               for name in truth}}


def test_a_drone_identified_exactly_flies_the_nominal_loop():
    config = CONFIG
    fast = drone_loop(_record(dead=0.1), config)  # the configured 0.1 s and nominal lag: f = 1
    assert (fast.kp, fast.kd) == (config.control.predictive.kp, config.control.predictive.kd)
    assert fast.plant_gain_m_s == pytest.approx(NOMINAL_B)
    assert fast.uncovered_delay_s == pytest.approx(RESIDUAL_DELAY_S)
    # Three times the tilt and 0.3 s more dead time, identified: the command scale and the
    # prediction take them out; only the scheduled factor's floor lowers the gains.
    slow = drone_loop(_record(dead=0.4, tilt=3 * 0.2094), config)
    floor = config.control.adaptation.min_gain_factor
    assert slow.kd == pytest.approx(config.control.predictive.kd * floor)
    assert slow.plant_gain_m_s == pytest.approx(NOMINAL_B)
    assert slow.margins.phase_margin_deg > 70 and slow.margins.gain_margin_db > 18
    # The same drone not identified: three times the gain and 0.3 s the loop does not expect.
    blind = drone_loop(_record(dead=0.4, tilt=3 * 0.2094), config, identified=False)
    assert not blind.margins.stable


def test_an_identification_error_is_uncovered_delay():
    config = CONFIG
    off = drone_loop(_record(dead=0.3, identified={"dead_time_s": 0.25}), config)
    assert off.uncovered_delay_s == pytest.approx(RESIDUAL_DELAY_S + 0.05)
    exact = drone_loop(_record(dead=0.3), config)
    assert off.margins.phase_margin_deg < exact.margins.phase_margin_deg


def test_summary_counts_the_unstable_and_orders_the_margins():
    config = CONFIG
    records = [_record(dead=0.1 + 0.02 * i) for i in range(10)]
    summary = summarise(drone_loop(r, config) for r in records)
    assert summary.drones == 10 and summary.unstable == 0
    worst, p5, median = summary.phase_margin_deg
    assert worst <= p5 <= median
    unstable = summarise(drone_loop(_record(dead=0.4, tilt=0.63), config, identified=False) for _ in range(3))
    assert unstable.unstable == 3 and math.isnan(unstable.phase_margin_deg[0])
    with pytest.raises(MarginsInputError, match="no trial records"):
        summarise([])


@pytest.mark.parametrize(("record", "message"), [
    ({"index": 3}, "trial 3: no identification block"),
    ({"index": 4, "identification": {}}, "identification.dead_time_s lacks value or truth"),
])
def test_a_record_without_identification_is_one_line(record, message):
    with pytest.raises(MarginsInputError, match=message):
        drone_loop(record, CONFIG)


@settings(max_examples=150, deadline=None)
@given(st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=4),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.sampled_from(
        ["identification", "index", "value", "truth", "dead_time_s", "tilt_gain_rad"]), children, max_size=4),
    max_leaves=12,
))
def test_any_record_is_a_loop_or_a_clear_error(record):
    if not isinstance(record, dict):
        record = {"identification": record}
    try:
        loop = drone_loop(record, CONFIG)
    except MarginsInputError as error:
        assert "\n" not in str(error)
    else:
        assert loop.uncovered_delay_s >= RESIDUAL_DELAY_S


@settings(max_examples=60, deadline=None)
@given(value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(max_size=3)))
def test_a_bad_constant_names_its_field_and_value(value):
    record = _record()
    record["identification"]["tilt_gain_rad"]["truth"] = value
    if isinstance(value, float) and not isinstance(value, bool) and 1e-3 <= value <= 1e3:
        assert drone_loop(record, CONFIG).margins is not None
        return
    with pytest.raises(MarginsInputError, match=r"identification\.tilt_gain_rad\.truth = "):
        drone_loop(record, CONFIG)


def test_the_script_prints_a_row_per_run_and_flight(tmp_path):
    run = tmp_path / "field.json"
    run.write_text(json.dumps({"trials": [_record(dead=0.1 + 0.03 * i, tilt=0.2094 * (1 + i / 4)) for i in range(8)]}))
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "loop_margins.py"), str(run)],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if line.startswith("| field |")]
    assert [row.split("|")[2].strip() for row in rows] == ["identified, scheduled", "configured, not identified"]
    assert rows[0].split("|")[3].strip() == "8" and rows[0].split("|")[4].strip() == "0"
    slow = tmp_path / "slow.json"  # 0.4 s more delay and 3x the gain: every drone unstable unidentified
    slow.write_text(json.dumps({"trials": [_record(dead=0.5, tilt=3 * 0.2094) for _ in range(3)]}))
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "loop_margins.py"), str(slow)],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    unidentified = [line for line in out.stdout.splitlines() if "not identified" in line]
    assert unidentified == ["| slow | configured, not identified | 3 | 3 | – | – | – |"]
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "loop_margins.py"), str(broken)],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert out.returncode == 2 and str(broken) in out.stderr and len(out.stderr.splitlines()) == 1
