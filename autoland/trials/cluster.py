"""Run a campaign's trials on a Dask distributed cluster (`dask scheduler` + `dask worker`s).

The same tasks as the local pool (autoland.trials.runner.plan_tasks), each shipped to a worker
with the config and profile it needs, so a trial's record is the same on any worker or machine
(only `wall_s` differs). Dask reschedules the trials of a worker that dies; every trial logs its
start on the scheduler, so a trial started more than once is counted as retried. A trial that Dask
gives up on (`KilledWorker` after its own allowed failures) is submitted again here, up to
`max_resubmits` times, and counted too.

dask-jobqueue starts the same workers from SLURM or PBS (docs/results.md, "Trials on a cluster").
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
from distributed import Client, as_completed, get_worker
from distributed.scheduler import KilledWorker

from autoland.errors import AutolandError
from autoland.trials.runner import TrialTask, run_trial

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

START_TOPIC = "autoland-trial-start"


class ClusterError(AutolandError):
    """The cluster cannot be reached, or a trial failed on every attempt."""


@dataclass
class ClusterRun:
    records: list[dict]
    retried: int  # trials started more than once (a worker died under them) or submitted again
    workers: int  # workers the scheduler had at the start


def _run_on_worker(
    config: AutolandConfig, profile: str, task: TrialTask, max_sim_time_s: float | None, run_id: str
) -> dict:
    """One trial on a Dask worker: logs its start, then flies it exactly as the local pool does."""
    cv2.setNumThreads(1)  # one trial per worker thread, as in the local pool
    worker = get_worker()
    worker.log_event(START_TOPIC, {"run": run_id, "strategy": task.strategy, "index": task.index,
                                   "worker": worker.address})
    return run_trial(config, profile, task, max_sim_time_s)


def _started_more_than_once(client: Client, run_id: str) -> set[tuple[str, int]]:
    counts: dict[tuple[str, int], int] = {}
    for _time, event in client.get_events(START_TOPIC):
        if event.get("run") == run_id:
            key = (event["strategy"], int(event["index"]))
            counts[key] = counts.get(key, 0) + 1
    return {key for key, count in counts.items() if count > 1}


def connect(address: str, timeout_s: float = 10.0) -> Client:
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--scheduler {address}: cannot reach the Dask scheduler ({exc})") from None


def run_on_cluster(
    config: AutolandConfig,
    tasks: Iterable[TrialTask],
    *,
    address: str,
    profile: str,
    max_sim_time_s: float | None = None,
    on_result: Callable[[dict], None] | None = None,
    max_resubmits: int = 3,
) -> ClusterRun:
    """Every task's record, in completion order, and how many trials had to run again."""
    tasks = list(tasks)
    run_id = uuid.uuid4().hex  # tells this campaign's start events from another's on the same scheduler
    with connect(address) as client:
        workers = len(client.scheduler_info().get("workers", {}))
        config_future = client.scatter(config, broadcast=True)
        attempts: dict[str, tuple[TrialTask, int]] = {}

        def submit(task: TrialTask, attempt: int):
            key = f"autoland-trial-{run_id[:8]}-{task.strategy}-{task.index}-{attempt}"
            attempts[key] = (task, attempt)
            # A key of our own per attempt: a resubmitted trial is a new task.
            return client.submit(_run_on_worker, config_future, profile, task, max_sim_time_s, run_id, key=key)

        pending = as_completed([submit(task, 0) for task in tasks])
        records: list[dict] = []
        resubmitted: set[tuple[str, int]] = set()
        for future in pending:
            task, attempt = attempts[future.key]
            try:
                record = future.result()
            except KilledWorker:
                if attempt >= max_resubmits:
                    raise ClusterError(
                        f"trial {task.strategy} #{task.index}: its worker died on {attempt + 1} attempts"
                    ) from None
                resubmitted.add((task.strategy, task.index))
                pending.add(submit(task, attempt + 1))
                continue
            records.append(record)
            if on_result is not None:
                on_result(record)
        retried = _started_more_than_once(client, run_id) | resubmitted
    return ClusterRun(records=records, retried=len(retried), workers=workers)
