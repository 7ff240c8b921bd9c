"""Run seeded lock-step landings, in parallel across local cores, and record each one's outcome.

One trial = one `LockstepRuntime` flight of the Autopilot against a `SimWorld` built from the
trial's conditions (autoland.trials.randomise). A trial depends only on (config, profile, seed,
strategy, index): workers receive those, never shared state, so a run gives the same per-trial
records with one worker or many (only `wall_s` differs).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2

from autoland.control.autopilot import Autopilot
from autoland.control.outcome import OutcomeParams, on_marker_verdict
from autoland.control.strategies import strategy_names
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime
from autoland.trials.randomise import JitteredWorld, draw_conditions, trial_configs, trial_seed

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


@dataclass(frozen=True)
class TrialTask:
    strategy: str
    index: int
    seed: int  # the run's seed (the trial's own is derived from it)


def known_strategies() -> tuple[str, ...]:
    return strategy_names()


def make_autopilot(config: AutolandConfig, strategy: str) -> Autopilot:
    return Autopilot(config, strategy)


def _camera_centre_xy(world_config, touchdown) -> tuple[float, float]:
    """Camera optical centre over the floor at touchdown (body origin + mounting offset, level)."""
    ox, oy, _ = world_config.camera.mount_offset_body_m
    c, s = math.cos(touchdown.yaw_rad), math.sin(touchdown.yaw_rad)
    x, y = float(touchdown.position_g_m[0]), float(touchdown.position_g_m[1])
    return x + c * ox - s * oy, y + s * ox + c * oy


def _round(value, digits: int = 4):
    return None if value is None else round(float(value), digits)


def judge(outcome, touchdown, camera_xy, criteria: OutcomeParams) -> tuple[bool, bool, str | None]:
    """(success, success_ignoring_yaw, failure_reason) on the world's truth, by the criteria
    `autoland fly` judges its estimate with (control.outcome)."""
    if outcome is None:
        return False, False, "no outcome (run time limit)"
    if outcome.result != "landed":
        return False, False, outcome.result
    if touchdown is None:
        return False, False, "no touchdown"
    error = math.hypot(*camera_xy)
    yaw_deg = abs(math.degrees(touchdown.yaw_error_rad))
    close, aligned = on_marker_verdict(error, yaw_deg, criteria)
    if close and aligned:
        return True, True, None
    if close:
        return False, True, f"yaw error > {criteria.on_marker_yaw_deg:g} deg"
    return False, False, f"final error > {100 * criteria.on_marker_error_m:g} cm"


def identification_truth(world_config, station_config, conditions, world) -> dict[str, float | None]:
    """The simulated drone's constants in the station's conventions (estimation.identification):
    the dead time and the video delay as the station dates navdata (its configured navdata delay),
    mean jitter included; None where the world does not say."""
    scenario, dynamics = world_config.sim.scenario, world_config.sim.dynamics
    navdata_late_s = scenario.navdata_delay_s + 0.5 * conditions.navdata_jitter_s
    navdata_configured_s = station_config.estimator.navdata_delay_s
    flow_scale = getattr(world, "_flow_scale", None)  # the world's per-flight draw, per axis
    return {
        "dead_time_s": scenario.command_delay_s + dynamics.command_dead_time_s + 0.5 * conditions.command_jitter_s
        + navdata_late_s - navdata_configured_s,
        "tilt_gain_rad": dynamics.tilt_gain_rad_per_unit,
        "tilt_time_constant_s": dynamics.tilt_time_constant_s,
        "video_delay_s": scenario.video_delay_s + 0.5 * conditions.video_jitter_s - navdata_late_s
        + navdata_configured_s,
        "velocity_gain_m_s": dynamics.velocity_per_sin_tilt_m_s,
        "velocity_time_constant_s": dynamics.velocity_time_constant_s,
        "flow_scale": None if flow_scale is None else float(sum(flow_scale) / len(flow_scale)),
    }


def identification_record(identification, truth: dict[str, float | None]) -> dict:
    """Per constant: identified or not, the value used, the truth, the error (value - truth)."""
    out = {}
    for name, value in identification.values().items():
        true = truth.get(name)
        out[name] = {
            "identified": value.identified,
            "value": _round(value.value, 5),
            "std": _round(value.std, 5),
            "truth": _round(true, 5),
            "error": None if true is None else _round(value.value - true, 5),
        }
    return out


def run_trial(config: AutolandConfig, profile_name: str, task: TrialTask, max_sim_time_s: float | None = None) -> dict:
    """One landing; its record (seed, parameters, outcome) plus its wall time."""
    profile = config.trials.profiles[profile_name]
    conditions = draw_conditions(profile, task.seed, task.index)
    seed = trial_seed(task.seed, task.strategy, task.index)
    world_config, station_config = trial_configs(config, conditions)
    start = time.perf_counter()
    world = SimWorld(world_config, seed=seed, scenario=world_config.sim.scenario)
    jittered = JitteredWorld(
        world, seed, command_jitter_s=conditions.command_jitter_s, navdata_jitter_s=conditions.navdata_jitter_s,
        video_jitter_s=conditions.video_jitter_s,
    )
    autopilot = make_autopilot(station_config, task.strategy)
    result = LockstepRuntime(station_config, jittered, autopilot).run(max_time_s=max_sim_time_s)
    wall_s = time.perf_counter() - start

    outcome, touchdown = autopilot.outcome, world.touchdown  # the run's outcome (result.outcome)
    camera_xy = _camera_centre_xy(world_config, touchdown) if touchdown is not None else None
    success, success_position, failure = judge(outcome, touchdown, camera_xy, config.control.outcome)
    started = outcome.started_s if outcome is not None else None
    landing_time = touchdown.t_s - started if touchdown is not None and started is not None else None
    summary = result.summary
    truth = world.truth
    record = {
        "strategy": task.strategy,
        "index": task.index,
        "seed": seed,
        "parameters": conditions.to_dict(),
        "outcome": {
            "success": success,
            "success_ignoring_yaw": success_position,
            "failure": failure,
            "result": outcome.result if outcome is not None else None,
            "reason": outcome.reason if outcome is not None else None,
            "landing_time_s": _round(landing_time, 3),
            "final_error_m": _round(math.hypot(*camera_xy)) if camera_xy is not None else None,
            "yaw_error_deg": _round(abs(math.degrees(touchdown.yaw_error_rad)), 2) if touchdown is not None else None,
            "final_position_g_m": [_round(v) for v in camera_xy] if camera_xy is not None else None,
            "touchdown_cause": touchdown.cause if touchdown is not None else None,
            "touchdown_speed_m_s": _round(touchdown.descent_speed_m_s, 3) if touchdown is not None else None,
            # What the station believed (its estimate) beside the truth above.
            "estimated_final_error_m": summary["final_error_m"],
            "estimated_yaw_error_deg": summary["yaw_error_deg"],
            "vision_hz": summary["vision_hz"],
            "frames_processed": summary["frames_processed"],
            "latency_ms_p95": summary["latency_ms_p95"],
            "retries": autopilot.retries,
            "states": [s["state"] for s in summary["states"]],
            "sim_time_s": _round(result.sim_time_s, 3),
            "end_position_g_m": [_round(v) for v in truth.position_g_m],
        },
        "identification": identification_record(
            autopilot.identification, identification_truth(world_config, station_config, conditions, world)),
        "wall_s": round(wall_s, 3),
    }
    return record


# ---------------------------------------------------------------------------------- parallel

_worker_state: dict = {}


def _init_worker(config: AutolandConfig, profile_name: str, max_sim_time_s: float | None) -> None:
    cv2.setNumThreads(1)  # one trial per core; OpenCV's own threads would only fight the others
    _worker_state.update(config=config, profile=profile_name, max_sim_time_s=max_sim_time_s)


def _run_in_worker(task: TrialTask) -> dict:
    s = _worker_state
    return run_trial(s["config"], s["profile"], task, s["max_sim_time_s"])


def plan_tasks(strategies: Iterable[str], trials: int, seed: int) -> list[TrialTask]:
    """Index-major (trial 0 of every strategy, then trial 1 ...): partial progress covers all."""
    strategies = tuple(strategies)
    return [TrialTask(strategy, index, seed) for index in range(trials) for strategy in strategies]


def run_trials(
    config,
    strategies: Iterable[str],
    trials: int,
    *,
    seed: int = 0,
    profile: str = "default",
    workers: int = 1,
    max_sim_time_s: float | None = None,
    on_result: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Every (strategy, index) trial; records sorted by strategy order then index."""
    if profile not in config.trials.profiles:
        raise ValueError(f"unknown profile {profile!r} (known: {', '.join(config.trials.profiles)})")
    strategies = tuple(strategies)
    tasks = plan_tasks(strategies, trials, seed)
    records: list[dict] = []
    if workers <= 1:
        _init_worker(config, profile, max_sim_time_s)
        for task in tasks:
            record = _run_in_worker(task)
            records.append(record)
            if on_result is not None:
                on_result(record)
    else:
        # fork: the workers inherit the imported modules (fast start); they share nothing else.
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        context = multiprocessing.get_context(method)
        with context.Pool(workers, initializer=_init_worker, initargs=(config, profile, max_sim_time_s)) as pool:
            try:
                for record in pool.imap_unordered(_run_in_worker, tasks, chunksize=1):
                    records.append(record)
                    if on_result is not None:
                        on_result(record)
            except BaseException:
                pool.terminate()
                raise
    return sort_records(records, strategies)


def sort_records(records: list[dict], strategies: Iterable[str]) -> list[dict]:
    """Strategy order (as asked), then trial index: the same list whatever ran the trials."""
    order = {name: i for i, name in enumerate(strategies)}
    return sorted(records, key=lambda r: (order[r["strategy"]], r["index"]))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
