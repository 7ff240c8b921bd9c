"""Lock-step landings: the same Autopilot stepped with SimWorld in simulated time, ten seeded
flights per strategy from the paper's start (1 m from the marker, turned 90 degrees, 1.3 m).

All thirty landings run once for the module, on two processes (each is independent and
deterministic); the tests assert on their results. To keep the wall time modest the vision
processes every second camera frame (15 Hz, `station.lockstep_frame_stride: 2`), through the
same renderer, detector, pose and estimator; measured over 20 seeds (docs/control.md) slicing
and predictive land the same at 15 and 30 Hz.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
from dataclasses import dataclass

import numpy as np
import pytest

from autoland.ardrone.navdata import parse_navdata
from autoland.control.autopilot import Autopilot
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.trials.randomise import JitteredWorld

TRIALS = 10
STRATEGIES = ("slicing", "pid", "predictive")
SUMMARY_FIELDS = {"landed", "on_marker", "final_error_m", "yaw_error_deg", "duration_s", "states", "frames_processed",
                  "vision_hz", "latency_ms_p50", "latency_ms_p95", "counters", "identified"}


@dataclass(frozen=True)
class Trial:
    strategy: str
    seed: int
    result: str | None
    summary: dict
    true_error_m: float | None
    true_yaw_error_deg: float | None
    overshoot_m: float  # furthest past the marker along the approach, before the descent
    crossings: int  # sign changes of the along-track error beyond +-3 cm, before the descent


def _along_track(config, trace):
    """Signed along-track position (> 0: past the marker) from APPROACH until the first DESCEND."""
    start = np.asarray(config.sim.scenario.start_position_g_m[:2], dtype=float)
    axis = -start / np.linalg.norm(start)
    approach = next(tp.t_s for tp in trace if tp.state == "APPROACH")
    descent = next((tp.t_s for tp in trace if tp.state == "DESCEND"), math.inf)
    return np.array([float(np.dot(tp.position_g_m[:2], axis)) for tp in trace if approach <= tp.t_s < descent])


def _crossings(values, band=0.03):
    count, sign = 0, 0
    for value in values:
        s = 1 if value > band else (-1 if value < -band else 0)
        if s and sign and s != sign:
            count += 1
        sign = s or sign
    return count


def _config():
    return load_config(overrides={"station": {"lockstep_frame_stride": 2}})


def fly(args) -> Trial:
    strategy, seed = args
    config = _config()
    world = SimWorld(config, seed)
    runtime = LockstepRuntime(config, world, Autopilot(config, strategy), trace=True)
    result = runtime.run()
    along = _along_track(config, result.trace)
    return Trial(
        strategy, seed, result.outcome.result if result.outcome else None, result.summary, result.true_error_m,
        result.true_yaw_error_deg, float(along.max()), _crossings(along),
    )


@pytest.fixture(scope="module")
def trials() -> dict[str, list[Trial]]:
    jobs = [(strategy, seed) for strategy in STRATEGIES for seed in range(TRIALS)]
    with multiprocessing.get_context("fork").Pool(2) as pool:
        done = pool.map(fly, jobs, chunksize=1)
    return {strategy: [t for t in done if t.strategy == strategy] for strategy in STRATEGIES}


def _on_marker(trial: Trial) -> bool:
    """Touched down by the landing sequence with the camera over the marker (within its
    control.outcome's distance) and aligned (its yaw)."""
    criteria = load_config().control.outcome
    return (
        trial.result == "landed"
        and trial.true_error_m is not None
        and trial.true_error_m <= criteria.on_marker_error_m
        and trial.true_yaw_error_deg is not None
        and trial.true_yaw_error_deg <= criteria.on_marker_yaw_deg
    )


@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.parametrize("strategy", ["slicing", "predictive"])
def test_slicing_and_predictive_land_on_the_marker_every_time(trials, strategy):
    missed = [(t.seed, t.result, t.true_error_m) for t in trials[strategy] if not _on_marker(t)]
    assert not missed, f"{strategy}: not on the marker: {missed}"
    for trial in trials[strategy]:
        assert set(trial.summary) == SUMMARY_FIELDS
        # What the station believes agrees with where the world says it touched down.
        assert abs(trial.summary["final_error_m"] - trial.true_error_m) < 0.05
    assert np.mean([t.true_error_m for t in trials[strategy]]) <= 0.03


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_pid_shows_the_papers_oscillation_and_slicing_does_not(trials):
    pid, slicing = trials["pid"], trials["slicing"]
    # Figure 12: the continuous vision PID overshoots the marker and swings back and forth.
    assert np.median([t.crossings for t in pid]) >= 3
    assert np.median([t.overshoot_m for t in pid]) >= 0.3
    # Figure 13: slicing stops once the marker is seen, typically within a brake's overshoot (on the
    # real drone's flight model a slice can swing back once more: 27 deg/unit, 0.2 s of dead time).
    assert np.median([t.crossings for t in slicing]) <= 2
    assert np.median([t.crossings for t in slicing]) < np.median([t.crossings for t in pid])
    assert np.median([t.overshoot_m for t in slicing]) < 0.6 * np.median([t.overshoot_m for t in pid])


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_predictive_is_faster_than_slicing_at_equal_accuracy(trials):
    slicing = [t.summary["duration_s"] for t in trials["slicing"]]
    predictive = [t.summary["duration_s"] for t in trials["predictive"]]
    assert np.mean(predictive) < 0.7 * np.mean(slicing)


@pytest.mark.slow
def test_a_seed_flies_the_same_flight_twice():
    config = _config()

    def once():
        runtime = LockstepRuntime(config, SimWorld(config, 4), Autopilot(config, "predictive"))
        return runtime.run(max_time_s=12.0).summary

    assert once() == once()


def test_navdata_reaches_the_autopilot_through_the_real_codec():
    config = load_config()

    class Recorder:
        def __init__(self):
            self.raw_messages, self.topics = [], []

        def raw(self, channel, t_s, data):
            self.raw_messages.append((channel, data))

        def derived(self, topic, t_s, message):
            self.topics.append(topic)

    recorder = Recorder()
    runtime = LockstepRuntime(config, SimWorld(config, 0), Autopilot(config, "slicing"), recorder=recorder)
    runtime.run(max_time_s=2.0)
    datagrams = [data for channel, data in recorder.raw_messages if channel == "navdata_in"]
    assert len(datagrams) >= 25  # ~15 Hz demo navdata for 2 s
    assert all(parse_navdata(d).demo is not None for d in datagrams)  # valid checksums, demo option
    assert {"navdata", "marker", "control", "transition"} <= set(recorder.topics)


def test_the_optional_h264_round_trip_still_sees_the_marker():
    config = load_config(overrides={"station": {"lockstep_h264": True}})
    # Hovering 1 m above the marker, a little off-centre: it is in view from the first frame.
    scenario = dataclasses.replace(config.sim.scenario, start_position_g_m=(0.05, -0.03, 1.0))
    pilot = Autopilot(config, "predictive")
    runtime = LockstepRuntime(config, SimWorld(config, 1, scenario), pilot)
    runtime.run(max_time_s=1.5)
    vision = runtime.vision.counters
    assert vision.frames >= 40  # 30 fps for 1.5 s, through libx264 and the decoder
    assert vision.fixes >= 0.8 * vision.frames
    assert pilot.frames_processed == vision.frames


@pytest.mark.parametrize("trigger", ["frame", "period"])
def test_the_control_step_follows_the_configured_trigger(trigger):
    """`frame`: a step at every vision result's hand-over (latency = the vision's own time), and
    commands at least every control period; `period`: the paper's fixed rate, a result waiting
    for the next tick."""
    config = load_config(overrides={"station": {"control_trigger": trigger}})

    class Controls:
        def __init__(self):
            self.times = []

        def raw(self, channel, t_s, data):
            pass

        def derived(self, topic, t_s, message):
            if topic == "control":
                self.times.append(t_s)

    controls = Controls()
    runtime = LockstepRuntime(config, SimWorld(config, 2), Autopilot(config, "predictive"), recorder=controls)
    runtime.run(max_time_s=3.0)
    period = config.station.control_period_s
    latency = config.station.lockstep_vision_latency_s
    gaps = np.diff(controls.times)
    assert runtime._latencies and gaps.max() <= period + config.station.lockstep_world_step_s
    if trigger == "frame":
        assert np.allclose(runtime._latencies, latency)
        assert len(controls.times) >= 3.0 * config.server.video_fps * 0.9  # ~one step per frame
    else:
        assert max(runtime._latencies) > 2 * latency  # some results wait for the tick
        assert np.allclose(gaps, period)


def test_marker_free_frames_skipped_give_the_flight_of_rendering_them():
    """Frames of the floor alone are neither rendered nor detected, yet the flight, its summary and
    the vision's counters are those of rendering every frame (through video jitter's draws too)."""
    config = load_config()

    def fly_once(skip: bool):
        world = JitteredWorld(SimWorld(config, 6), 6, command_jitter_s=0.01, navdata_jitter_s=0.01,
                              video_jitter_s=0.02)
        runtime = LockstepRuntime(config, world, Autopilot(config, "predictive"), trace=True, skip_marker_free=skip)
        result = runtime.run(max_time_s=20.0)
        return runtime, result

    skipped, fast = fly_once(True)
    rendered, slow = fly_once(False)
    assert rendered.frames_skipped == 0
    assert skipped.vision.counters.fixes >= 50  # and the marker in view for a while
    assert 20 <= skipped.frames_skipped < skipped.vision.counters.frames  # the takeoff, the marker out of view
    assert fast.summary == slow.summary
    assert fast.trace == slow.trace
    assert fast.sim_time_s == slow.sim_time_s
    assert dataclasses.asdict(skipped.vision.counters) == dataclasses.asdict(rendered.vision.counters)
    assert skipped.vision.detector.frames == rendered.vision.detector.frames
