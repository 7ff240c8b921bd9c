"""`autoland calibrate`: the bottom camera's intrinsics from views of a ChArUco board or a chessboard."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import click

from autoland.cli.output import UserFacingError, read_gray_image
from autoland.config import ConfigError

# OpenCV, PyAV, the link and the simulator are imported by the command when it runs, so that the
# command line starts without them.

DEFAULT_SQUARES = (7, 5)  # the same board as config/default.yaml's sim.board
LIVE_FRAME_TIMEOUT_S = 2.0
BOARD_FLAGS = {"squares": "--squares", "square_size_m": "--square-size", "marker_size_m": "--marker-size",
               "dictionary": "--dictionary"}


class SquaresType(click.ParamType):
    name = "WxH"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        from autoland.vision.calibration import parse_squares

        try:
            return parse_squares(value)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


def ros_path_for(output: str) -> Path:
    """camera.yaml -> camera_camera_info.yaml, beside it."""
    path = Path(output)
    return path.with_name(f"{path.stem}_camera_info{path.suffix or '.yaml'}")



class _Views:
    """Frames in, board views kept (the first frame fixes the image size)."""

    def __init__(self, detector):
        self.detector = detector
        self.views: list = []
        self.frames = 0
        self.size: tuple[int, int] | None = None

    def add(self, gray, source: str) -> None:
        height, width = gray.shape[:2]
        if self.size is None:
            self.size = (width, height)
        elif self.size != (width, height):
            raise UserFacingError(
                f"{source}: {width}x{height}, the first image was {self.size[0]}x{self.size[1]}: "
                "calibrate one camera at one resolution"
            )
        self.frames += 1
        view = self.detector.detect(gray, source)
        if view is not None:
            self.views.append(view)


def _live_frames(views: _Views, sim: bool, host: str | None, config, duration_s: float, every: int) -> None:
    from autoland.ardrone.drone_link import LinkError
    from autoland.cli.fly import open_link

    uri = "sim://" if sim else f"udp://{host or config.link.host}"
    with open_link(uri, config) as (link, _server):
        try:
            link.select_camera("bottom")
        except (LinkError, OSError) as exc:
            raise UserFacingError(f"cannot select the bottom camera: {exc}") from None
        end = time.monotonic() + duration_s
        last = None
        index = 0
        while time.monotonic() < end:
            try:
                frame = link.wait_frame(LIVE_FRAME_TIMEOUT_S, after_t_recv_s=last)
            except LinkError as exc:
                raise UserFacingError(f"no video from the bottom camera: {exc}") from None
            last = frame.t_recv_s
            if index % every == 0:
                views.add(frame.gray, f"live frame {index}")
            index += 1


@click.command("calibrate")
@click.argument("images", nargs=-1, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False),
              help="OpenCV FileStorage YAML to write (camera.calibration_file, --camera).")
@click.option("--ros", "ros_output", type=click.Path(dir_okay=False),
              help="ROS camera_info YAML to write [OUTPUT's stem + _camera_info.yaml].")
@click.option("--board", "kind", type=click.Choice(["charuco", "chessboard"]), default="charuco", show_default=True)
@click.option("--squares", type=SquaresType(), default="7x5", show_default=True,
              help="Columns x rows of squares (a chessboard has one corner fewer each way inside).")
@click.option("--square-size", "square_size_m", type=float, default=0.04, show_default=True,
              help="Side of a square in metres.")
@click.option("--marker-size", "marker_size_m", type=float, default=0.03, show_default=True,
              help="ChArUco: side of a marker in metres.")
@click.option("--dictionary", default="DICT_4X4_50", show_default=True, help="ChArUco: the markers' dictionary.")
@click.option("--recording", type=click.Path(dir_okay=False), help="Take the frames of a recorded flight's video.")
@click.option("--sim", is_flag=True, help="Take live frames of a simulated drone started here, the board in view.")
@click.option("--host", help="Take live frames of the drone at this address (use 192.168.1.1 for the usual one).")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.1), default=8.0, show_default=True,
              help="Live: seconds of frames.")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Video and live: every Nth frame.")
@click.option("--max-views", type=click.IntRange(min=1), default=40, show_default=True,
              help="Views kept (the first ones that differ by --min-shift).")
@click.option("--min-shift", "min_shift_px", type=click.FloatRange(min=0), default=15.0, show_default=True,
              help="A view is kept when its corners move by this many pixels (mean) from every kept view.")
@click.option("--fit-k3", is_flag=True, help="Fit the sixth-order radial term too (wide lenses; views to the corners).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), help="User YAML merged onto the defaults.")
def calibrate_command(images, output, ros_output, kind, squares, square_size_m, marker_size_m, dictionary, recording,
                      sim, host, duration_s, every, max_views, min_shift_px, fit_k3, config_path) -> None:
    """Calibrate a camera from IMAGE... of a printed board, a recorded flight's video (--recording) or
    the live bottom camera (--sim, --host). Prints the RMS reprojection error and each view's; writes
    OUTPUT (OpenCV FileStorage) and a ROS camera_info file."""
    from autoland.params import load_config
    from autoland.record.reader import RecordingError, read_recording
    from autoland.record.video_frames import recorded_frames
    from autoland.vision.calibration import (
        BoardDetector,
        BoardSpec,
        CalibrationRefused,
        calibrate_camera,
        ros_camera_info_yaml,
        select_views,
        write_opencv_calibration,
    )

    sources = sum([bool(images), recording is not None, sim, host is not None])
    if sources != 1:
        raise UserFacingError("give exactly one source: IMAGE..., --recording FLIGHT.mcap, --sim or --host H")
    spec = BoardSpec(kind, squares, square_size_m, marker_size_m, dictionary)
    problem = spec.validate()
    if problem is not None:
        field, detail = problem.split(": ", 1)
        raise UserFacingError(f"{BOARD_FLAGS.get(field, field)}: {detail}")
    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise UserFacingError(str(exc)) from None
    views = _Views(BoardDetector(spec))
    if images:
        for path in images:
            views.add(read_gray_image(path), path)
    elif recording is not None:
        try:
            flight = read_recording(recording)
        except RecordingError as exc:
            raise UserFacingError(str(exc)) from None
        for frame in recorded_frames(flight, config.link.video_max_payload_bytes):
            if frame.index % every == 0:
                views.add(frame.gray, f"frame {frame.index}")
    else:
        if sim:  # the simulated drone shows the very board asked for
            board = dataclasses.replace(config.sim.board, kind=kind, squares=squares, square_size_m=square_size_m,
                                        marker_size_m=marker_size_m, dictionary=dictionary)
            config = dataclasses.replace(config, sim=dataclasses.replace(config.sim, board=board))
        _live_frames(views, sim, host, config, duration_s, every)
    if views.size is None:
        raise UserFacingError("no frames to calibrate from")
    kept = select_views(views.views, max_views, min_shift_px)
    click.echo(f"board found in {len(views.views)} of {views.frames} frames; {len(kept)} distinct views kept")
    try:
        result = calibrate_camera(kept, views.size, fix_k3=not fit_k3)
    except CalibrationRefused as exc:
        raise UserFacingError(str(exc)) from None
    for number, (view, error) in enumerate(zip(kept, result.per_view_rms_px, strict=True)):
        click.echo(f"  view {number:2d}: {error:.3f} px over {len(view.image_points_px)} corners  {view.source}")
    k, d = result.camera_matrix, result.distortion
    click.echo(f"RMS reprojection error {result.rms_px:.3f} px over {len(kept)} views "
               f"(board turned through {result.tilt_spread_deg():.0f} deg)")
    click.echo(f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} px at "
               f"{result.width_px}x{result.height_px}; distortion {' '.join(f'{v:+.5f}' for v in d)}")
    ros = Path(ros_output) if ros_output is not None else ros_path_for(output)
    try:
        write_opencv_calibration(output, result, spec)
        ros.write_text(ros_camera_info_yaml(result), encoding="utf-8")
    except OSError as exc:
        raise UserFacingError(f"cannot write the calibration: {exc.strerror or exc}") from None
    click.echo(f"wrote {output} (OpenCV) and {ros} (ROS camera_info)")
