"""What every sub-command shares: the one-line user error and writing the reports asked for."""

from __future__ import annotations

from pathlib import Path

import click


class UserFacingError(click.ClickException):
    """A one-line error for the user (bad file, bad config); never a traceback."""

    def show(self, file=None) -> None:
        click.echo(f"autoland: error: {self.format_message()}", err=True)


def write_output(path: str | None, text: str) -> None:
    """Write a report the user asked for (`--json`, `--markdown`); nothing when `path` is None."""
    if path is None:
        return
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserFacingError(f"{path}: cannot write: {exc.strerror or exc}") from None
