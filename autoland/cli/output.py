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


def read_gray_image(path: str):
    """An image file as a gray uint8 array (`autoland detect`, `autoland calibrate`); one line if it
    cannot be read or decoded. OpenCV and numpy load here, when a command reads an image."""
    import cv2
    import numpy as np

    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise UserFacingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None:
        raise UserFacingError(f"{path}: not a readable image")
    return image
