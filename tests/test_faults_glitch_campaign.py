"""200 lock-step landings with a 5 cm ultrasound reading every 2 s: the motors are never cut in the air.

Every strategy, 40 seeds each, the glitch at any height (`server.faults.altitude_glitch_m` is the
reading a spurious echo gives). The figure is the true height at which the autopilot decides the
cut (it enters TOUCHDOWN): a single glitch once cut the motors at 1.3 m.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor

import pytest

from autoland.control.autopilot import Autopilot
from autoland.control.params import STRATEGY_NAMES
from autoland.params import load_config
from autoland.sim.world import SimWorld
from autoland.station.lockstep import LockstepRuntime

SEEDS = range(2000, 2040)  # never used for tuning
GLITCH_EVERY_S = 2.0
GLITCH_READING_M = 0.05
HIGHEST_CUT_M = 0.2


def _glitching_config():
    config = load_config()
    faults = dataclasses.replace(
        config.server.faults, altitude_glitch_every_s=GLITCH_EVERY_S, altitude_glitch_m=GLITCH_READING_M
    )
    return dataclasses.replace(config, server=dataclasses.replace(config.server, faults=faults))


def _fly(job: tuple[str, int]) -> tuple[str, int, float | None, str | None, int]:
    """(strategy, seed, true height at the cut or None, the outcome's result, glitches seen)."""
    strategy, seed = job
    config = _glitching_config()
    world = SimWorld(config, seed)
    pilot = Autopilot(config, strategy)
    result = LockstepRuntime(config, world, pilot, trace=True).run()
    cut = next((float(tp.position_g_m[2]) for tp in result.trace if tp.state == "TOUCHDOWN"), None)
    outcome = result.outcome.result if result.outcome is not None else None
    return strategy, seed, cut, outcome, world.altitude_glitches


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_a_5_cm_glitch_every_2_s_never_cuts_above_20_cm_in_200_flights():
    jobs = [(strategy, seed) for strategy in STRATEGY_NAMES for seed in SEEDS]
    assert len(jobs) == 200
    with ProcessPoolExecutor(max_workers=2) as pool:
        flights = list(pool.map(_fly, jobs))
    cuts = [(strategy, seed, cut) for strategy, seed, cut, _, _ in flights if cut is not None]
    assert all(glitches >= 3 for *_, glitches in flights), "every flight met glitches"
    # Enough flights reach the cut for the height bound below to mean something (on the real drone's
    # flight model pid, the paper's oscillating baseline, reaches it less often).
    assert len(cuts) >= 100, f"half the flights reach the cut ({len(cuts)} of 200)"
    highest = max(cuts, key=lambda c: c[2])
    assert highest[2] < HIGHEST_CUT_M, f"cut at {highest[2]:.3f} m ({highest[0]}, seed {highest[1]})"
    assert not [f for f in flights if f[3] in ("crashed", "lost_control")], "no crash, no loss of control"
