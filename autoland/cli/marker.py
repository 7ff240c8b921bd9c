"""`autoland marker -o FILE`: the landing marker (or any id) as a print-ready sheet at its exact size."""

from __future__ import annotations

from pathlib import Path

import click

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError, build_section, section_to_dict

FORMATS = (".pdf", ".svg", ".png")

# OpenCV, fpdf2 and the config's sections are imported by the command when it runs, so that the
# command line starts without them.


@click.command("marker")
@click.option("-o", "--output", "outputs", required=True, multiple=True, type=click.Path(dir_okay=False),
              help="File to write, its format from the suffix: .pdf, .svg or .png (repeatable).")
@click.option("--id", "marker_id", type=int, help="Marker id (default: the config's marker.id).")
@click.option("--dictionary", help="ArUco dictionary, e.g. DICT_ARUCO_ORIGINAL (default: the config's).")
@click.option("--size", "size_m", type=float, help="Side of the black square in metres (default: marker.size_m).")
@click.option("--paper", type=click.Choice(["a4", "letter"]), default="a4", show_default=True)
@click.option("--dpi", type=click.FloatRange(min=50, max=2400), default=300.0, show_default=True,
              help="Resolution of a PNG.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
def marker_command(outputs, marker_id, dictionary, size_m, paper, dpi, config_path) -> None:
    """Write the landing marker (config `marker:`) or any id of any dictionary as a page to print at
    100 %: the black square at its exact size, a white quiet zone, crop marks and a label."""
    from autoland.params import load_config
    from autoland.vision.marker_sheet import MarkerSheetError, layout_marker_sheet, sheet_pdf, sheet_png, sheet_svg
    from autoland.vision.params import MarkerParams

    for output in outputs:
        if Path(output).suffix.lower() not in FORMATS:
            raise UserFacingError(f"{output}: the suffix must be one of {', '.join(FORMATS)}")
    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    data = section_to_dict(config.marker)
    flags = {}
    for key, value, flag in (("id", marker_id, "--id"), ("dictionary", dictionary, "--dictionary"),
                             ("size_m", size_m, "--size")):
        if value is not None:
            data[key], flags[key] = value, flag
    try:
        marker = build_section(MarkerParams, data, "marker")
    except ConfigError as exc:
        message = str(exc)
        for key, flag in flags.items():
            message = message.replace(f"marker.{key}", flag)
        raise UserFacingError(message) from None
    try:
        sheet = layout_marker_sheet(marker.dictionary, marker.id, marker.size_m, paper)
    except MarkerSheetError as exc:
        raise UserFacingError(str(exc)) from None
    writers = {".pdf": lambda: sheet_pdf(sheet), ".svg": lambda: sheet_svg(sheet).encode("utf-8"),
               ".png": lambda: sheet_png(sheet, dpi)}
    for output in outputs:
        try:
            Path(output).write_bytes(writers[Path(output).suffix.lower()]())
        except OSError as exc:
            raise UserFacingError(f"{output}: cannot write: {exc.strerror or exc}") from None
        click.echo(f"wrote {output}: {marker.dictionary} id {marker.id}, {marker.size_m * 1000:.1f} mm on {paper}, "
                   f"quiet zone {sheet.quiet_mm:.1f} mm")
