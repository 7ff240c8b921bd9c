"""`autoland tune SPACE.yaml`: search config keys with Optuna, scored by lock-step trials. Thin."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import yaml

from autoland.cli.output import UserFacingError, write_output
from autoland.cli.trials import load_trials_config
from autoland.control.params import STRATEGY_NAMES

# Optuna, Dask and the runtime stack are imported by the command when it runs.


def _seeds(text: str, option: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise UserFacingError(f"{option}: expected comma-separated whole numbers, got {text!r}") from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise UserFacingError(f"{option}: expected distinct seeds >= 0, got {text!r}")
    return seeds


@click.command("tune")
@click.argument("space_path", metavar="SPACE.yaml", type=click.Path(dir_okay=False))
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="Base YAML the candidates start from.")
@click.option("--strategy", type=click.Choice(STRATEGY_NAMES), default=None,
              help="The strategy flown [default: control.strategy of the config].")
@click.option("--profile", default="default", show_default=True, help="The trials profile.")
@click.option("--candidates", type=click.IntRange(1, 100000), default=20, show_default=True,
              help="Candidates in the study, counting those of an earlier run of the same study.")
@click.option("--trials", type=click.IntRange(1, 100000), default=20, show_default=True,
              help="Landings per candidate and training seed.")
@click.option("--training-seeds", default="1000", show_default=True, help="Comma-separated seeds scored while tuning.")
@click.option("--held-out-seeds", default="0", show_default=True,
              help="Comma-separated seeds the best candidate is checked on at the end.")
@click.option("--held-out-trials", type=click.IntRange(1, 100000), default=None,
              help="Landings per held-out seed [default: --trials].")
@click.option("--storage", type=click.Path(dir_okay=False), default=None,
              help="Optuna journal file; the study resumes from it [default: OUTPUT with .journal].")
@click.option("--study", "study_name", default=None, help="Study name in the journal [default: the space file's stem].")
@click.option("--sampler-seed", type=click.IntRange(0, 2**32 - 1), default=0, show_default=True,
              help="Seed of Optuna's TPE sampler.")
@click.option("--workers", type=click.IntRange(1, 1024), default=None, help="Local processes [default: local cores].")
@click.option("--scheduler", metavar="ADDRESS", default=None, help="Run the trials on this Dask scheduler.")
@click.option("-o", "--output", "output_path", type=click.Path(dir_okay=False), default="tuned.yaml",
              show_default=True, help="The best candidate as a config overlay (for --config).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the report as JSON here.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), help="Write a plot of the search (PNG) here.")
def tune_command(space_path, config_path, strategy, profile, candidates, trials, training_seeds, held_out_seeds,
                 held_out_trials, storage, study_name, sampler_seed, workers, scheduler, output_path, report_path,
                 json_path, plot_path) -> None:
    """Search the keys of SPACE.yaml with Optuna; write the best overlay and a report.

    Each candidate is scored on --trials landings per training seed (success, then mean error,
    then time; weights in the space file); the best one and the base config are then flown on the
    held-out seeds, so over-fitting shows.
    """
    from autoland.trials import tune as tuning
    from autoland.trials.progress import Progress
    from autoland.trials.runner import default_workers, run_trials
    from autoland.trials.tune_space import SpaceError, load_space, overlay

    if scheduler is not None and workers is not None:
        raise UserFacingError("--workers: the Dask cluster's workers run the trials with --scheduler; give one of them")
    try:
        space = load_space(space_path)
    except SpaceError as exc:
        raise UserFacingError(str(exc)) from None
    config = load_trials_config(config_path, profile)
    for path in (output_path, report_path, json_path, plot_path, storage):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise UserFacingError(f"{path}: its folder does not exist")
    settings = tuning.TuneSettings(
        strategy=strategy or config.control.strategy, profile=profile, trials=trials,
        training_seeds=_seeds(training_seeds, "--training-seeds"), held_out_seeds=_seeds(held_out_seeds,
                                                                                         "--held-out-seeds"),
        held_out_trials=held_out_trials or trials, candidates=candidates, sampler_seed=sampler_seed,
    )
    storage = storage or str(Path(output_path).with_suffix(".journal"))
    per_candidate = trials * len(settings.training_seeds)
    progress = Progress(candidates * per_candidate + 2 * settings.held_out_trials * len(settings.held_out_seeds)
                        + per_candidate, sys.stderr)

    if scheduler is None:
        local_workers = workers or default_workers()

        def runner(candidate, name, count, seed):
            return run_trials(candidate, [name], count, seed=seed, profile=profile, workers=local_workers,
                              on_result=progress.update)
        where = f"{local_workers} local worker(s)"
    else:
        # Dask only for a cluster run.
        from autoland.trials.cluster import run_on_cluster
        from autoland.trials.runner import plan_tasks, sort_records

        def runner(candidate, name, count, seed):
            run = run_on_cluster(candidate, plan_tasks([name], count, seed), address=scheduler, profile=profile,
                                 on_result=progress.update)
            return sort_records(run.records, [name])
        where = f"the Dask scheduler {scheduler}"

    click.echo(f"autoland tune: {len(space.parameters)} key(s), {candidates} candidates x {per_candidate} landings "
               f"of {settings.strategy}, on {where}; study in {storage}", err=True)
    try:
        result = tuning.tune(space, settings, runner, storage_path=storage,
                             study_name=study_name or Path(space_path).stem, config_path=config_path)
    except SpaceError as exc:
        raise UserFacingError(str(exc)) from None
    if result.resumed_candidates:
        click.echo(f"autoland tune: resumed a study of {result.resumed_candidates} candidate(s)", err=True)
    header = (f"# autoland tune overlay: best of {len(result.candidates)} candidates on {Path(space_path).name}\n"
              f"# training score {result.best_training.score:.4f}, held-out {result.best_held_out.score:.4f} "
              f"(base config {result.base_held_out.score:.4f})\n")
    write_output(output_path, header + yaml.safe_dump(overlay(result.best_values), sort_keys=False))
    report = tuning.markdown_report(result, Path(space_path).name)
    write_output(report_path, report)
    write_output(json_path, json.dumps(result.to_dict(), indent=1) + "\n")
    if plot_path is not None:
        tuning.plot_search(result, plot_path)
    click.echo(report, nl=False)
