"""The `autoland` command line. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import sys

import click

from autoland import __version__


class UserFacingError(click.ClickException):
    """A one-line error for the user (bad file, bad config); never a traceback."""

    def show(self, file=None) -> None:
        click.echo(f"autoland: error: {self.format_message()}", err=True)


def write_output(path: str | None, text: str) -> None:
    """Write a report the user asked for (`--json`, `--markdown`); nothing when `path` is None."""
    from pathlib import Path

    if path is None:
        return
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserFacingError(f"{path}: cannot write: {exc.strerror or exc}") from None


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autoland")
def main() -> None:
    """Land a Parrot AR.Drone 2.0 on an ArUco marker, or a simulated one."""


def _register() -> None:
    # Explicit list: a missing module is a bug, not something to hide.
    from autoland.cli import config_cmd

    main.add_command(config_cmd.config_group)
    from autoland.cli import decode

    main.add_command(decode.decode_group)
    from autoland.cli import record_cmds

    for command in record_cmds.COMMANDS:
        main.add_command(command)
    from autoland.cli import sim

    main.add_command(sim.sim_command)
    from autoland.cli import bench, detect

    main.add_command(detect.detect_command)
    main.add_command(bench.bench_group)
    from autoland.cli import trials

    main.add_command(trials.trials_command)
    from autoland.cli import fly

    main.add_command(fly.fly)
    main.add_command(fly.check)


_register()


def run() -> None:  # python -m autoland
    main(prog_name="autoland")


if __name__ == "__main__":
    sys.exit(run())
