"""`autoland fly`: land a drone on the marker; `autoland check`: the preflight on its own.

Exit codes of `autoland fly` (autoland/station/summary.py):
  0 landed on the marker (a --dry-run: preflight passed, navdata and video flowed)
  1 error (bad config, cannot start)       2 bad command line
  3 preflight refused the flight           4 link lost (hover commanded; the drone's watchdog lands it)
  5 aborted by Ctrl-C, SIGTERM, SIGHUP or the land key (landed where it was; a second Ctrl-C
    or the x key cuts the motors)
  6 timeout                                7 landed, but not on the marker (or the wrong marker)
  8 the drone did not take off             9 crashed      10 lost control
  11 a limit breached (control.limits)     12 landed, the emergency reset failed
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from autoland.control.params import STRATEGY_NAMES
from autoland.record.messages import identification_message
from autoland.station import summary as codes
from autoland.station.status import format_identification

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

_EPILOG = "\b\nExit codes: " + "; ".join(f"{k} {v}" for k, v in codes.EXIT_CODE_TEXT.items())

# ---- field operation: the address default, the checks before connecting, the takeoff confirmation
HOST_ENV = "AUTOLAND_HOST"  # the drone's address when --host is not given (before link.host)
_KEYS_EPILOG = (
    "\b\nKeys on a terminal: l land now, x cut the motors, p or space pause (the drone hovers);\n"
    "while paused w/s forward/back, a/d left/right, q/e turn left/right, i/k up/down; r resume.\n"
    "Ctrl-C, SIGTERM and SIGHUP land where it is; a second Ctrl-C cuts the motors.\n"
)


def _real_host(config: AutolandConfig, host: str | None) -> str:
    return host or os.environ.get(HOST_ENV) or config.link.host


def _check_before_connecting(config: AutolandConfig, *, summary_json=None, record_dir=None) -> None:
    """Settings and output paths, before the drone is contacted: the first problem as one line."""
    from autoland.cli import UserFacingError
    from autoland.station.preflight import output_problems, settings_problems

    problems = settings_problems(config) + output_problems(summary_json, record_dir)
    if problems:
        raise UserFacingError(problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))


def _confirm_takeoff(config: AutolandConfig, host: str, status) -> bool:
    """Ask on the terminal before a real drone takes off (True: confirmed)."""
    marker = config.control.marker_guess_m
    status.message(f"take off the drone at {host}? It climbs to {config.control.climb_height_m:g} m, flies to the "
                   f"marker guess ({marker[0]:g}, {marker[1]:g}) m and cuts its motors at "
                   f"{config.control.cut_height_m * 100:g} cm over the marker.")
    sys.stderr.write("type y and Enter to take off, anything else to stop: ")
    sys.stderr.flush()
    try:
        answer = sys.stdin.readline()
    except (OSError, ValueError):
        return False
    return answer.strip().lower() in ("y", "yes")


def _load(config_path, strategy=None, marker_id=None, marker_size=None):
    from autoland.cli import UserFacingError
    from autoland.config import ConfigError
    from autoland.params import load_config

    overrides: dict = {}
    if strategy is not None:
        overrides.setdefault("control", {})["strategy"] = strategy
    if marker_id is not None:
        overrides.setdefault("marker", {})["id"] = marker_id
    if marker_size is not None:
        overrides.setdefault("marker", {})["size_m"] = marker_size
    try:
        return load_config(config_path, overrides=overrides)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None


LINK_SCHEMES = ("udp", "sim", "replay")


@contextlib.contextmanager
def open_link(uri: str, config: AutolandConfig, *, sim_seed: int = 0, sim_marker_id: int | None = None,
              world_config: AutolandConfig | None = None):
    """(link, server or None) for a drone named by a URI, started; closed on exit.

      udp://HOST            the drone at HOST on its standard ports (udp:// alone: link.host)
      sim://[?seed=N]       a simulated drone started here on loopback ephemeral ports, flown over
                            real sockets in real time (the seed defaults to `sim_seed`; the world
                            is built from `world_config`, default `config`); its marker has the id
                            `sim_marker_id` (None: the world config's marker.id)
      replay://FLIGHT.mcap  a recorded flight played at its recorded speed (commands are logged)
    """
    from urllib.parse import parse_qs, urlsplit

    from autoland.ardrone.link import ArDroneLink, LinkError
    from autoland.cli import UserFacingError

    parts = urlsplit(uri)
    if parts.scheme not in LINK_SCHEMES:
        raise UserFacingError(f"drone URI {uri!r}: the scheme must be one of {', '.join(LINK_SCHEMES)}")
    if parts.scheme == "replay":
        from autoland.record.reader import RecordingError, read_recording
        from autoland.record.replay_link import ReplayDrone

        try:
            recording = read_recording(parts.netloc + parts.path)
        except RecordingError as exc:
            raise UserFacingError(str(exc)) from None
        with ReplayDrone(recording, params=config.link, realtime=True) as drone:
            yield drone, None
        return
    server = None
    if parts.scheme == "sim":
        from autoland.sim.server import SimDroneServer
        from autoland.sim.world import SimWorld

        seeds = parse_qs(parts.query).get("seed")
        try:
            seed = int(seeds[-1]) if seeds else sim_seed
        except ValueError:
            raise UserFacingError(f"drone URI {uri!r}: the seed must be an integer") from None
        world_config = world_config or config
        if sim_marker_id is not None:  # the simulated floor's marker, independent of the station's setting
            world_config = dataclasses.replace(world_config,
                                               marker=dataclasses.replace(world_config.marker, id=sim_marker_id))
        server = SimDroneServer(SimWorld(world_config, seed), host="127.0.0.1", params=config.server)
        server.start()
    try:
        if server is not None:
            ports = server.ports
            link = ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], ports["video"], params=config.link,
                               control_port=ports["control"])
        else:
            link = ArDroneLink(parts.hostname or config.link.host, params=config.link)
        try:
            link.start()
        except (LinkError, OSError) as exc:
            raise UserFacingError(f"cannot connect to the drone: {exc}") from None
        try:
            yield link, server
        finally:
            link.close()
    finally:
        if server is not None:
            server.stop()


def _drone(config: AutolandConfig, sim: bool, host: str | None, sim_seed: int, sim_marker_id: int | None = None,
           world_config: AutolandConfig | None = None):
    """(link, server or None): the real drone at `host` (or $AUTOLAND_HOST, or link.host), or a
    simulated one started here (built from `world_config`, default `config`)."""
    return open_link("sim://" if sim else f"udp://{_real_host(config, host)}", config, sim_seed=sim_seed,
                     sim_marker_id=sim_marker_id, world_config=world_config)


def _profile_drone(config: AutolandConfig, profile: str | None, seed: int | None):
    """(station config, world config or None) for --profile/--seed: trial SEED's drone of the trials
    profile (autoland/cli/sim.py, profile_world_config); the station keeps its nominal assumptions."""
    if profile is None:
        return config, None
    from autoland.cli import UserFacingError
    from autoland.trials.randomise import profile_configs

    try:
        world_config, station_config, _ = profile_configs(config, profile, seed or 0)
    except KeyError as exc:
        raise UserFacingError(str(exc.args[0])) from None
    return station_config, world_config


def _open_recorder(config: AutolandConfig, options: dict):
    """The flight recorder (autoland/record/recorder.py), or None with --no-record (or config
    record.enabled false): a timestamped file in --record-dir (default record.directory, flights/)."""
    from autoland.cli import UserFacingError
    from autoland.record.recorder import open_flight_recorder

    try:
        return open_flight_recorder(
            config,
            record_dir=options.get("record_dir"),
            enabled=False if options.get("no_record") else None,
            drone=options.get("drone"),
            mode=options.get("mode", "drone"),
            command_line=" ".join(sys.argv),
        )
    except OSError as exc:
        raise UserFacingError(str(exc)) from None


def _sim_truth_line(server) -> str | None:
    if server is None:
        return None
    touchdown = getattr(server.world, "touchdown", None)
    if touchdown is None:
        return "sim truth: no touchdown"
    import math

    return (f"sim truth: touchdown {touchdown.distance_to_marker_m * 100:.1f} cm from the marker centre, "
            f"yaw {abs(math.degrees(touchdown.yaw_error_rad)):.1f} deg ({touchdown.cause})")


# -- Foxglove: the well-known channels in the recording, and the live view (`--live`) ----------------

LIVE_DEFAULT = "127.0.0.1:8765"  # autoland.station.live.DEFAULT_LIVE_ADDRESS (not imported: the SDK loads late)


class _Foxglove:
    """The FoxgloveFeed (and LiveServer, with --live) beside the recorder; `recorder` and `status` are
    what the station is given: the recorder's interface over both, the status line with a /log copy."""

    def __init__(self, config: AutolandConfig, recorder, live: str | None, status, clock) -> None:
        from autoland.cli import UserFacingError
        from autoland.record.foxglove_feed import RecorderFanout
        from autoland.station.live import LiveError, LiveSession, StatusLog, open_feed, parse_address

        self.session = None
        if live is not None:
            try:
                host, port = parse_address(live)
                self.session = LiveSession(config, host, port, recorder=recorder)
            except LiveError as exc:
                if recorder is not None:
                    recorder.close()  # nothing flown: the file ends whole
                raise UserFacingError(str(exc)) from None
            status.message(f"live: serving {self.session.server.url} (Foxglove: Open connection, "
                           "Foxglove WebSocket; layout config/foxglove-layout.json)")
        self.feed = self.session.feed if self.session is not None else open_feed(config, recorder)
        self.recorder = RecorderFanout(recorder, self.feed) if self.feed is not None else recorder
        self.status = StatusLog(status, self.feed, clock) if self.feed is not None else status

    def close(self) -> None:
        """Before the recorder closes: what the feed still holds goes into the recording."""
        if self.session is not None:
            self.session.close()
        elif self.feed is not None:
            self.feed.close()


def _check_live(ctx, param, value: str | None) -> str | None:
    """--live HOST:PORT checked before anything connects (a bad one is a usage error, exit 2)."""
    if value is None:
        return None
    from autoland.station.live import LiveError, parse_address

    try:
        parse_address(value)
    except LiveError as exc:
        raise click.BadParameter(str(exc)) from None
    return value


# -- end of the Foxglove block ------------------------------------------------------------------------


@click.command("fly", epilog=_KEYS_EPILOG + _EPILOG)
@click.option("--sim", is_flag=True, help="Fly a simulated drone started here on loopback (real sockets, real time).")
@click.option("--host", help=f"The drone's address (default: ${HOST_ENV}, else link.host, 192.168.1.1).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--strategy", type=click.Choice(STRATEGY_NAMES),
              help="Landing strategy (default: control.strategy).")
@click.option("--marker-id", type=int, help="ArUco id of the landing marker (default: marker.id).")
@click.option("--marker-size", type=float, help="Side of the marker's black square in metres (default: marker.size_m).")
@click.option("--dry-run", is_flag=True, help="Everything but the takeoff: connect, preflight, vision and status.")
@click.option("--summary-json", type=click.Path(dir_okay=False, writable=True), help="Write the flight summary here.")
@click.option("--sim-seed", type=int, default=0, show_default=True, help="Seed of the simulated world (with --sim).")
@click.option("--record-dir", type=click.Path(file_okay=False),
              help="Record the flight to a timestamped .mcap here (default: record.directory, flights/).")
@click.option("--no-record", is_flag=True, help="Do not record the flight.")
@click.option("--yes", "-y", is_flag=True, help="Take off a real drone without asking (a terminal asks; --sim never).")
@click.option("--sim-marker-id", type=int,
              help="ArUco id of the simulated drone's marker (with --sim; default: marker.id of the config, "
                   "not --marker-id, so a wrong --marker-id is rehearsed).")
@click.option("--live", "live", is_flag=False, flag_value=LIVE_DEFAULT, default=None, metavar="[HOST:PORT]",
              callback=_check_live,
              help=f"Serve the flight to Foxglove over WebSocket while flying (default {LIVE_DEFAULT}; port 0: any).")
@click.option("--profile", help="With --sim: the drone of trial SEED of `autoland trials --profile PROFILE`.")
@click.option("--seed", type=int, help="With --sim: the world's seed (as --sim-seed), with --profile also the trial.")
def fly(sim, host, config_path, strategy, marker_id, marker_size, dry_run, summary_json, sim_seed, record_dir,
        no_record, yes, sim_marker_id, live, profile, seed) -> None:
    """Take off, find the marker, centre, align, descend and land on it."""
    from autoland.cli import UserFacingError
    from autoland.station.keys import KEYS_HELP, KeyReader
    from autoland.station.preflight import check_link_rates, run_preflight
    from autoland.station.realtime import RealtimeStation
    from autoland.station.status import StatusLine

    if sim and host:
        raise UserFacingError("--sim and --host exclude each other")
    if (profile is not None or seed is not None) and not sim:
        raise UserFacingError("--profile and --seed need --sim")
    sim_seed = sim_seed if seed is None else seed
    config, world_config = _profile_drone(_load(config_path, strategy, marker_id, marker_size), profile, seed)
    # ---- field operation: before connecting (settings, output paths, who confirms the takeoff)
    recording_on = not no_record and config.record.enabled
    _check_before_connecting(config, summary_json=summary_json,
                             record_dir=(record_dir or config.record.directory) if recording_on else None)
    ask = not (sim or dry_run or yes)
    if ask and not KeyReader.usable(sys.stdin):
        raise UserFacingError("a real drone takes off only when confirmed: run on a terminal, or pass --yes")
    if sim:  # the simulated marker: the config's own id unless --sim-marker-id (validated like marker.id)
        sim_marker_id = _load(config_path, marker_id=sim_marker_id).marker.id
    # ----
    status = StatusLine(sys.stderr, tty_period_s=config.station.status_tty_period_s,
                        plain_period_s=config.station.status_plain_period_s)
    with _drone(config, sim, host, sim_seed, sim_marker_id, world_config) as (link, server):
        report = run_preflight(link, config)
        check_link_rates(link, config, report)  # field operation: "-- fps" is not ready to fly
        for line in report.lines():
            status.message(f"preflight: {line}")
        if not report.ok:
            _finish(summary_json, None, codes.EXIT_PREFLIGHT, status)
        if ask and not _confirm_takeoff(config, _real_host(config, host), status):
            status.message("takeoff not confirmed")
            _finish(summary_json, None, codes.EXIT_PREFLIGHT, status)
        if not dry_run and report.ctrl_state == "landed":
            try:
                link.flat_trim()  # AT*FTRIM: level reference before takeoff (docs/protocol.md, section 1)
            except Exception as exc:  # noqa: BLE001
                status.message(f"warning: flat trim failed: {exc}")
        recorder = _open_recorder(config, {
            "record_dir": record_dir, "no_record": no_record, "mode": "sim" if sim else "drone",
            "drone": ({"simulated": True, "seed": sim_seed, "marker_id": sim_marker_id, "profile": profile} if sim
                      else {"host": _real_host(config, host), "known": False}),
        })
        if recorder is not None:
            status.message(f"recording to {recorder.path}")
        foxglove = _Foxglove(config, recorder, live, status, link.clock)
        station = RealtimeStation(config, link, strategy=strategy, recorder=foxglove.recorder, status=foxglove.status,
                                  dry_run=dry_run)
        station.core.identification_listeners.append(_identification_reporter(foxglove.recorder, foxglove.status))

        def on_sigint(signum, frame):
            station.request_abort()
            second = station._aborts >= 2
            status.message("Ctrl-C again: cutting the motors" if second else
                           "abort: landing where it is (Ctrl-C again cuts the motors)")

        # ---- field operation: SIGTERM (kill) and SIGHUP (a closed terminal, an SSH drop) land like
        # a first Ctrl-C; repeated, they never cut the motors (a supervisor may send them again).
        def on_terminate(signum, frame):
            if station._aborts == 0:
                station.request_abort()
            status.message(f"{signal.Signals(signum).name}: landing where it is")

        previous = {sig: signal.signal(sig, handler) for sig, handler in
                    ((signal.SIGINT, on_sigint), (signal.SIGTERM, on_terminate), (signal.SIGHUP, on_terminate))}
        recording: dict = {"path": None, "complete": False, "error": None}
        try:
            with KeyReader(station.operator_command, sys.stdin) as keys:
                station.keys_on = keys.active
                if keys.active:
                    status.message(KEYS_HELP)
                result = station.run()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            foxglove.close()
            if recorder is not None:
                recording["path"] = str(recorder.path)
                try:
                    stats = recorder.close()
                    recording["complete"] = stats.dropped == 0
                    status.message(f"recorded {recorder.path} ({stats.written} messages"
                                   + (f", {stats.dropped} DROPPED)" if stats.dropped else ")"))
                except OSError as exc:  # disk full ...: the flight itself went on
                    recording["error"] = recorder.error or str(exc)
                    status.message(f"warning: {exc}")
        result.summary["recording"] = recording
        truth = _sim_truth_line(server)
        if server is not None:
            result.summary["sim_truth"] = codes.sim_truth(server.touchdown)
    if truth:
        status.message(truth)
    if result.summary.get("identified") is not None:
        status.message(format_identification(station.core.autopilot.identification))
    for error in result.action_errors:
        status.message(f"note: {error}")
    others = result.summary.get("other_marker_ids")
    if others and not result.summary.get("on_marker"):
        status.message(f"note: marker {config.marker.id} wanted; other ids seen (frames): "
                       + ", ".join(f"{k} ({v})" for k, v in others.items()))
    _finish(summary_json, result, codes.exit_code(result.outcome), status)


def _identification_reporter(recorder, status):
    """Each refit of the drone to the recording's /identification channel; a status line when the
    set of identified values changes."""
    shown: list[tuple[bool, ...]] = []

    def report(t_s: float, identification) -> None:
        if recorder is not None:
            recorder.derived("identification", t_s, identification_message(t_s, identification))
        flags = tuple(v.identified for v in identification.values().values())
        if not shown or flags != shown[-1]:
            shown.append(flags)
            status.message(format_identification(identification))

    return report


def _finish(summary_json, result, code: int, status) -> None:
    summary = result.summary if result is not None else _refused_summary()
    if summary_json:
        try:
            Path(summary_json).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:  # checked before the flight; the folder went away since
            status.message(f"warning: --summary-json {summary_json}: cannot write: {exc.strerror or exc}")
    outcome = None if result is None else result.outcome
    what = codes.EXIT_CODE_TEXT.get(code, str(code))
    error = summary.get("final_error_m")
    reason = None if outcome is None else (summary.get("result_reason") or outcome.reason)
    status.message(
        f"result: {what}" + (f" ({outcome.result}: {reason})" if outcome is not None else "")
        + ("" if error is None else f"; final error {error * 100:.1f} cm, yaw {summary['yaw_error_deg']:.1f} deg")
        + ("" if summary.get("duration_s") is None else f", {summary['duration_s']:.1f} s")
    )
    sys.exit(code)


def _refused_summary() -> dict:
    return {"landed": False, "on_marker": False, "final_error_m": None, "yaw_error_deg": None, "duration_s": None,
            "states": [], "frames_processed": 0, "vision_hz": None, "latency_ms_p50": None, "latency_ms_p95": None}


@click.command("check")
@click.option("--sim", is_flag=True, help="Check a simulated drone started here on loopback.")
@click.option("--host", help=f"The drone's address (default: ${HOST_ENV}, else link.host).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
@click.option("--reset-emergency", is_flag=True, help="Leave the emergency state first if the drone is in it.")
def check(sim, host, config_path, reset_emergency) -> None:
    """Preflight: connect, read navdata and video, check battery and emergency; print what would
    stop a flight. Exit 0 when ready, 3 when a flight would be refused."""
    from autoland.cli import UserFacingError
    from autoland.station.preflight import check_link_rates, run_preflight

    if sim and host:
        raise UserFacingError("--sim and --host exclude each other")
    config = _load(config_path)
    _check_before_connecting(config)
    with _drone(config, sim, host, 0) as (link, _server):
        if reset_emergency:
            try:
                link.reset_emergency()
            except Exception as exc:  # noqa: BLE001
                click.echo(f"reset_emergency failed: {exc}", err=True)
        report = run_preflight(link, config)
        check_link_rates(link, config, report)
    for line in report.lines():
        click.echo(line)
    for key, value in (report.drone_config or {}).items():  # the drone's configuration, as read back
        click.echo(f"drone       {key} = {value}")
    sys.exit(codes.EXIT_LANDED if report.ok else codes.EXIT_PREFLIGHT)
