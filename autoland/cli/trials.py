"""`autoland trials`: seeded lock-step landings per strategy, aggregated. Thin: options, files."""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import click

from autoland.cli.output import UserFacingError, write_output
from autoland.config import ConfigError
from autoland.control.params import STRATEGY_NAMES

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.


def machine_info() -> dict:
    """What the figures were measured on."""

    import cv2
    import numpy

    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"nproc": os.cpu_count(), "cpus_allowed": allowed, "cpu": cpu, "python": platform.python_version(),
            "opencv": cv2.__version__, "numpy": numpy.__version__, "platform": platform.platform()}


def _command_line() -> str | None:
    """The command as typed (`autoland ...` or `python -m autoland ...`); None under a test runner."""

    if not sys.argv or not sys.argv[0].endswith(("autoland", "__main__.py")):
        return None
    return "autoland " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def load_trials_config(config_path: str | None, profile: str):
    """The effective config with `profile` among its trials profiles; one line naming what is wrong
    (`autoland trials`, `tune` and `field report` take the same two options)."""
    from autoland.params import load_config

    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    if profile not in config.trials.profiles:
        raise UserFacingError(f"--profile: expected one of {', '.join(config.trials.profiles)}, got {profile!r}")
    return config


@click.command("trials")
@click.option("--trials", "trials", type=click.IntRange(1, 1000000), default=20, show_default=True,
              help="Landings per strategy (the paper flew 20).")
@click.option("--strategy", "strategy", metavar="LIST", default=None,
              help=f"Comma-separated strategies of {', '.join(STRATEGY_NAMES)} "
                   "[default: trials.strategies of the config].")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Seed of the whole run; each trial's is derived from (seed, strategy, index).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--profile", default="default", show_default=True, help="A trials.profiles entry: default | harsh.")
@click.option(
    "--workers", type=click.IntRange(1, 1024), default=None, help="Parallel processes [default: local cores]."
)
@click.option(
    "--scheduler", metavar="ADDRESS", default=None,
    help="Run the trials on this Dask scheduler (tcp://HOST:PORT) instead of local processes.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown table here.")
@click.option(
    "--plot", "plot_path", type=click.Path(dir_okay=False), help="Write the final-position scatter (PNG) here."
)
def trials_command(
    trials, strategy, seed, config_path, profile, workers, scheduler, json_path, markdown_path, plot_path
) -> None:
    """Fly N seeded landings per strategy in simulated time; print the paper's Table 1 beside ours."""
    from autoland.trials import report as trials_report
    from autoland.trials.progress import Progress
    from autoland.trials.runner import default_workers, known_strategies, run_trials

    config = load_trials_config(config_path, profile)
    known = known_strategies()
    names = (
        tuple(s.strip() for s in strategy.split(",") if s.strip()) if strategy is not None else config.trials.strategies
    )
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        where = "--strategy" if strategy is not None else "trials.strategies"
        raise UserFacingError(
            f"{where}: expected a comma-separated subset of {', '.join(known)}, got {','.join(names) or 'nothing'!r}"
        )
    if len(set(names)) != len(names):
        raise UserFacingError(f"--strategy: a strategy is listed twice in {','.join(names)!r}")
    if scheduler is not None and workers is not None:
        raise UserFacingError("--workers: the Dask cluster's workers run the trials with --scheduler; give one of them")
    progress = Progress(trials * len(names), sys.stderr)
    retried = None
    start = time.perf_counter()
    if scheduler is None:
        workers = workers or default_workers()
        click.echo(f"autoland trials: {trials} x {', '.join(names)}, profile {profile}, seed {seed}, "
                   f"{workers} worker(s)", err=True)
        records = run_trials(config, names, trials, seed=seed, profile=profile, workers=workers,
                             on_result=progress.update)
    else:
        # Dask is imported only for a cluster run: it adds about a second to the start.
        from autoland.trials.cluster import ClusterError, run_on_cluster
        from autoland.trials.runner import plan_tasks, sort_records

        click.echo(f"autoland trials: {trials} x {', '.join(names)}, profile {profile}, seed {seed}, "
                   f"on the Dask scheduler {scheduler}", err=True)
        try:
            cluster_run = run_on_cluster(config, plan_tasks(names, trials, seed), address=scheduler, profile=profile,
                                         on_result=progress.update)
        except ClusterError as exc:
            raise UserFacingError(str(exc)) from None
        records, workers, retried = sort_records(cluster_run.records, names), cluster_run.workers, cluster_run.retried
        click.echo(f"autoland trials: {retried} trial(s) retried after a worker was lost", err=True)
    wall = time.perf_counter() - start
    run = {
        "command": _command_line(),
        "trials_per_strategy": trials,
        "strategies": list(names),
        "seed": seed,
        "profile": profile,
        "workers": workers,
        "scheduler": scheduler,
        "retried": retried,
        "config": config_path,
        "success_error_m": config.control.outcome.on_marker_error_m,  # control.outcome, as fly judges
        "success_yaw_deg": config.control.outcome.on_marker_yaw_deg,
        "wall_s": round(wall, 2),
        "machine": machine_info(),
    }
    document = trials_report.build_report(records, names, run)
    table = trials_report.markdown_table(document)
    write_output(json_path, json.dumps(document, indent=1) + "\n")
    write_output(markdown_path, table)
    if plot_path is not None:
        try:
            trials_report.plot_final_positions(document, plot_path, config.marker.size_m,
                                              config.control.outcome.on_marker_error_m)
        except OSError as exc:
            raise UserFacingError(f"{plot_path}: cannot write: {exc.strerror or exc}") from None
    click.echo(table, nl=False)
