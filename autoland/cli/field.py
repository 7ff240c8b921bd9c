"""`autoland field`: field campaigns. `field fly` flies one flight into a campaign folder (with
`autoland fly` itself), `field measure` stores a touchdown measured on the floor, `field report`
gives the paper's Table 1 over the measured flights per config variant, beside the trials'
prediction. The logic is in autoland/field/; this module is options and files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from autoland.cli import fly as fly_cli
from autoland.cli.output import UserFacingError, write_output
from autoland.cli.trials import load_trials_config
from autoland.config import ConfigError

# The runtime stack (OpenCV, the simulator, the trials) is imported by each command when it runs,
# so that the command line starts without it.

_FIELD_SETS = {"summary_json": "--summary-json", "record_dir": "--record-dir", "no_record": "--no-record",
               "dry_run": "--dry-run"}
_LOCKSTEP_TAKES = {"sim", "yes", "config_path", "strategy", "marker_id", "marker_size", "sim_seed"}


@click.group("field")
def field_group() -> None:
    """Field campaigns: fly into a campaign folder, measure each touchdown, report Table 1."""


def _parse_fly_options(fly_args: tuple[str, ...]) -> dict:
    """`autoland fly`'s own parse of the options passed through (bad ones: its usage error)."""
    context = fly_cli.fly.make_context("autoland field fly DIR", list(fly_args))
    params = dict(context.params)
    for key, option in _FIELD_SETS.items():
        if params.get(key):
            raise UserFacingError(f"field fly: {option} is not for a campaign flight (the campaign folder sets "
                                  "the recording and the summary, and a dry run lands nowhere)")
    return params


@field_group.command("fly", context_settings={"ignore_unknown_options": True, "allow_extra_args": True},
                     epilog="\b\nEvery option of `autoland fly` is passed to it (see `autoland fly --help`), but\n"
                            "--summary-json, --record-dir, --no-record and --dry-run, which the campaign sets.")
@click.argument("campaign", type=click.Path(file_okay=False))
@click.option("--lockstep", is_flag=True,
              help="Fly the simulated drone in simulated time (no sockets, seconds not minutes) to rehearse a "
                   "campaign; takes --config, --strategy, --marker-id, --marker-size, --sim-seed; exits as "
                   "autoland fly would.")
@click.argument("fly_args", nargs=-1, type=click.UNPROCESSED)
def field_fly(campaign, lockstep, fly_args) -> None:
    """Fly one flight into the next numbered folder of CAMPAIGN (created if need be): its
    recording, config.yaml and summary.json; then ask for the measured touchdown (on a terminal),
    or fill it from the simulated truth (--sim, --lockstep)."""
    from autoland.field.campaign import CampaignError, fly_lockstep

    params = _parse_fly_options(fly_args)
    config = fly_cli._load(params["config_path"], params["strategy"], params["marker_id"], params["marker_size"])
    if lockstep:
        extra = [key for key, value in params.items() if key not in _LOCKSTEP_TAKES and value not in (None, False)]
        if extra:
            raise UserFacingError(f"field fly --lockstep: --{extra[0].replace('_', '-')} is for a flight over a link")
        try:
            flight = fly_lockstep(campaign, config, seed=params["sim_seed"])
        except CampaignError as exc:
            raise UserFacingError(str(exc)) from None
        summary = flight.summary
        click.echo(f"{flight.name}: {summary.get('result')}, estimated {_cm(summary.get('final_error_m'))}; "
                   f"recorded {flight.recording}", err=True)
        _tell_measurement(flight.recording, flight.measurement)
        sys.exit(flight.exit_code if flight.exit_code is not None else 0)
    sys.exit(_fly_realtime(campaign, config, fly_args, params))


def _cm(value) -> str:
    return "no touchdown" if value is None else f"{100 * value:.1f} cm"


def _tell_measurement(recording, measurement) -> None:
    from autoland.field.measure import measure_path

    if measurement is None:
        click.echo(f"not measured: autoland field measure {recording} --distance-cm X --yaw-deg Y", err=True)
    else:
        click.echo(f"{measure_path(recording)}: {measurement.distance_cm:g} cm, {measurement.yaw_deg:g} deg "
                   f"({measurement.source})", err=True)


def _fly_realtime(campaign, config, fly_args, params) -> int:
    from autoland.field.campaign import (
        CONFIG_NAME,
        SUMMARY_NAME,
        CampaignError,
        new_flight_folder,
        read_flight,
        recording_of,
        write_config,
    )
    from autoland.field.measure import MeasurementError, from_sim_truth, prompt_measurement, write_measurement

    try:
        folder = new_flight_folder(campaign)
        write_config(folder, config)
    except (CampaignError, OSError) as exc:
        raise UserFacingError(str(exc)) from None
    summary_path = folder / SUMMARY_NAME
    args = [*fly_args, "--record-dir", str(folder), "--summary-json", str(summary_path)]
    code = 0
    try:
        fly_cli.fly.main(args=args, prog_name="autoland fly", standalone_mode=False)
    except SystemExit as exc:  # fly ends with its documented exit code
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        recording = recording_of(folder)
        if recording is None:  # nothing flew (refused, or an error before the takeoff): keep no folder
            for leftover in (summary_path, folder / CONFIG_NAME):
                leftover.unlink(missing_ok=True)
            try:
                folder.rmdir()
                click.echo(f"{folder.name}: nothing recorded, folder removed", err=True)
            except OSError:
                pass
    if recording is None:
        return code
    try:
        flight = read_flight(folder)
    except CampaignError as exc:
        raise UserFacingError(str(exc)) from None
    measurement = None
    if flight.simulated:
        measurement = from_sim_truth(flight.summary.get("sim_truth"))
    elif sys.stdin.isatty():
        def ask(question: str) -> str | None:
            click.echo(question, err=True, nl=False)
            line = sys.stdin.readline()
            return line if line else None

        try:
            measurement = prompt_measurement(ask, lambda text: click.echo(text, err=True), where=str(recording))
        except (KeyboardInterrupt, EOFError):
            measurement = None
    if measurement is not None:
        try:
            write_measurement(recording, measurement)
        except MeasurementError as exc:
            raise UserFacingError(str(exc)) from None
    _tell_measurement(recording, measurement)
    return code


@field_group.command("measure")
@click.argument("flight", type=click.Path())
@click.option("--distance-cm", required=True, metavar="X",
              help="Measured touchdown distance, the bottom camera's lens to the marker centre, in cm.")
@click.option("--yaw-deg", required=True, metavar="Y",
              help="Measured yaw, the drone's nose against the marker's x axis (its right edge), in deg.")
@click.option("--note", default="", help="One line kept with the measurement.")
def field_measure(flight, distance_cm, yaw_deg, note) -> None:
    """Store the measured touchdown of FLIGHT (its .mcap, or its flight folder) as
    FLIGHT.measure.json beside the recording (replacing an earlier one)."""
    from autoland.field.campaign import recording_of
    from autoland.field.measure import MeasurementError, checked, measure_path, now_utc, write_measurement

    path = Path(flight)
    recording = recording_of(path) if path.is_dir() else path
    if recording is None:
        raise UserFacingError(f"{path}: no .mcap recording in this folder")
    if recording.suffix != ".mcap":
        raise UserFacingError(f"{recording}: expected a flight recording (.mcap)")
    if not recording.is_file():
        raise UserFacingError(f"{recording}: no such recording")
    try:
        measurement = checked(distance_cm, yaw_deg, note=note, measured_utc=now_utc(), where=str(recording),
                              names=("--distance-cm", "--yaw-deg"))
        replaced = measure_path(recording).exists()
        written = write_measurement(recording, measurement)
    except MeasurementError as exc:
        raise UserFacingError(str(exc)) from None
    click.echo(f"{written}: {measurement.distance_cm:g} cm, {measurement.yaw_deg:g} deg"
               + (" (replaced the earlier measurement)" if replaced else ""))


@field_group.command("report")
@click.argument("campaign", type=click.Path(file_okay=False))
@click.option("--config", "config_path", type=click.Path(dir_okay=False),
              help="User YAML merged onto the defaults: its control.outcome judges every flight.")
@click.option("--predict-trials", type=click.IntRange(0, 100000), default=20, show_default=True,
              help="Lock-step trials per variant for the prediction (0: no prediction).")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Seed of the prediction's trials.")
@click.option("--profile", default="default", show_default=True, help="The trials.profiles entry of the prediction.")
@click.option("--workers", type=click.IntRange(1, 1024), default=1, show_default=True,
              help="Parallel processes for the prediction.")
@click.option("--json", "json_path", is_flag=False, flag_value="-", default=None, metavar="[FILE]",
              help="Write the report as JSON to FILE (alone, or '-': to stdout instead of the table).")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False), help="Write the Markdown table here.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
              help="Write the touchdown scatter (PNG) here.")
def field_report(campaign, config_path, predict_trials, seed, profile, workers, json_path, markdown_path,
                 plot_path) -> None:
    """The paper's Table 1 over CAMPAIGN's measured flights, per config variant, beside what the
    lock-step trials predict for the same config."""
    from autoland.field.campaign import CampaignError, read_campaign
    from autoland.field.measure import MeasurementError
    from autoland.field.report import (
        build_field_report,
        group_variants,
        markdown_field_table,
        plot_touchdowns,
        predict,
        variant_label,
    )
    from autoland.trials.progress import Progress

    config = load_trials_config(config_path, profile)
    try:
        flights = read_campaign(campaign)
    except (CampaignError, MeasurementError) as exc:
        raise UserFacingError(str(exc)) from None
    if not flights:
        raise UserFacingError(f"{campaign}: no flights yet (autoland field fly {campaign} ...)")
    criteria = config.control.outcome
    predictions = {}
    to_predict = [v for v in group_variants(flights) if any(f.measurement is not None for f in v.flights)]
    if predict_trials and to_predict:
        progress = Progress(predict_trials * len(to_predict), sys.stderr)
        for variant in to_predict:
            label = variant_label({"index": variant.index, "simulated": variant.simulated})
            click.echo(f"predicting {label} ({variant.name}): {predict_trials} lock-step trials, seed {seed}", err=True)
            try:
                predictions[variant.index] = predict(variant, criteria, trials=predict_trials, seed=seed,
                                                     profile=profile, workers=workers, on_result=progress.update)
            except ConfigError as exc:
                raise UserFacingError(str(exc)) from None
    run = {"campaign": str(campaign), "config": config_path, "predict_trials": predict_trials, "seed": seed,
           "profile": profile}
    report = build_field_report(flights, criteria, predictions=predictions, run=run)
    table = markdown_field_table(report)
    document = json.dumps(report, indent=1) + "\n"
    if json_path == "-":
        click.echo(document, nl=False)
    else:
        write_output(json_path, document)
    write_output(markdown_path, table)
    if plot_path is not None:
        try:
            plot_touchdowns(report, plot_path)
        except OSError as exc:
            raise UserFacingError(f"{plot_path}: cannot write: {exc.strerror or exc}") from None
    if json_path != "-":
        click.echo(table, nl=False)
