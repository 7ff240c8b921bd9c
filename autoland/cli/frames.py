"""`autoland frames FLIGHT.mcap -o DIR`: the recorded bottom-camera frames as PNGs, with what vision saw."""

from __future__ import annotations

from pathlib import Path

import click

from autoland.cli.output import UserFacingError
from autoland.config import ConfigError

# OpenCV, PyAV and the vision pipeline are imported by the command when it runs, so that the
# command line starts without them.


@click.command("frames")
@click.argument("flight", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Directory for frame_NNNNN.png (made if missing).")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True, help="Every Nth decoded frame.")
@click.option("--no-overlay", is_flag=True, help="The decoded frames as they are, gray.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False),
              help="YAML merged onto the flight's recorded config (another marker or camera).")
def frames_command(flight: str, output: str, every: int, no_overlay: bool, config_path: str | None) -> None:
    """Write FLIGHT.mcap's decoded bottom-camera frames to DIR as PNGs, the detection overlaid
    (marker outlines and ids, the landing marker's corners, the axes of its frame, the camera's position)."""
    import cv2

    from autoland.cli.record_cmds import _open
    from autoland.params import load_config
    from autoland.record.video_frames import recorded_frames
    from autoland.vision.detector import MarkerDetector
    from autoland.vision.overlay import draw_vision_overlay
    from autoland.vision.pipeline import VisionPipeline

    recording = _open(flight)
    if not recording.topic("video_in"):
        raise UserFacingError(f"{flight}: no recorded video (channel video_in is empty)")
    try:
        config = load_config(config_path, base=recording.config(), base_name=f"{recording.path} (recorded config)")
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    directory = Path(output)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserFacingError(f"{output}: cannot make the directory: {exc.strerror or exc}") from None
    pipeline = VisionPipeline(config)
    outlines = MarkerDetector(config.marker, config.vision)  # every id, for the overlay
    written = seen = 0
    for frame in recorded_frames(recording, config.link.video_max_payload_bytes):
        if frame.index % every:
            continue
        if no_overlay:
            image = frame.gray
        else:
            fix = pipeline.process(frame.gray, frame.t_recv_s)
            seen += fix is not None
            height, width = frame.gray.shape[:2]
            caption = f"frame {frame.index}  t {frame.t_recv_s - recording.messages[0].t_s:.2f} s"
            image = draw_vision_overlay(frame.gray, pipeline.camera.scaled_to(width, height), config.marker.size_m,
                                        config.marker.id, outlines.detect_all(frame.gray), fix, caption)
        path = directory / f"frame_{frame.index:05d}.png"
        if not cv2.imwrite(str(path), image):
            raise UserFacingError(f"{path}: cannot write")
        written += 1
    if written == 0:
        raise UserFacingError(f"{flight}: the recorded video decodes to no frame")
    marker = "" if no_overlay else f", the landing marker posed in {seen}"
    click.echo(f"wrote {written} frames to {directory}{marker}")
