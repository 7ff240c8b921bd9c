"""The landing marker as a print-ready sheet at its exact size: layout, SVG, PDF and PNG. Pure.

Sheet coordinates are millimetres from the paper's top-left corner, x right, y down. The
marker's black square (its side is `marker.size_m`, what the pose solver assumes) is centred
horizontally near the top of the paper inside a white quiet zone two cells wide (less when the
paper is too small, never under one cell: OpenCV's detector needs one); crop marks in the
margin extend the cut square's edges, and a label under it names the id, the dictionary and the
size, with a 100 mm bar to check the print's scale.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import cv2
import numpy as np
from fpdf import FPDF
from PIL import Image  # writes the PNG's dpi, which cv2.imwrite cannot

from autoland.errors import AutolandError

PAPER_SIZES_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
MARGIN_MM = 12.0  # chosen: the crop marks (1-7 mm outside the cut) stay clear of most printers' unprintable 3-5 mm
QUIET_CELLS = 2.0  # chosen: white around the black square, in marker cells
MIN_QUIET_CELLS = 1.0  # OpenCV's ArUco tutorial: at least one cell of white around the marker
CROP_MARK_GAP_MM = 1.0
CROP_MARK_LENGTH_MM = 6.0
LABEL_HEIGHT_MM = 22.0  # two text lines and the scale bar
SCALE_BAR_MM = 100.0
_MM_PER_INCH = 25.4


class MarkerSheetError(AutolandError, ValueError):
    """A marker that cannot be laid out on the paper; str() is one line."""


@dataclass(frozen=True)
class MarkerSheet:
    dictionary: str
    marker_id: int
    size_m: float
    paper: str
    paper_mm: tuple[float, float]
    cells: int  # marker side in cells, black border included
    bits: np.ndarray  # (cells, cells) bool, True = black
    marker_origin_mm: tuple[float, float]  # top-left corner of the black square
    quiet_mm: float  # white around the black square
    label_lines: tuple[str, ...]

    @property
    def size_mm(self) -> float:
        return self.size_m * 1000.0

    @property
    def cell_mm(self) -> float:
        return self.size_mm / self.cells

    @property
    def cut_square_mm(self) -> tuple[float, float, float]:
        """(x, y, side) of the square to cut out: the marker and its quiet zone."""
        x, y = self.marker_origin_mm
        return x - self.quiet_mm, y - self.quiet_mm, self.size_mm + 2 * self.quiet_mm

    def black_rects_mm(self) -> list[tuple[float, float, float, float]]:
        """(x, y, w, h) of the black cells, runs along a row merged into one rectangle."""
        x0, y0 = self.marker_origin_mm
        cell = self.cell_mm
        rects = []
        for row in range(self.cells):
            col = 0
            while col < self.cells:
                if not self.bits[row, col]:
                    col += 1
                    continue
                start = col
                while col < self.cells and self.bits[row, col]:
                    col += 1
                rects.append((x0 + start * cell, y0 + row * cell, (col - start) * cell, cell))
        return rects

    def crop_marks_mm(self) -> list[tuple[float, float, float, float]]:
        """(x1, y1, x2, y2) lines extending each edge of the cut square outwards, at its corners."""
        x, y, side = self.cut_square_mm
        g, length = CROP_MARK_GAP_MM, CROP_MARK_LENGTH_MM
        lines = []
        for cx in (x, x + side):
            for cy, direction in ((y, -1.0), (y + side, 1.0)):
                lines.append((cx, cy + direction * g, cx, cy + direction * (g + length)))  # vertical, along the cut
        for cy in (y, y + side):
            for cx, direction in ((x, -1.0), (x + side, 1.0)):
                lines.append((cx + direction * g, cy, cx + direction * (g + length), cy))
        return lines

    @property
    def label_origin_mm(self) -> tuple[float, float]:
        x, y, side = self.cut_square_mm
        return x, y + side + CROP_MARK_GAP_MM + CROP_MARK_LENGTH_MM + 5.0

    def scale_bar_mm(self) -> tuple[float, float, float, float]:
        x, y = self.label_origin_mm
        return x, y + 12.0, SCALE_BAR_MM, 1.5


def layout_marker_sheet(dictionary: str, marker_id: int, size_m: float, paper: str) -> MarkerSheet:
    """The sheet of marker `marker_id` of `dictionary` with a black square `size_m` wide on `paper`."""
    if paper not in PAPER_SIZES_MM:
        raise MarkerSheetError(f"paper: expected one of {', '.join(PAPER_SIZES_MM)}, got {paper!r}")
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = aruco.markerSize + 2
    bits = cv2.aruco.generateImageMarker(aruco, marker_id, cells, borderBits=1) < 128
    paper_w, paper_h = PAPER_SIZES_MM[paper]
    size_mm = size_m * 1000.0
    cell_mm = size_mm / cells
    room_w = paper_w - 2 * MARGIN_MM
    room_h = paper_h - 2 * MARGIN_MM - LABEL_HEIGHT_MM
    room = min(room_w, room_h)
    if size_mm + 2 * MIN_QUIET_CELLS * cell_mm > room:
        largest_m = room / (cells + 2 * MIN_QUIET_CELLS) * cells / 1000.0
        raise MarkerSheetError(
            f"a {size_m:g} m marker does not fit on {paper} ({room_w:.0f} x {room_h:.0f} mm inside the margins and "
            f"the label, with a one-cell quiet zone): at most {largest_m:.3f} m"
        )
    quiet_mm = min(QUIET_CELLS * cell_mm, (room - size_mm) / 2.0)
    origin = ((paper_w - size_mm) / 2.0, MARGIN_MM + quiet_mm)
    label = (
        f"ArUco {dictionary} id {marker_id}: black square {size_mm:.1f} mm ({size_m:g} m) side",
        "Print at 100 % (no fit to page); cut along the marks; the bar below must measure 100 mm.",
    )
    return MarkerSheet(dictionary, marker_id, size_m, paper, (paper_w, paper_h), cells, bits, origin, quiet_mm, label)


# ---------------------------------------------------------------------------------------------
# Formats


def _mm(value: float) -> str:
    return f"{value:.4f}".rstrip("0").rstrip(".")


def sheet_svg(sheet: MarkerSheet) -> str:
    """Plain SVG text, sized in millimetres (1 user unit = 1 mm)."""
    w, h = sheet.paper_mm
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_mm(w)}mm" height="{_mm(h)}mm" '
        f'viewBox="0 0 {_mm(w)} {_mm(h)}">',
        f"<title>{sheet.label_lines[0]}</title>",
        f'<rect x="0" y="0" width="{_mm(w)}" height="{_mm(h)}" fill="#ffffff"/>',
        '<g fill="#000000" shape-rendering="crispEdges">',
    ]
    out += [f'<rect x="{_mm(x)}" y="{_mm(y)}" width="{_mm(rw)}" height="{_mm(rh)}"/>'
            for x, y, rw, rh in sheet.black_rects_mm()]
    out.append("</g>")
    out.append('<g stroke="#000000" stroke-width="0.2">')
    out += [f'<line x1="{_mm(a)}" y1="{_mm(b)}" x2="{_mm(c)}" y2="{_mm(d)}"/>' for a, b, c, d in sheet.crop_marks_mm()]
    out.append("</g>")
    x, y = sheet.label_origin_mm
    out.append('<g font-family="Helvetica, Arial, sans-serif" font-size="3.5" fill="#000000">')
    for row, line in enumerate(sheet.label_lines):
        out.append(f'<text x="{_mm(x)}" y="{_mm(y + 5.0 * row)}">{line}</text>')
    out.append("</g>")
    bx, by, bw, bh = sheet.scale_bar_mm()
    out.append(f'<rect x="{_mm(bx)}" y="{_mm(by)}" width="{_mm(bw)}" height="{_mm(bh)}" fill="#000000"/>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def sheet_pdf(sheet: MarkerSheet) -> bytes:
    """One vector page of the paper's size (fpdf2), the black cells as filled rectangles."""
    w, h = sheet.paper_mm
    pdf = FPDF(unit="mm", format=(w, h))
    pdf.set_auto_page_break(False)
    pdf.set_margins(0, 0, 0)
    pdf.set_creator("autoland marker")
    pdf.set_title(sheet.label_lines[0])
    pdf.add_page()
    pdf.set_fill_color(0, 0, 0)
    for x, y, rw, rh in sheet.black_rects_mm():
        pdf.rect(x, y, rw, rh, style="F")
    pdf.set_draw_color(0, 0, 0)
    pdf.set_line_width(0.2)
    for a, b, c, d in sheet.crop_marks_mm():
        pdf.line(a, b, c, d)
    pdf.set_font("helvetica", size=10)
    x, y = sheet.label_origin_mm
    for row, line in enumerate(sheet.label_lines):
        pdf.text(x, y + 5.0 * row, line)
    bx, by, bw, bh = sheet.scale_bar_mm()
    pdf.rect(bx, by, bw, bh, style="F")
    return bytes(pdf.output())


def sheet_image(sheet: MarkerSheet, dpi: float) -> np.ndarray:
    """The page as gray uint8 at `dpi`: cell edges at the nearest pixel edge."""
    scale = dpi / _MM_PER_INCH
    w, h = sheet.paper_mm
    image = np.full((round(h * scale), round(w * scale)), 255, np.uint8)

    def px(value_mm: float) -> int:
        return round(value_mm * scale)

    for x, y, rw, rh in sheet.black_rects_mm():
        image[px(y) : px(y + rh), px(x) : px(x + rw)] = 0
    thickness = max(1, round(0.2 * scale))
    for a, b, c, d in sheet.crop_marks_mm():
        cv2.line(image, (px(a), px(b)), (px(c), px(d)), 0, thickness)
    x, y = sheet.label_origin_mm
    for row, line in enumerate(sheet.label_lines):
        cv2.putText(image, line, (px(x), px(y + 5.0 * row)), cv2.FONT_HERSHEY_SIMPLEX, 3.0 * scale / 30.0, 0,
                    max(1, round(0.25 * scale)), cv2.LINE_AA)
    bx, by, bw, bh = sheet.scale_bar_mm()
    image[px(by) : px(by + bh), px(bx) : px(bx + bw)] = 0
    return image


def sheet_png(sheet: MarkerSheet, dpi: float) -> bytes:
    """PNG bytes of `sheet_image`, with its dpi recorded (pHYs) so that viewers print it to size."""
    buffer = io.BytesIO()
    Image.fromarray(sheet_image(sheet, dpi)).save(buffer, format="PNG", dpi=(dpi, dpi))
    return buffer.getvalue()
