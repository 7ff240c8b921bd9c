"""`autoland tune`: an Optuna search over config keys, scored by lock-step trials.

Each candidate is the base config with the sampled values laid over it; its score comes from
trials on the training seeds (autoland.trials.tune_space.ObjectiveWeights). The best candidate
and the base config are then flown on held-out seeds, so a gain that does not carry over shows.
The study lives in an Optuna journal file: a second run with the same file and study name goes
on where the first stopped. Trials run on the local pool or a Dask cluster (`runner`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import optuna
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend

from autoland.config import ConfigError
from autoland.params import load_config
from autoland.trials.tune_space import ObjectiveWeights, Parameter, SearchSpace, SpaceError, overlay

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

# Runs `trials` landings of one strategy from (config, seed): the local pool or a Dask cluster.
TrialRunner = Callable[["AutolandConfig", str, int, int], list[dict]]

# A campaign with no touchdown at all still needs an error and a time to be scored.
NO_TOUCHDOWN_ERROR_M = 1.0
NO_TOUCHDOWN_TIME_S = 60.0


@dataclass(frozen=True)
class Evaluation:
    trials: int
    success_rate: float
    mean_error_m: float  # over the trials that touched down
    mean_time_s: float
    score: float


@dataclass(frozen=True)
class TuneSettings:
    strategy: str
    profile: str
    trials: int  # per training seed
    training_seeds: tuple[int, ...]
    held_out_seeds: tuple[int, ...]
    held_out_trials: int
    candidates: int  # the study's total, counting those of earlier runs
    sampler_seed: int = 0


@dataclass
class TuneResult:
    settings: TuneSettings
    weights: ObjectiveWeights
    best_values: dict[str, Any]
    best_training: Evaluation
    best_held_out: Evaluation
    base_training: Evaluation
    base_held_out: Evaluation
    candidates: list[dict] = field(default_factory=list)  # every finished candidate, in order
    importance: dict[str, float] = field(default_factory=dict)
    resumed_candidates: int = 0  # finished before this run

    def to_dict(self) -> dict:
        return {
            "settings": asdict(self.settings),
            "weights": asdict(self.weights),
            "best_values": self.best_values,
            "best_training": asdict(self.best_training),
            "best_held_out": asdict(self.best_held_out),
            "base_training": asdict(self.base_training),
            "base_held_out": asdict(self.base_held_out),
            "importance": self.importance,
            "resumed_candidates": self.resumed_candidates,
            "candidates": self.candidates,
        }


def evaluate(records: Sequence[dict], weights: ObjectiveWeights) -> Evaluation:
    """Success rate, mean final error and mean landing time of some trial records, and their score."""
    n = len(records)
    outcomes = [r["outcome"] for r in records]
    success_rate = sum(bool(o["success"]) for o in outcomes) / n if n else 0.0
    errors = [o["final_error_m"] for o in outcomes if o["final_error_m"] is not None]
    times = [o["landing_time_s"] for o in outcomes if o["landing_time_s"] is not None]
    mean_error = sum(errors) / len(errors) if errors else NO_TOUCHDOWN_ERROR_M
    mean_time = sum(times) / len(times) if times else NO_TOUCHDOWN_TIME_S
    score = weights.score(success_rate, mean_error, mean_time)
    return Evaluation(n, round(success_rate, 4), round(mean_error, 5), round(mean_time, 3), round(score, 5))


def candidate_config(config_path: str | None, values: dict[str, Any]) -> AutolandConfig:
    return load_config(config_path, overrides=overlay(values))


def check_space(space: SearchSpace, config_path: str | None) -> None:
    """Every key exists and takes both ends of its range (or every choice): fail before any trial."""
    for parameter in space.parameters:
        ends = parameter.choices if parameter.choices is not None else (parameter.low, parameter.high)
        for value in ends:
            if parameter.integer and value is not None:
                value = int(value)
            try:
                candidate_config(config_path, {parameter.key: value})
            except ConfigError as exc:
                raise SpaceError(f"parameters.{parameter.key} = {value!r}: {exc}") from None


def _suggest(trial: optuna.Trial, parameter: Parameter) -> Any:
    if parameter.choices is not None:
        return trial.suggest_categorical(parameter.key, list(parameter.choices))
    assert parameter.low is not None and parameter.high is not None
    if parameter.integer:
        return trial.suggest_int(parameter.key, int(parameter.low), int(parameter.high), log=parameter.log)
    return trial.suggest_float(parameter.key, parameter.low, parameter.high, log=parameter.log)


def _fly(runner: TrialRunner, config: AutolandConfig, settings: TuneSettings, seeds: Sequence[int],
         trials: int) -> list[dict]:
    records: list[dict] = []
    for seed in seeds:
        records.extend(runner(config, settings.strategy, trials, seed))
    return records


def open_study(storage_path: str, study_name: str, sampler_seed: int) -> optuna.Study:
    storage = JournalStorage(JournalFileBackend(storage_path))
    sampler = optuna.samplers.TPESampler(seed=sampler_seed)
    return optuna.create_study(study_name=study_name, storage=storage, direction="maximize", sampler=sampler,
                               load_if_exists=True)


def _finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def tune(
    space: SearchSpace,
    settings: TuneSettings,
    runner: TrialRunner,
    *,
    storage_path: str,
    study_name: str,
    config_path: str | None = None,
    on_candidate: Callable[[int, Evaluation], None] | None = None,
) -> TuneResult:
    """Run the study up to `settings.candidates` finished candidates, then the held-out check."""
    if set(settings.training_seeds) & set(settings.held_out_seeds):
        raise SpaceError("--held-out-seeds: a held-out seed is also a training seed")
    check_space(space, config_path)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(storage_path, study_name, settings.sampler_seed)
    resumed = len(_finished(study))

    def objective(trial: optuna.Trial) -> float:
        values = {p.key: _suggest(trial, p) for p in space.parameters}
        config = candidate_config(config_path, values)
        evaluation = evaluate(_fly(runner, config, settings, settings.training_seeds, settings.trials), space.weights)
        for name, value in asdict(evaluation).items():
            trial.set_user_attr(name, value)
        if on_candidate is not None:
            on_candidate(trial.number, evaluation)
        return evaluation.score

    remaining = settings.candidates - resumed
    if remaining > 0:
        study.optimize(objective, n_trials=remaining)
    finished = _finished(study)
    best = study.best_trial
    best_values = dict(best.params)
    best_config = candidate_config(config_path, best_values)
    base_config = load_config(config_path)
    held_out = settings.held_out_seeds, settings.held_out_trials
    best_held_out = evaluate(_fly(runner, best_config, settings, *held_out), space.weights)
    training = settings.training_seeds, settings.trials
    base_training = evaluate(_fly(runner, base_config, settings, *training), space.weights)
    base_held_out = evaluate(_fly(runner, base_config, settings, *held_out), space.weights)
    best_training = Evaluation(**{k: best.user_attrs[k] for k in Evaluation.__dataclass_fields__})
    try:
        with warnings.catch_warnings():  # "importances will be equal" on a flat study: the table shows it
            warnings.simplefilter("ignore", UserWarning)
            importance = {k: round(float(v), 4) for k, v in optuna.importance.get_param_importances(study).items()}
    except (RuntimeError, ValueError):  # too few candidates, or a key that never varied
        importance = {}
    candidates = [
        {"number": t.number, "values": dict(t.params), "score": t.value,
         **{k: t.user_attrs.get(k) for k in ("success_rate", "mean_error_m", "mean_time_s")}}
        for t in finished
    ]
    return TuneResult(settings=settings, weights=space.weights, best_values=best_values, best_training=best_training,
                      best_held_out=best_held_out, base_training=base_training, base_held_out=base_held_out,
                      candidates=candidates, importance=importance, resumed_candidates=resumed)


def _row(name: str, e: Evaluation) -> str:
    return (f"| {name} | {e.trials} | {e.score:.4f} | {100 * e.success_rate:.1f} % | "
            f"{100 * e.mean_error_m:.2f} cm | {e.mean_time_s:.2f} s |")


def markdown_report(result: TuneResult, space_name: str) -> str:
    s = result.settings
    lines = [
        f"# autoland tune: {space_name}",
        "",
        f"{len(result.candidates)} candidates ({result.resumed_candidates} from an earlier run), strategy "
        f"`{s.strategy}`, profile `{s.profile}`; each scored on {s.trials} trials x training seeds "
        f"{', '.join(map(str, s.training_seeds))}; held out: {s.held_out_trials} trials x seeds "
        f"{', '.join(map(str, s.held_out_seeds))}.",
        f"Score = {result.weights.success:g} x success rate - {result.weights.error_m:g} x mean error (m) - "
        f"{result.weights.time_s:g} x mean landing time (s).",
        "",
        "| config | trials | score | success | mean error | mean time |",
        "|---|---|---|---|---|---|",
        _row("best, training seeds", result.best_training),
        _row("base config, training seeds", result.base_training),
        _row("best, held-out seeds", result.best_held_out),
        _row("base config, held-out seeds", result.base_held_out),
        "",
        "## Best values",
        "",
        "| key | value |",
        "|---|---|",
        *(f"| `{k}` | {v!r} |" for k, v in result.best_values.items()),
        "",
        "## Importance of each key (Optuna, over the candidates)",
        "",
    ]
    if result.importance:
        lines += ["| key | importance |", "|---|---|", *(f"| `{k}` | {v:.3f} |" for k, v in result.importance.items())]
    else:
        lines.append("Too few candidates to tell.")
    top = sorted(result.candidates, key=lambda c: -(c["score"] if c["score"] is not None else -math.inf))[:5]
    lines += ["", "## The best candidates (training seeds)", "", "| # | score | success | mean error | values |",
              "|---|---|---|---|---|"]
    for c in top:
        values = ", ".join(f"{k.rsplit('.', 1)[-1]}={v:.4g}" if isinstance(v, float) else f"{k.rsplit('.', 1)[-1]}={v}"
                           for k, v in c["values"].items())
        lines.append(f"| {c['number']} | {c['score']:.4f} | {100 * c['success_rate']:.1f} % | "
                     f"{100 * c['mean_error_m']:.2f} cm | {values} |")
    return "\n".join(lines) + "\n"


def plot_search(result: TuneResult, path: str) -> None:
    # matplotlib only when a plot is asked for.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numbers = [c["number"] for c in result.candidates]
    scores = [c["score"] for c in result.candidates]
    best_so_far = [max(scores[: i + 1]) for i in range(len(scores))]
    figure, axes = plt.subplots(figsize=(7, 4))
    axes.plot(numbers, scores, "o", color="tab:blue", label="candidate (training seeds)")
    axes.step(numbers, best_so_far, where="post", color="tab:orange", label="best so far")
    axes.axhline(result.best_held_out.score, color="tab:green", linestyle="--", label="best, held-out seeds")
    axes.axhline(result.base_held_out.score, color="tab:gray", linestyle=":", label="base config, held-out seeds")
    axes.set_xlabel("candidate")
    axes.set_ylabel("score")
    axes.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
