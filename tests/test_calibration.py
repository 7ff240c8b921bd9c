"""Camera calibration from board views (autoland/vision/calibration.py), the board renderer
(autoland/sim/render_board.py) and `autoland calibrate`."""

from __future__ import annotations

import dataclasses
import re

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from autoland.ardrone.h264 import H264Encoder
from autoland.ardrone.pave import FRAME_TYPE_IDR, FRAME_TYPE_P, encode_pave
from autoland.cli import main
from autoland.cli.calibrate import ros_path_for
from autoland.config import ConfigError
from autoland.params import load_config
from autoland.record.recorder import FlightRecorder
from autoland.sim.render_board import BOARD_POSES, BoardRenderer, board_pose_c, filling_distance_m
from autoland.sim.world import SimWorld
from autoland.vision.calibration import (
    BoardDetector,
    BoardSpec,
    BoardView,
    CalibrationRefused,
    calibrate_camera,
    parse_squares,
    select_views,
)
from autoland.vision.camera import CameraModel, load_calibration

CONFIG = load_config()
CHARUCO = BoardSpec("charuco", (7, 5), 0.04, 0.03, "DICT_4X4_50")
CHESSBOARD = BoardSpec("chessboard", (7, 5), 0.04)


def _camera(**changes) -> CameraModel:
    """A known camera, unlike the config's (so the round trip cannot pass by echoing a default)."""
    base = CameraModel.from_params(CONFIG.camera)
    k = np.array([[612.0, 0.0, 331.5], [0.0, 615.5, 172.25], [0.0, 0.0, 1.0]])
    return dataclasses.replace(base, camera_matrix=k, distortion=np.array([-0.06, 0.02, 0.001, -0.0005, 0.0]),
                               **changes)


def _renders(camera: CameraModel, spec: BoardSpec, seed: int = 0, poses=BOARD_POSES) -> list[np.ndarray]:
    renderer = BoardRenderer(camera, spec, noise_std=2.0)
    rng = np.random.default_rng(seed)
    distance = filling_distance_m(camera, spec)
    return [renderer.render_pose(*board_pose_c(spec, scale * distance, *rest), rng) for scale, *rest in poses]


@pytest.mark.parametrize("spec", [CHARUCO, CHESSBOARD], ids=["charuco", "chessboard"])
def test_renders_of_a_board_give_back_the_camera(spec):
    camera = _camera()
    detector = BoardDetector(spec)
    views = [v for i, image in enumerate(_renders(camera, spec)) if (v := detector.detect(image, f"pose {i}"))]
    assert len(views) >= 10
    result = calibrate_camera(views, (camera.width_px, camera.height_px))
    k = result.camera_matrix
    truth = camera.camera_matrix
    assert k[0, 0] == pytest.approx(truth[0, 0], rel=0.01)
    assert k[1, 1] == pytest.approx(truth[1, 1], rel=0.01)
    assert abs(k[0, 2] - truth[0, 2]) < 2.0 and abs(k[1, 2] - truth[1, 2]) < 2.0
    assert result.distortion[0] == pytest.approx(-0.06, abs=0.03)
    assert result.rms_px < 0.3
    assert len(result.per_view_rms_px) == len(views) and max(result.per_view_rms_px) < 0.5


def test_the_renderer_puts_corners_where_the_camera_projects_them():
    camera = _camera()
    r_ck, t_c = board_pose_c(CHARUCO, 0.5, 20.0, -15.0, 10.0)
    image = BoardRenderer(camera, CHARUCO).render_pose(r_ck, t_c)
    view = BoardDetector(CHARUCO).detect(image)
    assert view is not None and len(view.corner_ids) == 24
    expected, _ = cv2.projectPoints(view.object_points_k.astype(np.float64), cv2.Rodrigues(r_ck)[0], t_c,
                                    camera.camera_matrix, camera.distortion)
    assert np.abs(expected.reshape(-1, 2) - view.image_points_px).max() < 0.3


def test_too_few_views_are_refused():
    camera = _camera()
    detector = BoardDetector(CHARUCO)
    views = [detector.detect(image) for image in _renders(camera, CHARUCO, poses=BOARD_POSES[:4])]
    with pytest.raises(CalibrationRefused, match="too few views: 4 distinct views of the board, need at least 5"):
        calibrate_camera(views, (camera.width_px, camera.height_px))


def test_parallel_views_are_refused_as_degenerate():
    camera = _camera()
    # The board facing the camera each time, only moved and turned about the optical axis.
    poses = [(1.1 + 0.1 * i, 0.0, 0.0, 20.0 * i, 0.02 * i, -0.02 * i) for i in range(6)]
    detector = BoardDetector(CHARUCO)
    views = [detector.detect(image) for image in _renders(camera, CHARUCO, poses=poses)]
    assert all(v is not None for v in views)
    with pytest.raises(CalibrationRefused, match="degenerate views") as info:
        calibrate_camera(views, (camera.width_px, camera.height_px))
    assert "\n" not in str(info.value)


def test_a_view_with_its_corners_on_a_line_is_refused():
    camera = _camera()
    detector = BoardDetector(CHARUCO)
    views = [detector.detect(image) for image in _renders(camera, CHARUCO, poses=BOARD_POSES[:6])]
    row = np.flatnonzero(views[2].corner_ids < 6)  # the first row of inner corners only
    views[2] = BoardView(views[2].image_points_px[row], views[2].object_points_k[row], views[2].corner_ids[row], "v2")
    with pytest.raises(CalibrationRefused, match="v2: the board corners found lie on one line"):
        calibrate_camera(views, (camera.width_px, camera.height_px))


def test_select_views_drops_repeats():
    points = np.array([[10.0, 10.0], [50.0, 10.0], [10.0, 50.0], [50.0, 50.0]], np.float32)
    ids = np.arange(4)
    same = [BoardView(points + 1.0 * i, np.zeros((4, 3), np.float32), ids, str(i)) for i in range(5)]
    moved = BoardView(points + 40.0, np.zeros((4, 3), np.float32), ids, "moved")
    kept = select_views([*same, moved], max_views=10, min_shift_px=15.0)
    assert [v.source for v in kept] == ["0", "moved"]
    assert len(select_views([*same, moved], max_views=1, min_shift_px=0.0)) == 1


@given(st.integers(3, 9999), st.integers(3, 9999), st.sampled_from(["x", "X", "×"]), st.sampled_from(["", " "]))
def test_parse_squares_reads_what_it_should(cols, rows, sep, space):
    assert parse_squares(f"{space}{cols}{space}{sep}{space}{rows}{space}") == (cols, rows)


@given(st.text(max_size=12))
def test_parse_squares_refuses_anything_else_with_one_line(text):
    try:
        cols, rows = parse_squares(text)
    except ValueError as exc:
        assert "\n" not in str(exc)
    else:
        assert cols >= 3 and rows >= 3 and str(cols) in text and str(rows) in text


def test_board_spec_refuses_what_cannot_be_printed():
    assert BoardSpec("charuco", (5, 5), 0.04, 0.05).validate().startswith("marker_size_m: must be positive")
    assert "has 50 markers" in BoardSpec("charuco", (12, 12), 0.04, 0.03, "DICT_4X4_50").validate()
    assert "unknown ArUco dictionary" in BoardSpec("charuco", (5, 5), 0.04, 0.03, "NOPE").validate()
    assert CHESSBOARD.validate() is None and CHARUCO.validate() is None


# -- the command --------------------------------------------------------------------------------


def _write_renders(tmp_path, spec, count, camera=None):
    camera = camera or CameraModel.from_params(CONFIG.camera)
    paths = []
    for i, image in enumerate(_renders(camera, spec, seed=3, poses=BOARD_POSES[:count])):
        path = tmp_path / f"view_{i:02d}.png"
        cv2.imwrite(str(path), image)
        paths.append(str(path))
    return paths


def test_calibrate_images_writes_files_detect_and_the_config_read(tmp_path):
    camera = _camera()
    paths = _write_renders(tmp_path, CHARUCO, 8, camera)
    output = tmp_path / "bottom.yaml"
    result = CliRunner().invoke(main, ["calibrate", *paths, "-o", str(output), "--squares", "7x5",
                                       "--square-size", "0.04", "--marker-size", "0.03", "--dictionary", "DICT_4X4_50"])
    assert result.exit_code == 0, result.output
    assert "board found in 8 of 8 frames; 8 distinct views kept" in result.output
    assert result.output.count("  view ") == 8
    assert "RMS reprojection error" in result.output
    for path in (output, ros_path_for(str(output))):
        calibration = load_calibration(path)
        assert (calibration.width_px, calibration.height_px) == (640, 360)
        assert calibration.camera_matrix[0, 0] == pytest.approx(612.0, rel=0.01)
        assert calibration.camera_matrix[1, 2] == pytest.approx(172.25, abs=2.0)
    # camera.calibration_file takes it too.
    user_config = tmp_path / "cfg.yaml"
    user_config.write_text(f"camera:\n  calibration_file: {output}\n")
    config = load_config(user_config)
    assert CameraModel.from_params(config.camera).camera_matrix[0, 0] == pytest.approx(612.0, rel=0.01)


def test_calibrate_chessboard_images(tmp_path):
    paths = _write_renders(tmp_path, CHESSBOARD, 6)
    output = tmp_path / "c.yaml"
    result = CliRunner().invoke(main, ["calibrate", *paths, "-o", str(output), "--board", "chessboard",
                                       "--ros", str(tmp_path / "ros.yaml")])
    assert result.exit_code == 0, result.output
    assert load_calibration(tmp_path / "ros.yaml").camera_matrix[0, 0] == pytest.approx(700.49, rel=0.01)


def test_calibrate_refuses_too_few_views_in_one_line(tmp_path):
    paths = _write_renders(tmp_path, CHARUCO, 3)
    result = CliRunner().invoke(main, ["calibrate", *paths, "-o", str(tmp_path / "x.yaml")])
    assert result.exit_code == 1
    assert result.output.splitlines()[-1] == (
        "autoland: error: too few views: 3 distinct views of the board, need at least 5")
    assert not (tmp_path / "x.yaml").exists()


def test_calibrate_refuses_a_bad_squares_option_and_two_sources(tmp_path):
    result = CliRunner().invoke(main, ["calibrate", "a.png", "-o", "x.yaml", "--squares", "7by5"])
    assert result.exit_code == 2 and "expected COLUMNSxROWS" in result.output
    result = CliRunner().invoke(main, ["calibrate", "a.png", "--sim", "-o", "x.yaml"])
    assert result.exit_code == 1 and "exactly one source" in result.output
    result = CliRunner().invoke(main, ["calibrate", "a.png", "-o", "x.yaml", "--marker-size", "0.05"])
    assert result.output.startswith("autoland: error: --marker-size: must be positive and smaller than the square")


def test_calibrate_from_a_recording_without_a_board_refuses(tmp_path):
    result = CliRunner().invoke(main, ["calibrate", "--recording", "tests/data/clean.mcap", "--every", "20",
                                       "-o", str(tmp_path / "x.yaml")])
    assert result.exit_code == 1
    assert re.search(r"board found in 0 of [1-9]\d* frames", result.output), result.output
    assert result.output.splitlines()[-1].startswith("autoland: error: too few views: 0 distinct views")


def test_calibrate_the_live_bottom_camera_of_the_simulated_drone(tmp_path):
    config = tmp_path / "fast.yaml"
    config.write_text("sim:\n  board:\n    hold_frames: 3\n")  # 12 poses in 1.2 s
    output = tmp_path / "live.yaml"
    result = CliRunner().invoke(main, ["calibrate", "--sim", "--duration", "3", "-o", str(output),
                                       "--config", str(config)])
    assert result.exit_code == 0, result.output
    calibration = load_calibration(output)
    assert calibration.camera_matrix[0, 0] == pytest.approx(CONFIG.camera.fx_px, rel=0.01)
    assert calibration.camera_matrix[0, 2] == pytest.approx(CONFIG.camera.cx_px, abs=3.0)


def test_calibrate_from_a_recorded_video_of_the_board(tmp_path):
    camera = CameraModel.from_params(CONFIG.camera)
    encoder = H264Encoder(camera.width_px, camera.height_px, gop=1)  # every frame an IDR: small and exact
    path = tmp_path / "board.mcap"
    with FlightRecorder(path, {}) as recorder:
        for number, image in enumerate(_renders(camera, CHARUCO, seed=5, poses=BOARD_POSES[:7])):
            for _repeat in range(2):  # a held pose gives the same view twice: kept once
                for payload, is_idr in encoder.encode(image):
                    data = encode_pave(payload=payload, frame_number=number, display_width=camera.width_px,
                                       display_height=camera.height_px,
                                       frame_type=FRAME_TYPE_IDR if is_idr else FRAME_TYPE_P)
                    recorder.raw("video_in", 0.1 * number, data)
    result = CliRunner().invoke(main, ["calibrate", "--recording", str(path), "-o", str(tmp_path / "rec.yaml")])
    assert result.exit_code == 0, result.output
    assert "board found in 14 of 14 frames; 7 distinct views kept" in result.output
    k = load_calibration(tmp_path / "rec.yaml").camera_matrix
    assert k[0, 0] == pytest.approx(CONFIG.camera.fx_px, rel=0.01)
    assert abs(k[1, 2] - CONFIG.camera.cy_px) < 2.0


def test_the_simulated_drone_shows_the_board_of_its_config(tmp_path):
    user = tmp_path / "board.yaml"
    user.write_text("sim:\n  board:\n    kind: chessboard\n    squares: [6, 4]\n    hold_frames: 2\n")
    world = SimWorld(load_config(user), seed=0)
    frames = [world.render_bottom() for _ in range(4)]
    detector = BoardDetector(BoardSpec("chessboard", (6, 4), 0.04))
    views = [detector.detect(frame) for frame in frames]
    assert all(v is not None and len(v.corner_ids) == 15 for v in views)
    assert np.abs(views[0].image_points_px - views[1].image_points_px).max() < 1.0  # held for two frames
    assert np.abs(views[0].image_points_px - views[2].image_points_px).max() > 20.0  # then the next pose
    # Off by default: the floor and the landing marker.
    assert BoardDetector(CHARUCO).detect(SimWorld(CONFIG, seed=0).render_bottom()) is None


def test_a_bad_sim_board_is_refused_at_load(tmp_path):
    user = tmp_path / "bad.yaml"
    user.write_text("sim:\n  board:\n    kind: charuco\n    marker_size_m: 0.05\n")
    with pytest.raises(ConfigError, match="sim.board") as info:
        load_config(user)
    assert "sim.board.marker_size_m: must be positive and smaller than the square" in str(info.value)
    assert "\n" not in str(info.value)


def test_calibrate_refuses_images_of_two_sizes(tmp_path):
    paths = _write_renders(tmp_path, CHARUCO, 2)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(paths[1]), (320, 180)))
    result = CliRunner().invoke(main, ["calibrate", paths[0], str(small), "-o", str(tmp_path / "x.yaml")])
    assert result.exit_code == 1
    assert result.output == (f"autoland: error: {small}: 320x180, the first image was 640x360: "
                             "calibrate one camera at one resolution\n")
