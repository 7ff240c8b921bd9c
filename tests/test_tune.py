"""`autoland tune`: the space file's parser, the Optuna study on real lock-step trials, the CLI."""

from __future__ import annotations

import json

import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from autoland.cli import main
from autoland.params import load_config
from autoland.trials.runner import run_trials
from autoland.trials.tune import TuneSettings, evaluate, tune
from autoland.trials.tune_space import ObjectiveWeights, SpaceError, load_space, overlay, parse_space

_TWO_KEYS = {
    "parameters": {
        "control.predictive.kp": {"low": 0.8, "high": 1.2},
        "control.predictive.kd": {"low": 0.5, "high": 2.0, "log": True},
    },
}


# ---------------------------------------------------------------------------------- the space file


def test_a_space_parses_ranges_logs_ints_and_choices():
    space = parse_space({
        "parameters": {
            "control.predictive.kp": {"low": 0.5, "high": 2},
            "control.approach.ki": {"low": 0.0001, "high": 0.01, "log": True},
            "control.slicing.measure_fixes": {"low": 3, "high": 10, "int": True},
            "control.touchdown": {"choices": ["cut", "land"]},
        },
        "objective": {"error_m": 2.0},
    }, "space.yaml")
    kp, ki, fixes, touchdown = space.parameters
    assert (kp.low, kp.high, kp.log, kp.integer) == (0.5, 2.0, False, False)
    assert ki.log and fixes.integer and touchdown.choices == ("cut", "land")
    assert space.weights == ObjectiveWeights(success=1.0, error_m=2.0, time_s=0.005)


@pytest.mark.parametrize("document, message", [
    ({}, "space.yaml: parameters: expected a mapping of at least one config key"),
    ({"parameters": {"control..kp": {"low": 0, "high": 1}}}, "expected a dotted config key"),
    ({"parameters": {"control.kp": {"low": 1, "high": 1}}}, "control.kp: low must be below high, got [1, 1]"),
    ({"parameters": {"control.kp": {"low": 0, "high": 1, "log": True}}}, "control.kp.low: a log range must start"),
    ({"parameters": {"control.kp": {"low": 0.5, "high": 3, "int": True}}}, "an int range needs whole bounds"),
    ({"parameters": {"control.kp": {"low": "a", "high": 1}}}, "control.kp.low: expected a finite number, got 'a'"),
    ({"parameters": {"control.kp": {"choices": [1]}}}, "control.kp.choices: expected a list of at least two"),
    ({"parameters": {"control.kp": {"low": 0, "hi": 1}}}, "control.kp.hi: unknown field"),
    ({"parameters": {"control.kp": {"low": 0, "high": 1}}, "objective": {"speed": 1}}, "objective.speed: unknown"),
    ({"parameters": {"control.kp": {"low": 0, "high": 1}}, "objective": {"time_s": -1}}, "objective.time_s: must be"),
    ({"parameter": {}}, "space.yaml: parameter: unknown field"),
])
def test_a_bad_space_is_one_line_naming_the_field(document, message):
    with pytest.raises(SpaceError) as caught:
        parse_space(document, "space.yaml")
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=12), inner,
                                                                                  max_size=3), max_leaves=12))
def test_the_space_parser_takes_any_yaml_value_without_crashing(document):
    try:
        parse_space(document, "space.yaml")
    except SpaceError as exc:
        assert str(exc).startswith("space.yaml")


def test_load_space_names_the_file(tmp_path):
    path = tmp_path / "space.yaml"
    path.write_text("parameters: [1, 2\n")
    with pytest.raises(SpaceError, match=r"space\.yaml: not YAML"):
        load_space(path)
    with pytest.raises(SpaceError, match="cannot read"):
        load_space(tmp_path / "missing.yaml")


def test_overlay_nests_dotted_keys_as_load_config_takes_them():
    nested = overlay({"control.predictive.kp": 1.1, "control.predictive.kd": 0.9, "control.touchdown": "land"})
    assert nested == {"control": {"predictive": {"kp": 1.1, "kd": 0.9}, "touchdown": "land"}}
    assert load_config(overrides=nested).control.predictive.kp == 1.1


def test_evaluate_scores_success_then_error_then_time():
    def record(success, error, time_s):
        return {"outcome": {"success": success, "final_error_m": error, "landing_time_s": time_s}}

    weights = ObjectiveWeights()
    good = evaluate([record(True, 0.01, 9.0), record(True, 0.02, 10.0)], weights)
    assert (good.success_rate, good.mean_error_m, good.mean_time_s) == (1.0, 0.015, 9.5)
    assert good.score == pytest.approx(1.0 - 5.0 * 0.015 - 0.005 * 9.5)
    one_miss = evaluate([record(True, 0.01, 9.0), record(False, 0.2, 9.0)], weights)
    assert one_miss.score < good.score
    nothing = evaluate([record(False, None, None)], weights)
    assert nothing.mean_error_m == 1.0 and nothing.score < one_miss.score


# ---------------------------------------------------------------------------------- the study


def _short_runner(config, strategy, trials, seed):
    # Lock-step trials cut at 6 s of simulated time: real flights of the Autopilot, cheap.
    return run_trials(config, [strategy], trials, seed=seed, workers=1, max_sim_time_s=6.0)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_study_resumes_from_its_journal(tmp_path):
    space = parse_space(_TWO_KEYS, "space.yaml")
    journal = str(tmp_path / "study.journal")

    def settings_for(candidates):
        return TuneSettings(strategy="predictive", profile="default", trials=1, training_seeds=(1000,),
                            held_out_seeds=(0,), held_out_trials=1, candidates=candidates)

    first = tune(space, settings_for(2), _short_runner, storage_path=journal, study_name="s")
    assert len(first.candidates) == 2 and first.resumed_candidates == 0
    second = tune(space, settings_for(3), _short_runner, storage_path=journal, study_name="s")
    assert second.resumed_candidates == 2 and len(second.candidates) == 3
    assert [c["values"] for c in second.candidates[:2]] == [c["values"] for c in first.candidates]
    for c in second.candidates:
        assert 0.8 <= c["values"]["control.predictive.kp"] <= 1.2
        assert 0.5 <= c["values"]["control.predictive.kd"] <= 2.0


def test_a_key_the_config_does_not_know_fails_before_any_trial(tmp_path):
    space = parse_space({"parameters": {"control.predictive.kq": {"low": 0, "high": 1}}}, "space.yaml")
    flown = []
    settings_ = TuneSettings(strategy="predictive", profile="default", trials=1, training_seeds=(1000,),
                             held_out_seeds=(0,), held_out_trials=1, candidates=1)
    with pytest.raises(SpaceError, match="parameters.control.predictive.kq = 0.0: .*unknown key"):
        tune(space, settings_, lambda *a: flown.append(a) or [], storage_path=str(tmp_path / "j"), study_name="s")
    assert flown == []


def test_held_out_seeds_must_not_be_training_seeds(tmp_path):
    space = parse_space(_TWO_KEYS, "space.yaml")
    settings_ = TuneSettings(strategy="predictive", profile="default", trials=1, training_seeds=(1000, 0),
                             held_out_seeds=(0,), held_out_trials=1, candidates=1)
    with pytest.raises(SpaceError, match="held-out seed is also a training seed"):
        tune(space, settings_, _short_runner, storage_path=str(tmp_path / "j"), study_name="s")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_cli_writes_an_overlay_that_fly_accepts(tmp_path):
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump(_TWO_KEYS))
    out, report, data, plot = (tmp_path / n for n in ("best.yaml", "report.md", "report.json", "search.png"))
    result = CliRunner().invoke(main, [
        "tune", str(space), "--strategy", "predictive", "--candidates", "2", "--trials", "1",
        "--training-seeds", "1000", "--held-out-seeds", "0", "--workers", "1", "-o", str(out),
        "--report", str(report), "--json", str(data), "--plot", str(plot),
    ])
    assert result.exit_code == 0, result.output
    document = json.loads(data.read_text())
    assert len(document["candidates"]) == 2
    best = yaml.safe_load(out.read_text())
    assert set(best["control"]["predictive"]) == {"kp", "kd"}
    assert best["control"]["predictive"]["kp"] == document["best_values"]["control.predictive.kp"]
    assert "best, held-out seeds" in report.read_text()
    assert plot.stat().st_size > 1000
    assert (tmp_path / "best.journal").exists()  # the study, resumable
    # The overlay is a config `fly` takes: a dry run on the simulated drone loads and checks it.
    dry = CliRunner().invoke(main, ["fly", "--sim", "--dry-run", "--no-record", "--config", str(out)])
    assert dry.exit_code == 0, dry.output


def test_cli_refuses_a_bad_space_in_one_line(tmp_path):
    space = tmp_path / "space.yaml"
    space.write_text("parameters:\n  control.predictive.kp: {low: 2, high: 1}\n")
    result = CliRunner().invoke(main, ["tune", str(space)])
    assert result.exit_code == 1
    assert "control.predictive.kp: low must be below high" in result.output
