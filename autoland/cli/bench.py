"""`autoland bench ...`: measurements behind the defaults (docs/vision.md). Thin: options, files."""

from __future__ import annotations

import dataclasses
import json
import os

import click
import yaml

from autoland.cli.output import UserFacingError, write_output
from autoland.cli.trials import machine_info
from autoland.config import ConfigError, build_section, section_to_dict

# Each command imports its benchmark (and with it OpenCV, PyAV and the simulator) when it runs:
# the command line starts without them.


def _config(path: str | None):
    from autoland.params import load_config

    try:
        return load_config(path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None


def _parse_value(text: str):
    return yaml.safe_load(text)


@click.group("bench")
def bench_group() -> None:
    """Benchmarks against ground truth (vision, estimator; more join this group)."""


@bench_group.command("vision")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--frames", "frames_per_band", type=click.IntRange(1, 100000), default=400, show_default=True,
              help="Fully visible frames per height band.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--marker-free", "marker_free_frames", type=click.IntRange(0, 1000000), default=1000, show_default=True,
              help="Frames of the floor alone (false detections).")
@click.option("--solvers", default="epnp,ippe_square", show_default=True)
@click.option("--refinements", default="none,subpix,contour,apriltag,contour_subpix", show_default=True)
@click.option("--no-h264", is_flag=True, help="Skip the H.264 round trip (and its decode time).")
@click.option("--no-photos", is_flag=True, help="Skip the real photos (tests/data/photos), clean and degraded.")
@click.option(
    "--vary", metavar="KEY=V1,V2,...", help="Sweep one vision.* parameter at the default solver and refinement."
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
def bench_vision(config_path, frames_per_band, seed, marker_free_frames, solvers, refinements, no_h264, no_photos, vary,
                 json_path, markdown_path) -> None:
    """Detection and pose accuracy per height band, rendered by the simulator's camera, and on real photos."""
    from autoland.bench import vision as vision_bench
    from autoland.vision.params import VisionParams

    config = _config(config_path)
    solver_list = tuple(s for s in solvers.split(",") if s)
    refinement_list = tuple(r for r in refinements.split(",") if r)
    for name, chosen, known in (
        ("--solvers", solver_list, vision_bench.SOLVERS),
        ("--refinements", refinement_list, vision_bench.REFINEMENTS),
    ):
        unknown = [c for c in chosen if c not in known]
        if unknown or not chosen:
            raise UserFacingError(
                f"{name}: expected a comma-separated subset of {', '.join(known)}, got "
                f"{','.join(chosen) or 'nothing'!r}"
            )
    settings = vision_bench.BenchSettings(
        frames_per_band=frames_per_band,
        seed=seed,
        solvers=solver_list,
        refinements=refinement_list,
        h264=not no_h264,
        marker_free_frames=marker_free_frames,
        photos=not no_photos,
    )
    progress = lambda message: click.echo(message, err=True)  # noqa: E731
    if vary:
        key, _, values = vary.partition("=")

        fields = {f.name for f in dataclasses.fields(config.vision)}
        if key not in fields or not values:
            raise UserFacingError(
                f"--vary: expected KEY=V1,V2 with KEY one of {', '.join(sorted(fields))}, got {vary!r}"
            )
        parsed = [_parse_value(v) for v in values.split(",")]
        try:
            for value in parsed:  # each value must make a valid config section
                build_section(VisionParams, {**section_to_dict(config.vision), key: value}, "vision")
        except ConfigError as exc:
            raise UserFacingError(f"--vary: {exc}") from None
        result = vision_bench.sweep(config, key, parsed, settings, progress)
        text = vision_bench.sweep_markdown(result)
    else:
        result = vision_bench.run_vision_bench(config, settings, progress)
        text = vision_bench.markdown_report(result)
    write_output(json_path, json.dumps(result, indent=1) + "\n")
    write_output(markdown_path, text)
    click.echo(text, nl=False)


@bench_group.command("estimator")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--seeds", default="0,1,2", show_default=True, help="Comma-separated seeds; figures are their means.")
@click.option("--fixes", type=click.Choice(["rendered", "synthetic"]), default="rendered", show_default=True,
              help="Marker fixes from rendered frames through the vision pipeline, or truth plus noise.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
def bench_estimator(config_path, seeds, fixes, json_path, markdown_path) -> None:
    """Estimator RMSE on a scripted flight: delay-aware vs on arrival, both height modes; drift."""
    from autoland.bench import estimator as estimator_bench
    from autoland.bench import vision as vision_bench

    config = _config(config_path)
    try:
        seed_list = tuple(int(s) for s in seeds.split(",") if s.strip())
    except ValueError:
        raise UserFacingError(f"--seeds: expected comma-separated integers, got {seeds!r}") from None
    if not seed_list:
        raise UserFacingError("--seeds: at least one seed")
    if fixes == "rendered":
        factory = lambda seed: vision_bench.rendered_fix_source(config, seed)  # noqa: E731
    else:
        factory = estimator_bench.synthetic_fix_source
    result = estimator_bench.run_estimator_bench(config, factory, seed_list)
    result["fixes"] = fixes
    text = estimator_bench.markdown_report(result)
    write_output(json_path, json.dumps(result, indent=1) + "\n")
    write_output(markdown_path, text)
    click.echo(text, nl=False)


def _sizes(text: str) -> tuple[tuple[int, int], ...]:
    sizes = []
    for item in (s.strip() for s in text.split(",") if s.strip()):
        width, _, height = item.partition("x")
        if (
            not (width.isdigit() and height.isdigit())
            or int(width) % 2
            or int(height) % 2
            or not int(width)
            or not int(height)
        ):
            raise UserFacingError(f"--sizes: expected comma-separated even WIDTHxHEIGHT, got {item!r}")
        sizes.append((int(width), int(height)))
    if not sizes:
        raise UserFacingError("--sizes: at least one WIDTHxHEIGHT")
    return tuple(sizes)


def _pin(cpu: int | None) -> None:
    if cpu is None:
        return

    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, AttributeError, ValueError) as exc:
        raise UserFacingError(f"--cpu: cannot pin to CPU {cpu}: {exc}") from None


@bench_group.command("pipeline")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option(
    "--frames", type=click.IntRange(2, 100000), default=300, show_default=True, help="Frames per stream size."
)
@click.option(
    "--rounds", type=click.IntRange(1, 100), default=3, show_default=True, help="Passes; each frame keeps its fastest."
)
@click.option("--sizes", default="320x240,640x360", show_default=True, help="Stream sizes WIDTHxHEIGHT.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--cpu", type=click.IntRange(0, 4095), default=None, help="Pin the process to this CPU.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
def bench_pipeline(config_path, frames, rounds, sizes, seed, cpu, json_path, markdown_path) -> None:
    """Per-frame pipeline time, one thread: PaVE -> H.264 -> gray -> detect -> pose -> estimator -> controller."""
    from autoland.bench import pipeline as pipeline_bench

    config = _config(config_path)
    size_list = _sizes(sizes)
    _pin(cpu)
    result = pipeline_bench.run_pipeline_bench(
        config, size_list, frames, rounds, seed, lambda m: click.echo(m, err=True)
    )
    result["machine"] = machine_info()
    result["cpu"] = cpu
    text = pipeline_bench.markdown_report(result)
    write_output(json_path, json.dumps(result, indent=1) + "\n")
    write_output(markdown_path, text)
    click.echo(text, nl=False)


@bench_group.command("latency")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--flights", type=click.IntRange(1, 1000), default=3, show_default=True, help="Real-time landings flown.")
@click.option("--strategy", type=click.Choice(["slicing", "pid", "predictive", "px4", "ardupilot"]),
              help="Landing strategy (default: control.strategy).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the first flight's simulated world.")
@click.option("--dry-run-s", type=click.FloatRange(0.5, 3600), default=None,
              help="Dry runs of this length instead of landings (everything but the takeoff).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
@click.option("--live", is_flag=True,
              help="Fly each flight again with the live view on and a viewer subscribed to all channels; side by side.")
def bench_latency(config_path, flights, strategy, seed, dry_run_s, json_path, markdown_path, live) -> None:
    """Frame arrival -> AT datagram sent in the real-time station, against the simulated drone."""
    from autoland.bench import latency as latency_bench

    config = _config(config_path)
    try:
        result = latency_bench.run_latency_bench(
            config,
            flights=flights,
            strategy=strategy,
            seed=seed,
            dry_run_s=dry_run_s,
            live=live,
            progress=lambda m: click.echo(m, err=True),
        )
    except (OSError, RuntimeError) as exc:
        raise UserFacingError(f"bench latency: {exc}") from None
    result["machine"] = machine_info()
    text = latency_bench.markdown_report(result)
    write_output(json_path, json.dumps(result, indent=1) + "\n")
    write_output(markdown_path, text)
    click.echo(text, nl=False)


@bench_group.command("scale")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--trials", type=click.IntRange(1, 10000), default=6, show_default=True,
              help="Trials per strategy in each measurement.")
@click.option("--strategy", "strategy", metavar="LIST", default=None,
              help="Comma-separated strategies [default: trials.strategies of the config].")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON here.")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown report here.")
def bench_scale(config_path, trials, strategy, seed, json_path, markdown_path) -> None:
    """Trial throughput per core, on 1 and 2 local processes and a local Dask cluster, in one run."""
    from autoland.trials import scale as scale_bench

    config = _config(config_path)
    names = tuple(s for s in (strategy or ",".join(config.trials.strategies)).split(",") if s)
    result = scale_bench.measure(config, names, trials, seed, progress=lambda m: click.echo(m, err=True))
    result["machine"] = machine_info()
    text = scale_bench.markdown(result)
    write_output(json_path, json.dumps(result, indent=1) + "\n")
    write_output(markdown_path, text)
    click.echo(text, nl=False)
