"""`autoland sim`: serve a simulated AR.Drone 2.0 until Ctrl-C, for any AR.Drone client.

`autoland sim` is a group: with no sub-command it serves (the options below); sub-commands work on
the flight model. `--profile P --seed N` serves the drone of trial N of `autoland trials --profile P`
(run seed 0): its flight-model constants, start, delays, wind and calibration errors, so that one
drawn drone can be flown in real time (docs/simulator.md).
"""

from __future__ import annotations

import math
import time

import click

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.

_POLL_S = 0.2  # how often the takeoffs and touchdowns of the world are looked at


def takeoff_line(t_s: float) -> str:
    return f"takeoff at t={t_s:.2f} s"


def touchdown_line(touchdown) -> str:
    """One line from the world's Touchdown: what the simulated drone knows and the station does not."""
    return (
        f"touchdown at t={touchdown.t_s:.2f} s ({touchdown.cause}): descent {touchdown.descent_speed_m_s:.2f} m/s, "
        f"{touchdown.distance_to_marker_m * 100:.1f} cm from the marker, "
        f"yaw {abs(math.degrees(touchdown.yaw_error_rad)):.1f} deg"
    )


def profile_world_config(config, profile: str, trial: int):
    """(world config, conditions) of trial `trial` of profile `profile` (run seed 0); a bad name is one line."""
    from autoland.trials.randomise import profile_configs

    try:
        world_config, _station_config, conditions = profile_configs(config, profile, trial)
    except KeyError as exc:
        raise UserFacingError(str(exc.args[0])) from None
    return world_config, conditions


def flight_model_line(conditions) -> str:
    """The drawn flight-model constants of a trial, one line (those the profile leaves at the default say so)."""
    drawn = conditions.flight_model_dict()
    if not drawn:
        return "the configured flight model"
    return ", ".join(f"{name} {value:g}" for name, value in drawn.items())


class FlightEvents:
    """Turns the server's takeoff and touchdown lists into lines, each event once, in time order."""

    def __init__(self) -> None:
        self._takeoffs = 0
        self._touchdowns = 0

    def new_lines(self, server) -> list[str]:
        takeoffs, touchdowns = server.takeoffs, server.touchdowns
        events = [(t, takeoff_line(t)) for t in takeoffs[self._takeoffs :]]
        events += [(td.t_s, touchdown_line(td)) for td in touchdowns[self._touchdowns :]]
        self._takeoffs, self._touchdowns = len(takeoffs), len(touchdowns)
        return [line for _, line in sorted(events, key=lambda event: event[0])]


@click.group("sim", invoke_without_command=True)
@click.option("--host", default=None, help="Address to listen on [config server.host: 127.0.0.1].")
@click.option(
    "--at-port", type=click.IntRange(0, 65535), default=None, help="AT commands, UDP [5556; 0 = any free port]."
)
@click.option("--navdata-port", type=click.IntRange(0, 65535), default=None, help="Navdata, UDP [5554].")
@click.option("--video-port", type=click.IntRange(0, 65535), default=None, help="Video, TCP [5555].")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the world's noise and wind; with --profile also the trial whose drone is served.")
@click.option("--profile", default=None,
              help="Serve the drone of trial SEED of `autoland trials --profile PROFILE` (e.g. field).")
@click.pass_context
def sim_command(
    ctx: click.Context,
    host: str | None,
    at_port: int | None,
    navdata_port: int | None,
    video_port: int | None,
    config_path: str | None,
    seed: int,
    profile: str | None,
) -> None:
    """Serve a simulated AR.Drone 2.0 (AT, navdata and video) until Ctrl-C."""
    if ctx.invoked_subcommand is not None:
        return  # a sub-command does its own work
    from autoland.params import load_config
    from autoland.sim.server import SimDroneServer
    from autoland.sim.world import SimWorld

    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    if profile is not None:
        config, conditions = profile_world_config(config, profile, seed)
        click.echo(f"profile {profile}, trial {seed}: {flight_model_line(conditions)}")
    defaults = config.server
    host = defaults.host if host is None else host
    ports = {
        "at": defaults.at_port if at_port is None else at_port,
        "navdata": defaults.navdata_port if navdata_port is None else navdata_port,
        "video": defaults.video_port if video_port is None else video_port,
    }
    server = SimDroneServer(
        SimWorld(config, seed=seed),
        host=host,
        at_port=ports["at"],
        navdata_port=ports["navdata"],
        video_port=ports["video"],
        params=defaults,
    )
    try:
        server.start()
    except OSError as exc:
        server.stop()
        raise UserFacingError(
            f"cannot listen on {host} (AT {ports['at']}, navdata {ports['navdata']}, video {ports['video']}): "
            f"{exc.strerror or exc}"
        ) from None
    bound = server.ports
    events = FlightEvents()
    try:
        click.echo(
            f"simulated AR.Drone 2.0 on {host}: AT udp/{bound['at']}, navdata udp/{bound['navdata']}, "
            f"video tcp/{bound['video']} (Ctrl-C to stop)"
        )
        while True:
            time.sleep(_POLL_S)
            for line in events.new_lines(server):
                click.echo(line)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        stats = server.stats
        click.echo(
            f"stopped: {stats.at_commands} AT commands, {stats.navdata_sent} navdata packets, "
            f"{stats.video_frames} video frames"
        )
