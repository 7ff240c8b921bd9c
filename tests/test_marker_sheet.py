"""The printable marker (autoland/vision/marker_sheet.py) and `autoland marker`."""

from __future__ import annotations

import dataclasses
import io
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pypdfium2 as pdfium
import pytest
from click.testing import CliRunner
from PIL import Image

from autoland.cli import main
from autoland.params import load_config
from autoland.vision.detector import MarkerDetector
from autoland.vision.marker_sheet import (
    MarkerSheetError,
    layout_marker_sheet,
    sheet_image,
    sheet_pdf,
    sheet_svg,
)

CONFIG = load_config()
DPI = 300.0


def _rasterise_pdf(data: bytes, dpi: float = DPI) -> np.ndarray:
    page = pdfium.PdfDocument(data)[0]
    image = page.render(scale=dpi / 72.0, grayscale=True).to_numpy()
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def _detected_side_mm(gray: np.ndarray, dictionary: str, marker_id: int, dpi: float = DPI) -> float:
    marker = dataclasses.replace(CONFIG.marker, dictionary=dictionary, id=marker_id)
    (detection,) = MarkerDetector(marker, CONFIG.vision).detect(gray)
    corners = detection.corners_px
    sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
    return float(sides.mean()) / dpi * 25.4


@pytest.mark.parametrize(("dictionary", "marker_id", "size_m", "paper"), [
    ("DICT_ARUCO_ORIGINAL", 586, 0.13, "a4"),
    ("DICT_4X4_50", 7, 0.1, "letter"),
    ("DICT_6X6_250", 200, 0.0537, "a4"),
])
def test_the_pdf_prints_the_marker_at_its_size(dictionary, marker_id, size_m, paper):
    sheet = layout_marker_sheet(dictionary, marker_id, size_m, paper)
    gray = _rasterise_pdf(sheet_pdf(sheet))
    width_mm, height_mm = sheet.paper_mm
    # pdfium rounds the page up to whole pixels.
    assert abs(gray.shape[0] - height_mm / 25.4 * DPI) <= 1 and abs(gray.shape[1] - width_mm / 25.4 * DPI) <= 1
    assert _detected_side_mm(gray, dictionary, marker_id) == pytest.approx(size_m * 1000, rel=0.005)
    # The quiet zone is white paper: at least one cell wide all round.
    x, y, side = sheet.cut_square_mm
    scale = DPI / 25.4
    top, bottom = round(y * scale) + 2, round((y + side) * scale) - 2
    cut = gray[top:bottom, round(x * scale) + 2 : round((x + side) * scale) - 2]
    ring = round((sheet.quiet_mm - 0.5) * scale)
    assert sheet.quiet_mm >= sheet.cell_mm
    for band in (cut[:ring], cut[-ring:], cut[:, :ring], cut[:, -ring:]):
        assert band.min() > 200


def test_the_pdf_carries_the_label():
    sheet = layout_marker_sheet("DICT_ARUCO_ORIGINAL", 586, 0.13, "a4")
    text = pdfium.PdfDocument(sheet_pdf(sheet))[0].get_textpage().get_text_range()
    assert "DICT_ARUCO_ORIGINAL" in text and "id 586" in text and "130.0 mm" in text


def test_the_svg_is_sized_in_millimetres_and_detects():
    sheet = layout_marker_sheet("DICT_4X4_50", 3, 0.12, "letter")
    root = ET.fromstring(sheet_svg(sheet))
    assert root.get("width") == "215.9mm" and root.get("height") == "279.4mm"
    assert root.get("viewBox") == "0 0 215.9 279.4"
    ns = "{http://www.w3.org/2000/svg}"
    black = [r for r in root.iter(f"{ns}rect") if r.get("fill") is None]
    xs = [float(r.get("x")) for r in black] + [float(r.get("x")) + float(r.get("width")) for r in black]
    assert max(xs) - min(xs) == pytest.approx(120.0, abs=1e-3)
    assert "id 3" in "".join(t.text or "" for t in root.iter(f"{ns}text"))
    gray = sheet_image(sheet, 200.0)
    assert _detected_side_mm(gray, "DICT_4X4_50", 3, 200.0) == pytest.approx(120.0, rel=0.005)


def test_a_marker_larger_than_the_paper_is_refused():
    with pytest.raises(MarkerSheetError) as info:
        layout_marker_sheet("DICT_ARUCO_ORIGINAL", 586, 0.2, "a4")
    assert "does not fit on a4" in str(info.value) and "at most 0.14" in str(info.value)
    largest = float(str(info.value).rsplit("at most ", 1)[1].split(" ")[0])
    layout_marker_sheet("DICT_ARUCO_ORIGINAL", 586, largest - 0.0005, "a4")  # what it names fits


def test_marker_command_writes_pdf_svg_png(tmp_path):
    outputs = [tmp_path / "m.pdf", tmp_path / "m.svg", tmp_path / "m.png"]
    args = ["marker", "--dpi", "150"] + [a for o in outputs for a in ("-o", str(o))]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert result.output.count("DICT_ARUCO_ORIGINAL id 586, 130.0 mm on a4") == 3
    png = Image.open(io.BytesIO(outputs[2].read_bytes()))
    assert png.info["dpi"] == pytest.approx((150, 150), abs=0.02)  # pHYs stores dots per metre
    gray = np.asarray(png.convert("L"))
    assert _detected_side_mm(gray, "DICT_ARUCO_ORIGINAL", 586, 150.0) == pytest.approx(130.0, rel=0.005)
    assert _detected_side_mm(_rasterise_pdf(outputs[0].read_bytes()), "DICT_ARUCO_ORIGINAL", 586) == pytest.approx(
        130.0, rel=0.005)
    assert outputs[1].read_text().startswith("<?xml")


def test_marker_command_options_and_refusals(tmp_path):
    out = tmp_path / "m.pdf"
    result = CliRunner().invoke(main, ["marker", "-o", str(out), "--id", "9", "--dictionary", "DICT_5X5_100",
                                       "--size", "0.08", "--paper", "letter"])
    assert result.exit_code == 0, result.output
    assert _detected_side_mm(_rasterise_pdf(out.read_bytes()), "DICT_5X5_100", 9) == pytest.approx(80.0, rel=0.005)
    for args, message in [
        (["--size", "0.3"], "autoland: error: a 0.3 m marker does not fit on a4"),
        (["--id", "2000"], "autoland: error: --id: DICT_ARUCO_ORIGINAL has ids 0..1023, got 2000"),
        (["--dictionary", "DICT_NOPE"], "autoland: error: --dictionary: unknown ArUco dictionary 'DICT_NOPE'"),
    ]:
        result = CliRunner().invoke(main, ["marker", "-o", str(tmp_path / "x.pdf"), *args])
        assert result.exit_code == 1 and len(result.output.splitlines()) == 1
        assert result.output.startswith(message)
    result = CliRunner().invoke(main, ["marker", "-o", str(tmp_path / "x.docx")])
    assert result.exit_code == 1 and "the suffix must be one of .pdf, .svg, .png" in result.output
    assert not (tmp_path / "x.pdf").exists()
