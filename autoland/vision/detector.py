"""ArUco marker detection on the bottom camera's gray frames (paper, section 3.2.1).

OpenCV's ArucoDetector does the paper's chain: adaptive threshold, contours, quadrilaterals,
perspective removal, Otsu bits, dictionary look-up with error correction, corner refinement.
Only the configured id is reported; every other marker of the dictionary is ignored.

Two additions to OpenCV's chain, measured in docs/vision.md:

- `contour_subpix` refinement, per marker by its cell size: `cornerSubPix` for markers whose
  cells are at least `subpix_min_cell_px` wide (the window OpenCV itself would use:
  min(`corner_refinement_win_size`, 0.3 cell), so the same corners as `subpix`), OpenCV's contour
  (edge line-fit) refinement for smaller ones (a second detection pass, only on frames with a small marker). Sub-pixel
  corners are the more accurate on large markers; on small ones (cells of 2-4 px) the window
  reaches the code's bits and biases the corners, the edge fit does not.
- ids with a neighbour one bit away (DICT_ARUCO_ORIGINAL has ten) are read again exactly: with
  1-bit error correction OpenCV returns the first id within one bit, so such a marker read
  without error came out as its neighbour. The cells are sampled again and the nearest of the id
  and its neighbours kept.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from autoland.errors import AutolandError
from autoland.vision.params import MarkerParams, VisionParams

CORNER_REFINEMENT = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    "contour_subpix": cv2.aruco.CORNER_REFINE_NONE,  # then per marker, by its cell size (MarkerDetector)
}
_RELATIVE_SUBPIX_WINDOW = 0.3  # OpenCV's relativeCornerRefinmentWinSize default
_SAMPLES_PER_CELL = 8  # re-reading a marker's cells
_CONTOUR_MATCH_PX = 3.0  # the same marker in the contour pass: every corner within this of the unrefined one


@dataclass(frozen=True)
class Detection:
    id: int
    # Distorted image corners, ArUco order: the marker's top-left, top-right, bottom-right,
    # bottom-left (i.e. (-x,+y), (+x,+y), (+x,-y), (-x,-y) in the ground frame G).
    corners_px: np.ndarray  # (4, 2) float64

    @property
    def area_px2(self) -> float:
        x, y = self.corners_px[:, 0], self.corners_px[:, 1]
        return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def detector_parameters(vision: VisionParams) -> cv2.aruco.DetectorParameters:
    params = cv2.aruco.DetectorParameters()
    params.minMarkerDistanceRate = vision.min_marker_distance_rate
    params.adaptiveThreshWinSizeMin = vision.adaptive_thresh_win_size_min
    params.adaptiveThreshWinSizeMax = vision.adaptive_thresh_win_size_max
    params.adaptiveThreshWinSizeStep = vision.adaptive_thresh_win_size_step
    params.adaptiveThreshConstant = vision.adaptive_thresh_constant
    params.minMarkerPerimeterRate = vision.min_marker_perimeter_rate
    params.polygonalApproxAccuracyRate = vision.polygonal_approx_accuracy_rate
    params.errorCorrectionRate = vision.error_correction_rate
    params.cornerRefinementMethod = CORNER_REFINEMENT[vision.corner_refinement]
    params.cornerRefinementWinSize = vision.corner_refinement_win_size
    params.cornerRefinementMaxIterations = vision.corner_refinement_max_iterations
    params.cornerRefinementMinAccuracy = vision.corner_refinement_min_accuracy
    return params


class DictionaryError(AutolandError, ValueError):
    """A dictionary file that cannot be used; str() is one line naming the file and the field."""


_MAX_MARKER_BITS = 16  # markersize limit (OpenCV's predefined ones go up to 7)


def load_dictionary(path: str) -> cv2.aruco.Dictionary:
    """A custom ArUco dictionary from OpenCV's FileStorage YAML/XML (`Dictionary.writeDictionary`).

    Fields: `nmarkers`, `markersize`, optional `maxCorrectionBits` (0 when absent, as OpenCV
    reads it), and `marker_0` ... `marker_{n-1}`, each markersize^2 characters of 0/1, row by row
    (the format of OpenCV's `tutorial_dict.yml` and of what `writeDictionary` writes).
    """
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as exc:  # cv2.error, surfaced by the bindings as SystemError
        cause = exc.__cause__ or exc
        detail = " ".join((str(cause).strip().splitlines() or [type(cause).__name__])[-1].split())
        raise DictionaryError(f"{path}: not a readable OpenCV FileStorage file: {detail}") from None
    if not storage.isOpened():
        raise DictionaryError(f"{path}: not a readable OpenCV FileStorage file")

    def integer(name: str, default: int | None = None) -> int:
        node = storage.getNode(name)
        if node.empty() or node.isNone():
            if default is None:
                raise DictionaryError(f"{path}: missing field '{name}'")
            return default
        value = node.real() if (node.isInt() or node.isReal()) else math.nan
        if not math.isfinite(value) or value != int(value):
            raise DictionaryError(f"{path}: {name}: expected an integer")
        return int(value)

    size = integer("markersize")
    if not 2 <= size <= _MAX_MARKER_BITS:
        raise DictionaryError(f"{path}: markersize: expected 2..{_MAX_MARKER_BITS}, got {size}")
    count = integer("nmarkers")
    if count < 1:
        raise DictionaryError(f"{path}: nmarkers: expected at least 1, got {count}")
    correction = integer("maxCorrectionBits", 0)
    if correction < 0:
        raise DictionaryError(f"{path}: maxCorrectionBits: expected >= 0, got {correction}")
    rows = []
    for index in range(count):
        name = f"marker_{index}"
        node = storage.getNode(name)
        text = node.string() if not node.empty() and node.isString() else None
        if text is None:
            raise DictionaryError(f"{path}: missing field '{name}' (nmarkers is {count})")
        if len(text) != size * size or set(text) - {"0", "1"}:
            raise DictionaryError(f"{path}: {name}: expected {size * size} characters of 0/1, got {text[:40]!r}")
        bits = np.frombuffer(text.encode("ascii"), np.uint8).reshape(size, size) - ord("0")
        rows.append(cv2.aruco.Dictionary.getByteListFromBits(np.ascontiguousarray(bits, dtype=np.uint8)))
    return cv2.aruco.Dictionary(np.concatenate(rows, axis=0), size, correction)


def dictionary_bits(dictionary: cv2.aruco.Dictionary) -> np.ndarray:
    """(n, 4, size*size) uint8: every marker's bits in its four rotations (np.rot90 k times)."""
    size = dictionary.markerSize
    count = dictionary.bytesList.shape[0]
    bits = np.array(
        [cv2.aruco.Dictionary.getBitsFromByteList(dictionary.bytesList[i : i + 1], size) for i in range(count)]
    ).reshape(count, size, size)
    return np.stack([np.rot90(bits, k, axes=(1, 2)) for k in range(4)], axis=1).reshape(count, 4, size * size)


def one_bit_neighbours(dictionary: cv2.aruco.Dictionary, max_bits: int = 1) -> dict[int, tuple[int, ...]]:
    """id -> the other ids within `max_bits` bits of it in some rotation (only ids that have any)."""
    table = dictionary.bytesList
    return dict(_neighbours(table.tobytes(), table.shape, dictionary.markerSize, max_bits))


@functools.lru_cache(maxsize=8)
def _neighbours(key: bytes, shape: tuple, size: int, max_bits: int) -> tuple[tuple[int, tuple[int, ...]], ...]:
    dictionary = cv2.aruco.Dictionary(np.frombuffer(key, np.uint8).reshape(shape), size)
    rotations = np.packbits(dictionary_bits(dictionary).astype(np.uint8), axis=2)  # (n, 4, bytes)
    upright = rotations[:, 0, :]
    out = []
    for i in range(upright.shape[0]):
        distance = np.unpackbits(np.bitwise_xor(upright[i][None, None, :], rotations), axis=2).sum(axis=2).min(axis=1)
        distance[i] = max_bits + 1
        near = np.flatnonzero(distance <= max_bits)
        if near.size:
            out.append((i, tuple(int(j) for j in near)))
    return tuple(out)


def module_size_px(corners_px: np.ndarray, marker_size_bits: int, border_bits: int = 1) -> float:
    """A marker's mean cell size in pixels (its mean side over its cells, border included)."""
    sides = np.linalg.norm(corners_px - np.roll(corners_px, 1, axis=0), axis=1)
    return float(np.mean(sides)) / (marker_size_bits + 2 * border_bits)


class MarkerDetector:
    """Finds the landing marker (`marker.id` of `marker.dictionary`) in gray frames.

    `dictionary`: a custom `cv2.aruco.Dictionary` (`autoland detect --dictionary FILE`) instead of
    the predefined `marker.dictionary`.
    """

    def __init__(self, marker: MarkerParams, vision: VisionParams, dictionary: cv2.aruco.Dictionary | None = None):
        self.marker = marker
        self.vision = vision
        if dictionary is None:
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
        self.dictionary = dictionary
        self._detector = cv2.aruco.ArucoDetector(dictionary, detector_parameters(vision))
        self._by_cell_size = vision.corner_refinement == "contour_subpix"
        if self._by_cell_size:
            contour = detector_parameters(vision)
            contour.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
            self._contour_detector = cv2.aruco.ArucoDetector(dictionary, contour)
        self._criteria = (
            cv2.TERM_CRITERIA_MAX_ITER | cv2.TERM_CRITERIA_EPS,
            vision.corner_refinement_max_iterations,
            vision.corner_refinement_min_accuracy,
        )
        # Re-reading only matters when correction can reach a neighbour.
        corrects = vision.error_correction_rate * dictionary.maxCorrectionBits >= 1.0
        self._neighbours = one_bit_neighbours(dictionary) if corrects else {}
        self._bits = dictionary_bits(dictionary) if self._neighbours else None
        self.frames = 0
        self.detections = 0
        self.other_ids_ignored = 0
        self.ids_reread = 0  # detections whose id changed on the exact re-read
        self.other_ids_seen: Counter[int] = Counter()  # frames each other id of the dictionary was in

    def detect_all(self, gray: np.ndarray) -> list[Detection]:
        """Every marker of the dictionary (for `autoland detect`); no counters."""
        gray = _as_gray(gray)
        corners, ids, _rejected = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        out = []
        contour: list[tuple[int, np.ndarray]] | None = None
        for c, raw_id in zip(corners, ids.ravel().tolist(), strict=True):
            quad = np.asarray(c, dtype=np.float64).reshape(4, 2)
            marker_id = int(raw_id)
            if marker_id in self._neighbours:
                marker_id, quad = self._reread(gray, marker_id, quad)
            if self._by_cell_size:
                cell = module_size_px(quad, self.dictionary.markerSize)
                if cell >= self.vision.subpix_min_cell_px:
                    quad = self._subpix(gray, quad, cell)
                else:
                    if contour is None:
                        contour = self._contour_pass(gray)
                    quad = self._same_marker(quad, contour)
            out.append(Detection(marker_id, quad))
        return out

    def _contour_pass(self, gray: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Every marker with OpenCV's contour refinement: a second pass, only when a marker is small."""
        try:
            corners, ids, _ = self._contour_detector.detectMarkers(gray)
        except cv2.error:  # the edge fit asserts on contours it cannot split into four sides
            return []
        if ids is None:
            return []
        return [
            (int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
            for c, i in zip(corners, ids.ravel().tolist(), strict=True)
        ]

    @staticmethod
    def _same_marker(quad: np.ndarray, refined: list[tuple[int, np.ndarray]]) -> np.ndarray:
        """The contour-refined corners of the marker at `quad` (any id: the re-read may differ), else `quad`."""
        for _, corners in refined:
            for turn in range(4):
                candidate = np.roll(corners, -turn, axis=0)
                if float(np.max(np.abs(candidate - quad))) < _CONTOUR_MATCH_PX:
                    return candidate
        return quad

    def _subpix(self, gray: np.ndarray, quad: np.ndarray, cell: float) -> np.ndarray:
        window = min(self.vision.corner_refinement_win_size, max(1, round(_RELATIVE_SUBPIX_WINDOW * cell)))
        points = quad.astype(np.float32).reshape(-1, 1, 2)
        refined = cv2.cornerSubPix(gray, points, (window, window), (-1, -1), self._criteria)
        return np.asarray(refined, dtype=np.float64).reshape(4, 2)

    def _reread(self, gray: np.ndarray, marker_id: int, quad: np.ndarray) -> tuple[int, np.ndarray]:
        """The id (and corner order) whose bits match the marker's cells best: the reported id or a neighbour."""
        assert self._bits is not None
        size = self.dictionary.markerSize
        cells = size + 2
        side = cells * _SAMPLES_PER_CELL
        target = np.array([[0, 0], [side, 0], [side, side], [0, side]], np.float32)
        warp = cv2.getPerspectiveTransform(quad.astype(np.float32), target)
        canonical = cv2.warpPerspective(gray, warp, (side, side), flags=cv2.INTER_LINEAR)
        _, binary = cv2.threshold(canonical, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        # Mean of each cell's central part: 1 white, 0 black.
        margin = _SAMPLES_PER_CELL // 4
        blocks = binary.reshape(cells, _SAMPLES_PER_CELL, cells, _SAMPLES_PER_CELL)
        means = blocks[:, margin:-margin, :, margin:-margin].mean(axis=(1, 3))
        read = (means[1:-1, 1:-1] > 0.5).astype(np.uint8).ravel()
        best_id, best_rotation, best_distance = marker_id, 0, size * size + 1
        for candidate in (marker_id, *self._neighbours[marker_id]):
            distances = np.count_nonzero(self._bits[candidate] != read[None, :], axis=1)
            rotation = int(np.argmin(distances))
            if distances[rotation] < best_distance:
                best_id, best_rotation, best_distance = candidate, rotation, int(distances[rotation])
        if best_id == marker_id and best_rotation == 0:
            return marker_id, quad
        self.ids_reread += 1
        # The cells read are the candidate's bits turned `best_rotation` quarter turns
        # (counter-clockwise): its own first corner is `best_rotation` corners further on.
        return best_id, np.roll(quad, -best_rotation, axis=0)

    def detect(self, gray: np.ndarray) -> list[Detection]:
        """The configured marker's detections, largest first (usually zero or one)."""
        found = self.detect_all(gray)
        mine = [d for d in found if d.id == self.marker.id]
        self.frames += 1
        self.detections += len(mine)
        self.other_ids_ignored += len(found) - len(mine)
        self.other_ids_seen.update({d.id for d in found if d.id != self.marker.id})
        return sorted(mine, key=lambda d: d.area_px2, reverse=True)


def _as_gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    return np.ascontiguousarray(image)
