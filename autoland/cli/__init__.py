"""The `autoland` command line. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import click

from autoland import __version__
from autoland.cli import (
    bench,
    calibrate,
    config_cmd,
    decode,
    detect,
    field,
    fly,
    frames,
    marker,
    record_cmds,
    sim,
    sim_fit,
    trials,
    tune,
)
from autoland.cli.output import UserFacingError, write_output

__all__ = ["UserFacingError", "main", "run", "write_output"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="autoland")
def main() -> None:
    """Land a Parrot AR.Drone 2.0 on an ArUco marker, or a simulated one."""


main.add_command(config_cmd.config_group)
main.add_command(decode.decode_group)
for _command in record_cmds.COMMANDS:
    main.add_command(_command)
main.add_command(sim.sim_command)
sim.sim_command.add_command(sim_fit.sim_fit_command)  # autoland sim fit
main.add_command(detect.detect_command)
main.add_command(bench.bench_group)
main.add_command(trials.trials_command)
main.add_command(tune.tune_command)
main.add_command(fly.fly)
main.add_command(fly.check)
main.add_command(calibrate.calibrate_command)
main.add_command(marker.marker_command)
main.add_command(frames.frames_command)
main.add_command(field.field_group)


def run() -> None:  # python -m autoland
    main(prog_name="autoland")


if __name__ == "__main__":
    run()
