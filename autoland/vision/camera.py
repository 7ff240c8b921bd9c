"""The bottom camera as a pinhole with distortion, and its mounting on the body.

Shared by the detector/pose code and by the simulator's renderer, so that both see the same
camera. Frames are defined in autoland.frames.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from autoland.errors import AutolandError
from autoland.frames import R_BODY_FROM_CAMERA_NOMINAL, rot_x, rot_y, rot_z
from autoland.vision.params import CameraParams


@dataclass(frozen=True)
class CameraModel:
    width_px: int
    height_px: int
    camera_matrix: np.ndarray  # 3x3 K
    distortion: np.ndarray  # OpenCV order (k1, k2, p1, p2, k3[, k4, k5, k6, ...])
    body_from_camera: np.ndarray  # R_BC: camera axes in the body frame
    camera_offset_body_m: np.ndarray  # camera optical centre in the body frame

    @classmethod
    def from_params(cls, params: CameraParams) -> CameraModel:
        """The config's camera; `calibration_file`, when set, replaces the intrinsics."""
        model = cls._from_numbers(params)
        if params.calibration_file is not None:
            model = model.with_calibration(load_calibration(params.calibration_file))
        return model

    @classmethod
    def from_calibration_file(cls, path: str | Path, params: CameraParams) -> CameraModel:
        """`params`' mounting with the intrinsics of `path` (the CLI's `--camera FILE`)."""
        return cls._from_numbers(params).with_calibration(load_calibration(path))

    def with_calibration(self, calibration: Calibration) -> CameraModel:
        """The same mounting with the intrinsics and image size of a calibration file."""
        return replace(
            self,
            width_px=calibration.width_px,
            height_px=calibration.height_px,
            camera_matrix=calibration.camera_matrix.copy(),
            distortion=calibration.distortion.copy(),
        )

    def scaled_to(self, width_px: int, height_px: int) -> CameraModel:
        """The same sensor delivered at another resolution (pixels scale per axis)."""
        if (width_px, height_px) == (self.width_px, self.height_px):
            return self
        sx, sy = width_px / self.width_px, height_px / self.height_px
        k = self.camera_matrix.copy()
        # Pixel centres map as x' + 0.5 = s (x + 0.5).
        k[0, 0] *= sx
        k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
        k[1, 1] *= sy
        k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
        return replace(self, width_px=width_px, height_px=height_px, camera_matrix=k)

    @classmethod
    def _from_numbers(cls, params: CameraParams) -> CameraModel:
        k = np.array(
            [[params.fx_px, 0.0, params.cx_px], [0.0, params.fy_px, params.cy_px], [0.0, 0.0, 1.0]]
        )
        roll, pitch, yaw = params.mount_correction_rpy_rad
        correction = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
        return cls(
            width_px=params.width_px,
            height_px=params.height_px,
            camera_matrix=k,
            distortion=np.asarray(params.distortion, dtype=np.float64),
            body_from_camera=correction @ R_BODY_FROM_CAMERA_NOMINAL,
            camera_offset_body_m=np.asarray(params.mount_offset_body_m, dtype=np.float64),
        )

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates (N, 2) of points (N, 3) given in the camera frame."""
        pts = np.asarray(points_camera, dtype=np.float64).reshape(-1, 1, 3)
        pixels, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.camera_matrix, self.distortion)
        return pixels.reshape(-1, 2)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to ideal pixels (N, 2) of the same K with no distortion."""
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, self.camera_matrix, self.distortion, P=self.camera_matrix)
        return ideal.reshape(-1, 2)


# ---------------------------------------------------------------------------------------------
# Calibration files: OpenCV FileStorage (YAML or XML, as cv2.calibrateCamera samples write them)
# and ROS camera_info YAML (camera_calibration_parsers). Both spell the same four fields.


class CalibrationError(AutolandError, ValueError):
    """A calibration file that cannot be used; str() is one line naming the file and field."""


@dataclass(frozen=True)
class Calibration:
    width_px: int
    height_px: int
    camera_matrix: np.ndarray  # 3x3 K
    distortion: np.ndarray  # OpenCV order, 4, 5, 8, 12 or 14 values
    # False: the file gave no image size and it was taken from the image the calibration is used on.
    size_in_file: bool = True


# Canonical name first (used in messages), then the spellings found in the wild.
_FIELD_ALIASES = {
    "camera_matrix": ("camera_matrix", "cameraMatrix", "K", "k"),
    "distortion_coefficients": ("distortion_coefficients", "dist_coeffs", "distCoeffs", "distortion", "D", "d"),
    "image_width": ("image_width", "width", "imageWidth"),
    "image_height": ("image_height", "height", "imageHeight"),
}
_OPENCV_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
_PLANAR_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")


class _FileStorageReader:
    """Fields of an OpenCV FileStorage file; matrices are `!!opencv-matrix` nodes."""

    def __init__(self, path: str):
        try:
            self._fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
        except Exception as exc:  # cv2.error, surfaced by the bindings as SystemError
            cause = exc.__cause__ or exc
            detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
            detail = " ".join(detail.split("error: ", 1)[-1].split())
            raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file: {detail}") from None
        if not self._fs.isOpened():
            raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")

    def node(self, name: str):
        node = self._fs.getNode(name)
        return None if node.empty() or node.isNone() else node

    def matrix(self, name: str, where: str) -> np.ndarray:
        node = self.node(name)
        if node.isMap():  # ROS-style {rows, cols, data} written through FileStorage
            return _matrix_from_mapping(
                {k: _fs_value(node.getNode(k)) for k in node.keys()}, where
            )
        if node.isSeq():
            return np.asarray([node.at(i).real() for i in range(node.size())], dtype=np.float64)
        value = node.mat()
        if value is None:
            raise CalibrationError(f"{where}: expected a matrix")
        return np.asarray(value, dtype=np.float64)

    def scalar(self, name: str, where: str):
        node = self.node(name)
        if not (node.isInt() or node.isReal()):
            raise CalibrationError(f"{where}: expected a number")
        return node.real()

    def text(self, name: str):
        node = self.node(name)
        return node.string() if node is not None and node.isString() else None


def _fs_value(node):
    if node.isSeq():
        return [node.at(i).real() for i in range(node.size())]
    if node.isInt() or node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


class _YamlReader:
    """Fields of a plain YAML file (ROS camera_info): matrices are {rows, cols, data} mappings."""

    def __init__(self, path: str, text: str):
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = f" (line {mark.line + 1})" if mark is not None else ""
            problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
            raise CalibrationError(f"{path}: not valid YAML{line}: {problem}") from None
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: expected a mapping of calibration fields, got {type(data).__name__}")
        self._data = data

    def node(self, name: str):
        return self._data.get(name)

    def matrix(self, name: str, where: str) -> np.ndarray:
        value = self._data[name]
        if isinstance(value, dict):
            return _matrix_from_mapping(value, where)
        if isinstance(value, (list, tuple)):
            return _numbers(value, where)
        raise CalibrationError(f"{where}: expected a matrix ({{rows, cols, data}} or a list), got {value!r}")

    def scalar(self, name: str, where: str):
        value = self._data[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CalibrationError(f"{where}: expected a number, got {value!r}")
        return value

    def text(self, name: str):
        value = self._data.get(name)
        return value if isinstance(value, str) else None


def _numbers(values, where: str) -> np.ndarray:
    flat = np.asarray(values, dtype=object).ravel()
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in flat):
        raise CalibrationError(f"{where}: expected numbers, got {list(values)!r}")
    return np.asarray(flat, dtype=np.float64)


def _matrix_from_mapping(mapping: dict, where: str) -> np.ndarray:
    if "data" not in mapping or mapping["data"] is None:
        raise CalibrationError(f"{where}.data: missing")
    data = mapping["data"]
    if not isinstance(data, (list, tuple)):
        raise CalibrationError(f"{where}.data: expected a list of numbers, got {data!r}")
    values = _numbers(data, f"{where}.data")
    rows, cols = mapping.get("rows"), mapping.get("cols")
    if rows is None or cols is None:
        return values
    if isinstance(rows, float) and rows.is_integer():
        rows = int(rows)
    if isinstance(cols, float) and cols.is_integer():
        cols = int(cols)
    if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != values.size:
        raise CalibrationError(f"{where}: rows x cols ({rows} x {cols}) does not match {values.size} data values")
    return values.reshape(rows, cols)


def load_calibration(path: str | Path, image_size: tuple[int, int] | None = None) -> Calibration:
    """Intrinsics from an OpenCV FileStorage YAML/XML or ROS camera_info YAML file.

    A file without `image_width`/`image_height` (OpenCV's own samples write none) takes
    `image_size` (width, height), the size of the images it is used on: the size is then not
    checked, only assumed (`size_in_file` False). Without `image_size` such a file is refused.
    """
    path = str(path)
    try:
        with open(path, "rb") as handle:
            head = handle.read(4096)
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read: {exc.strerror or exc}") from None
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff").lstrip()
    if text.startswith("%YAML") or text.startswith("<") or path.lower().endswith((".xml", ".xml.gz")):
        reader: _FileStorageReader | _YamlReader = _FileStorageReader(path)
    else:
        try:
            full = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"{path}: cannot read as text: {exc}") from None
        reader = _YamlReader(path, full)

    def find(canonical: str) -> str:
        for alias in _FIELD_ALIASES[canonical]:
            if reader.node(alias) is not None:
                return alias
        raise CalibrationError(f"{path}: missing field '{canonical}'")

    model = reader.text("distortion_model")
    if model is not None and model not in _PLANAR_DISTORTION_MODELS:
        raise CalibrationError(
            f"{path}: distortion_model: {model!r} is not supported (expected {' or '.join(_PLANAR_DISTORTION_MODELS)})"
        )
    name = find("camera_matrix")
    k = reader.matrix(name, f"{path}: {name}")
    if k.size != 9:
        raise CalibrationError(f"{path}: {name}: expected 3x3 (9 values), got {k.size}")
    k = k.reshape(3, 3)
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], (0.0, 0.0, 1.0)):
        raise CalibrationError(
            f"{path}: {name}: not a camera matrix (fx, fy > 0, last row 0 0 1): {k.ravel().tolist()}"
        )
    name = find("distortion_coefficients")
    dist = reader.matrix(name, f"{path}: {name}").ravel()
    if dist.size not in _OPENCV_DISTORTION_LENGTHS or not np.all(np.isfinite(dist)):
        raise CalibrationError(
            f"{path}: {name}: expected 4, 5, 8, 12 or 14 finite coefficients, got {dist.tolist()}"
        )
    size_fields = ("image_width", "image_height")
    present = [any(reader.node(alias) is not None for alias in _FIELD_ALIASES[c]) for c in size_fields]
    if not any(present) and image_size is not None:
        width, height = (int(v) for v in image_size)
        return Calibration(width_px=width, height_px=height, camera_matrix=k, distortion=dist, size_in_file=False)
    size = []
    for canonical in ("image_width", "image_height"):
        name = find(canonical)
        value = reader.scalar(name, f"{path}: {name}")
        if value != int(value) or value < 1:
            raise CalibrationError(f"{path}: {name}: expected a positive integer, got {value!r}")
        size.append(int(value))
    return Calibration(width_px=size[0], height_px=size[1], camera_matrix=k, distortion=dist)

