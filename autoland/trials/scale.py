"""How trials scale: per core, over local workers, and on a Dask cluster, side by side in one run.

    autoland bench scale [--trials 6] [--json FILE]

1. Throughput per core: each strategy's trials on one process, as simulated seconds flown per
   wall second.
2. The same campaign (every strategy) on 1 and 2 local processes and on a local Dask cluster of
   2 worker processes (scheduler on 127.0.0.1): the speed-ups, and whether the records are equal.
3. The scheduler's own cost: trivial tasks through the same cluster (round trip per task), and
   the campaign's extra wall time per trial on Dask beside the local pool.
docs/results.md extrapolates to N machines from these figures.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from distributed import Client, LocalCluster

from autoland.trials.cluster import run_on_cluster
from autoland.trials.runner import plan_tasks, run_trials, sort_records

if TYPE_CHECKING:
    from autoland.params import AutolandConfig


def _without_wall(records: Sequence[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def _sim_seconds(records: Sequence[dict]) -> float:
    return sum(r["outcome"]["sim_time_s"] or 0.0 for r in records)


def _noop(index: int) -> int:
    return index


def scheduler_round_trip_ms(client: Client, tasks: int = 400) -> float:
    """Wall time per trivial task submitted and gathered in one batch through the scheduler."""
    client.gather(client.map(_noop, range(20), pure=False))  # warm the workers
    start = time.perf_counter()
    client.gather(client.map(_noop, range(tasks), pure=False))
    return 1000 * (time.perf_counter() - start) / tasks


def measure(config: AutolandConfig, strategies: Sequence[str], trials: int, seed: int, progress=None) -> dict:
    say = progress or (lambda message: None)
    per_strategy = {}
    for strategy in strategies:
        start = time.perf_counter()
        records = run_trials(config, [strategy], trials, seed=seed, workers=1)
        wall = time.perf_counter() - start
        per_strategy[strategy] = {"trials": trials, "wall_s": round(wall, 2),
                                  "sim_s": round(_sim_seconds(records), 1),
                                  "realtime_factor": round(_sim_seconds(records) / wall, 2)}
        say(f"bench scale: {strategy}: x{per_strategy[strategy]['realtime_factor']} real time on one core")

    campaign = {}
    records_by_runner = {}
    for workers in (1, 2):
        start = time.perf_counter()
        records_by_runner[f"local_{workers}"] = run_trials(config, strategies, trials, seed=seed, workers=workers)
        campaign[f"local_{workers}"] = round(time.perf_counter() - start, 2)
        say(f"bench scale: campaign on {workers} local process(es): {campaign[f'local_{workers}']} s")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        round_trip_ms = scheduler_round_trip_ms(client)
        start = time.perf_counter()
        run = run_on_cluster(config, plan_tasks(strategies, trials, seed), address=cluster.scheduler_address,
                             profile="default")
        campaign["dask_2"] = round(time.perf_counter() - start, 2)
        records_by_runner["dask_2"] = sort_records(run.records, strategies)
    say(f"bench scale: campaign on a Dask cluster of 2 workers: {campaign['dask_2']} s")
    reference = _without_wall(records_by_runner["local_1"])
    equal = {name: _without_wall(records) == reference for name, records in records_by_runner.items()}
    n_trials = trials * len(strategies)
    sim_s = _sim_seconds(records_by_runner["local_1"])
    return {
        "trials_per_strategy": trials,
        "seed": seed,
        "per_strategy": per_strategy,
        "campaign_wall_s": campaign,
        "campaign_sim_s": round(sim_s, 1),
        "speedup_local_2": round(campaign["local_1"] / campaign["local_2"], 2),
        "speedup_dask_2": round(campaign["local_1"] / campaign["dask_2"], 2),
        "records_equal": equal,
        "scheduler_round_trip_ms": round(round_trip_ms, 2),
        "dask_extra_s_per_trial": round((campaign["dask_2"] - campaign["local_2"]) / n_trials, 3),
        "core_s_per_trial": round(campaign["local_1"] / n_trials, 2),
    }


def markdown(result: dict) -> str:
    lines = ["| strategy | trials | simulated s | wall s | x real time per core |", "|---|---|---|---|---|"]
    for name, row in result["per_strategy"].items():
        lines.append(f"| {name} | {row['trials']} | {row['sim_s']} | {row['wall_s']} | x{row['realtime_factor']} |")
    c = result["campaign_wall_s"]
    lines += [
        "",
        "| every strategy, same campaign | wall s | speed-up | records equal to 1 process |",
        "|---|---|---|---|",
        f"| 1 local process | {c['local_1']} | 1.00 | – |",
        f"| 2 local processes | {c['local_2']} | {result['speedup_local_2']:.2f} | "
        f"{'yes' if result['records_equal']['local_2'] else 'NO'} |",
        f"| Dask, 2 workers on 127.0.0.1 | {c['dask_2']} | {result['speedup_dask_2']:.2f} | "
        f"{'yes' if result['records_equal']['dask_2'] else 'NO'} |",
        "",
        f"Scheduler round trip per trivial task: {result['scheduler_round_trip_ms']} ms; Dask's extra wall time per "
        f"trial beside the local pool: {result['dask_extra_s_per_trial']} s; one trial costs "
        f"{result['core_s_per_trial']} core-seconds.",
    ]
    return "\n".join(lines) + "\n"
