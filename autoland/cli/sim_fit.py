"""`autoland sim fit`: the simulated drone's flight-model constants fitted to flight data."""

from __future__ import annotations

from typing import Any

import click

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError

# The fit modules (numpy) and matplotlib are imported by the command when it runs, so that the
# command line starts without them.


def _merge(parts: list, source: str):
    """One FlightData from the parts the files gave; each kind of series from one file only."""
    from autoland.sim.fit.data import FlightData

    chosen: dict[str, tuple[str, Any]] = {}
    for name, data in parts:
        for kind in ("commands", "pose", "navdata"):
            series = getattr(data, kind)
            if series is None:
                continue
            if kind in chosen:
                raise UserFacingError(f"{name}: gives {kind} too, already given by {chosen[kind][0]}: give one")
            chosen[kind] = (name, series)
    return FlightData(source=source, **{kind: series for kind, (_, series) in chosen.items()})


@click.command("fit")
@click.argument("recording", required=False, type=click.Path(dir_okay=False))
@click.option("--flight", "flight_csv", type=click.Path(dir_okay=False),
              help="CSV of the PCMDs sent beside motion capture (columns: docs/simulator.md).")
@click.option("--navdata", "navdata_csv", type=click.Path(dir_okay=False),
              help="Navdata CSV in ardrone_autonomy's conventions (with --mocap: the sensors).")
@click.option("--mocap", "mocap_csv", type=click.Path(dir_okay=False),
              help="Motion-capture CSV: t_s, x_m, y_m, z_m, qx, qy, qz, qw.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False),
              help="The model to start from and to hold fixed where the data say nothing [the defaults, "
                   "with a recording's own config].")
@click.option("-o", "--output", "output", default="sim_fit", show_default=True, type=click.Path(file_okay=False),
              help="Directory for sim_fit.yaml, fit_report.md, fit_report.json and the plots.")
@click.option("--no-plots", is_flag=True, help="Do not draw the PNG plots.")
def sim_fit_command(recording: str | None, flight_csv: str | None, navdata_csv: str | None, mocap_csv: str | None,
                    config_path: str | None, output: str, no_plots: bool) -> None:
    """Fit the simulated drone's flight model to RECORDING.mcap (PCMDs out, navdata in) and/or
    CSVs; write a `sim:` overlay and a fit report."""
    from autoland.params import load_config
    from autoland.sim.fit.data import FitDataError, FlightData
    from autoland.sim.fit.identify import assumptions_from, identify
    from autoland.sim.fit.readers import (
        read_flight_csv,
        read_mocap_csv,
        read_navdata_csv,
        read_recording_flight_and_config,
    )
    from autoland.sim.fit.report import left_out, overlay, write_report

    if not any((recording, flight_csv, navdata_csv, mocap_csv)):
        raise UserFacingError("nothing to fit: give a RECORDING.mcap, --flight CSV or --navdata CSV --mocap CSV")
    parts: list[tuple[str, FlightData]] = []
    recorded_config: dict = {}
    try:
        if recording:
            flight, recorded_config = read_recording_flight_and_config(recording)
            parts.append((recording, flight))
        if flight_csv:
            parts.append((flight_csv, read_flight_csv(flight_csv)))
        if navdata_csv:
            parts.append((navdata_csv, FlightData(navdata_csv, navdata=read_navdata_csv(navdata_csv))))
        if mocap_csv:
            parts.append((mocap_csv, FlightData(mocap_csv, pose=read_mocap_csv(mocap_csv))))
        data = _merge(parts, " + ".join(name for name, _ in parts))
        try:  # a recording's own config first (the model the flight ran with), then --config
            config = load_config(config_path, base=recorded_config, base_name=f"{recording} (recorded config)")
        except ConfigError as exc:
            raise UserFacingError(str(exc)) from None
        result = identify(data, assumptions_from(config.sim))
    except FitDataError as exc:
        raise UserFacingError(str(exc)) from None
    try:
        files = write_report(result, output, plots=not no_plots)
    except OSError as exc:
        raise UserFacingError(f"{output}: cannot write: {exc.strerror or exc}") from None
    for axis in result.axes:
        explained = "" if axis.variance_explained is None else f", {100 * axis.variance_explained:.1f} % explained"
        click.echo(f"{axis.axis}: {'fitted' if axis.identified else 'not fitted'} ({axis.reason}{explained})")
    tree, comments = overlay(result)
    for key_path, comment in comments.items():
        click.echo(f"  sim.{'.'.join(key_path)}: {comment.removeprefix('fitted: ')}")
    for line in left_out(result):
        click.echo(f"  left out: {line}")
    if not tree["sim"]:
        click.echo("nothing identified: the overlay is empty")
    for what, written in files.items():
        if not what.startswith("plot"):
            click.echo(f"wrote {written}")
