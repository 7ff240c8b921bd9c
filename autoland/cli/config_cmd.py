"""`autoland config show`: print the effective config."""

from __future__ import annotations

import click
import yaml

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError, section_to_dict

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.


@click.group("config")
def config_group() -> None:
    """Inspect the configuration."""


@config_group.command("show")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
def show(config_path: str | None) -> None:
    """Print the effective config (defaults merged with --config) as YAML."""
    from autoland.params import load_config

    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    click.echo(yaml.safe_dump(section_to_dict(config), sort_keys=False), nl=False)
