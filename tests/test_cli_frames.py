"""`autoland frames FLIGHT.mcap -o DIR [--every N] [--no-overlay]` on a real recording."""

from __future__ import annotations

import cv2
import numpy as np
from click.testing import CliRunner

from autoland.cli import main
from autoland.params import load_config
from autoland.record.reader import read_recording
from autoland.record.video_frames import recorded_frames
from autoland.vision.detector import MarkerDetector

FLIGHT = "tests/data/clean.mcap"
CONFIG = load_config()


def _run(*args):
    return CliRunner().invoke(main, ["frames", *map(str, args)])


def test_every_nth_frame_as_png_and_the_overlay_drawn(tmp_path):
    total = sum(1 for _ in recorded_frames(read_recording(FLIGHT), CONFIG.link.video_max_payload_bytes))
    raw, drawn = tmp_path / "raw", tmp_path / "drawn"
    result = _run(FLIGHT, "-o", raw, "--every", 60, "--no-overlay")
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in raw.iterdir())
    assert names == [f"frame_{i:05d}.png" for i in range(0, total, 60)]
    result = _run(FLIGHT, "-o", drawn, "--every", 60)
    assert result.exit_code == 0, result.output
    assert f"wrote {len(names)} frames to {drawn}, the landing marker posed in " in result.output
    posed = int(result.output.rsplit(" ", 1)[1])
    detector = MarkerDetector(CONFIG.marker, CONFIG.vision)
    with_marker = 0
    for name in names:
        gray = cv2.imread(str(raw / name), cv2.IMREAD_UNCHANGED)
        image = cv2.imread(str(drawn / name), cv2.IMREAD_COLOR)
        assert gray.shape == (360, 640) and image.shape == (360, 640, 3)
        found = detector.detect(gray)
        if found:
            with_marker += 1
            # The landing marker's outline is drawn in colour over its corners.
            corners = np.round(found[0].corners_px).astype(int)
            colour = image[corners[:, 1].clip(0, 359), corners[:, 0].clip(0, 639)].astype(int)
            assert np.any(np.abs(colour[:, 2] - colour[:, 0]) > 60), name
        # The caption at the top left is drawn on every frame.
        assert np.any(np.abs(image[4:20, 6:120].astype(int) - gray[4:20, 6:120, None]) > 40), name
    assert with_marker >= 2 and posed == with_marker


def test_a_file_that_is_no_recording_is_refused_in_one_line(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"not an mcap file at all")
    result = _run(empty, "-o", tmp_path / "out")
    assert result.exit_code == 1
    assert len(result.output.splitlines()) == 1 and result.output.startswith("autoland: error: ")
