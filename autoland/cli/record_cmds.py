"""`autoland plot`, `autoland export` and `autoland replay`: looking at recorded flights."""

from __future__ import annotations

import click

from autoland.config import ConfigError
from autoland.params import load_config


def _open(path: str):
    from autoland.cli import UserFacingError
    from autoland.record.reader import RecordingError, read_recording

    try:
        recording = read_recording(path)
    except RecordingError as exc:
        raise UserFacingError(str(exc)) from None
    for problem in recording.problems:
        click.echo(f"autoland: warning: {path}: {problem}", err=True)
    return recording


@click.command("plot")
@click.argument("flight", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False), help="PNG file to write.")
def plot_cmd(flight: str, output: str) -> None:
    """Plot FLIGHT.mcap like the paper's Figure 14, with a top view over the marker."""
    from autoland.cli import UserFacingError
    from autoland.record.plot import plot_flight

    recording = _open(flight)
    try:
        plot_flight(recording, output)
    except ValueError as exc:
        raise UserFacingError(str(exc)) from None
    except OSError as exc:
        raise UserFacingError(f"{output}: cannot write: {exc.strerror or exc}") from None
    click.echo(f"wrote {output}")


@click.command("export")
@click.argument("flight", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["csv", "jsonl"]), default="csv", show_default=True)
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Directory for one file per channel.")
def export_cmd(flight: str, fmt: str, output: str) -> None:
    """Export every channel of FLIGHT.mcap to DIR, one file per channel."""
    from autoland.cli import UserFacingError
    from autoland.record.export import export_recording

    recording = _open(flight)
    try:
        written = export_recording(recording, output, fmt)
    except OSError as exc:
        raise UserFacingError(f"{output}: cannot write: {exc.strerror or exc}") from None
    counts = recording.counts()
    for topic, path in written.items():
        click.echo(f"{path}  ({counts.get(topic, 0)} messages from {topic})")


LIVE_DEFAULT = "127.0.0.1:8765"  # autoland.station.live.DEFAULT_LIVE_ADDRESS (not imported at CLI start)


@click.command("replay")
@click.argument("flight", type=click.Path(dir_okay=False))
@click.option("--fast", is_flag=True, help="As fast as possible instead of at the recorded speed.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False),
              help="YAML merged onto the flight's recorded config (offline tuning).")
@click.option("--live", "live", is_flag=False, flag_value=LIVE_DEFAULT, default=None, metavar="[HOST:PORT]",
              help=f"Instead: play the recording to Foxglove over WebSocket at its recorded speed, from the "
                   f"first viewer's connection (default {LIVE_DEFAULT}; port 0: any).")
def replay_cmd(flight: str, fast: bool, config_path: str | None, live: str | None) -> None:
    """Re-run vision and estimation over FLIGHT.mcap's raw channels; report how the new
    estimates differ from the recorded ones. With --live, play it to Foxglove instead."""
    from autoland.cli import UserFacingError
    from autoland.station.replay import ReplayError, replay_recording

    if live is not None and fast:
        raise UserFacingError("--live plays at the recorded speed: it excludes --fast")
    recording = _open(flight)
    try:
        config = load_config(config_path, base=recording.config(), base_name=f"{recording.path} (recorded config)")
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    if live is not None:
        _play_live(recording, config, live)
        return
    try:
        report = replay_recording(recording, config, realtime=not fast)
    except ReplayError as exc:
        raise UserFacingError(str(exc)) from None
    for line in report.lines():
        click.echo(line)


def _play_live(recording, config, address: str) -> None:
    """`replay --live`: the recording's Foxglove channels (made again from its raw video and derived
    channels, so files older than those channels play too) to a live server, at the recorded speed."""
    import time

    from autoland.cli import UserFacingError
    from autoland.record.foxglove_channels import FoxgloveChannels
    from autoland.station.live import LiveError, LiveServer, flight_view, parse_address, play_recording

    try:
        host, port = parse_address(address)
        server = LiveServer(host, port, message_backlog=config.record.foxglove_live_backlog)
    except LiveError as exc:
        raise UserFacingError(str(exc)) from None
    with server:
        click.echo(f"live: serving {server.url}; waiting for a Foxglove client (Open connection, Foxglove "
                   "WebSocket; layout config/foxglove-layout.json)", err=True)
        while server.clients == 0:
            time.sleep(0.05)
        time.sleep(0.5)  # the client's subscriptions follow its connection
        click.echo(f"live: playing {recording.path} ({recording.duration_s():.1f} s) at the recorded speed", err=True)
        try:
            result = play_recording(recording, FoxgloveChannels(flight_view(config)), server.publish, derived=True)
        except KeyboardInterrupt:
            click.echo("live: stopped", err=True)
            return
    click.echo(f"live: played {result.inputs} recorded messages as {result.published} Foxglove messages "
               f"in {result.wall_s:.1f} s ({server.dropped} dropped for slow clients)")


COMMANDS = (plot_cmd, export_cmd, replay_cmd)

