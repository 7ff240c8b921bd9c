"""`autoland trials --scheduler`: a real Dask cluster (scheduler and two workers) on 127.0.0.1.

The scheduler and the workers are the `dask scheduler` and `dask worker` programs in their own
processes, as a lab would start them; the trials are short (a simulated-time limit) so the test
checks the distribution, not the landings.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from distributed import Client

from autoland.cli import main
from autoland.params import load_config
from autoland.trials.cluster import START_TOPIC, ClusterError, run_on_cluster
from autoland.trials.runner import plan_tasks, run_trials, sort_records

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

_SHORT_S = 6.0  # simulated seconds per trial: takeoff and the start of the climb


def _without_wall(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def _dask(*args: str, log: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "distributed.cli." + args[0], *args[1:]],
                                stdout=out, stderr=subprocess.STDOUT, env=env)


class LoopbackCluster:
    """`dask scheduler` and `dask worker` x2 (no nanny: a killed worker stays dead)."""

    def __init__(self, tmp_path: Path, workers: int = 2):
        self.scheduler_file = tmp_path / "scheduler.json"
        self.processes = [_dask("dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", ":0",
                                "--scheduler-file", str(self.scheduler_file), log=tmp_path / "scheduler.log")]
        deadline = time.monotonic() + 60
        while not self.scheduler_file.exists():
            if time.monotonic() > deadline or self.processes[0].poll() is not None:
                raise RuntimeError((tmp_path / "scheduler.log").read_text())
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written whole before the scheduler listens; give it a moment
        self.address = json.loads(self.scheduler_file.read_text())["address"]
        for n in range(workers):
            self.processes.append(_dask("dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                                        "--host", "127.0.0.1", "--dashboard-address", ":0",
                                        log=tmp_path / f"worker{n}.log"))
        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)

    def close(self) -> None:
        for process in reversed(self.processes):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in self.processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


@pytest.fixture
def cluster(tmp_path):
    c = LoopbackCluster(tmp_path)
    yield c
    c.close()


@pytest.fixture(scope="module")
def config():
    return load_config()


def test_cluster_records_equal_the_local_pool(cluster, config):
    strategies = ("predictive", "slicing")
    local = run_trials(config, strategies, 3, seed=21, workers=1, max_sim_time_s=_SHORT_S)
    seen: list[dict] = []
    run = run_on_cluster(config, plan_tasks(strategies, 3, 21), address=cluster.address, profile="default",
                         max_sim_time_s=_SHORT_S, on_result=seen.append)
    assert run.workers == 2
    assert run.retried == 0
    assert len(seen) == 6  # progress saw every trial as it finished
    assert _without_wall(sort_records(run.records, strategies)) == _without_wall(local)


def test_a_worker_killed_mid_campaign_has_its_trial_run_again(cluster, config):
    tasks = plan_tasks(("predictive",), 8, 22)
    killed: list[str] = []

    with Client(cluster.address) as client:
        pids = client.run(os.getpid)

        def kill_a_busy_worker(record: dict) -> None:
            if killed:
                return
            # A worker with a trial started and not finished: kill it under that trial.
            finished = {r["index"] for r in done}
            for _t, event in client.get_events(START_TOPIC):
                if event["index"] not in finished and event["worker"] in pids:
                    os.kill(pids[event["worker"]], signal.SIGKILL)
                    killed.append(event["worker"])
                    return

        done: list[dict] = []

        def on_result(record: dict) -> None:
            done.append(record)
            kill_a_busy_worker(record)

        run = run_on_cluster(config, tasks, address=cluster.address, profile="default", max_sim_time_s=_SHORT_S,
                             on_result=on_result)
    assert killed, "no worker was busy when the first trial finished"
    assert sorted(r["index"] for r in run.records) == list(range(8))
    assert run.retried >= 1
    local = run_trials(config, ("predictive",), 8, seed=22, workers=1, max_sim_time_s=_SHORT_S)
    assert _without_wall(sort_records(run.records, ("predictive",))) == _without_wall(local)


def test_cli_runs_a_campaign_on_the_cluster(cluster, tmp_path):
    out = tmp_path / "trials.json"
    result = CliRunner().invoke(main, ["trials", "--trials", "1", "--strategy", "predictive", "--seed", "23",
                                       "--scheduler", cluster.address, "--json", str(out)])
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert document["run"]["scheduler"] == cluster.address
    assert document["run"]["retried"] == 0
    assert len(document["trials"]) == 1


def test_an_unreachable_scheduler_is_one_line(config):
    with pytest.raises(ClusterError, match="cannot reach the Dask scheduler"):
        run_on_cluster(config, plan_tasks(("predictive",), 1, 0), address="tcp://127.0.0.1:9", profile="default")
