"""A calibration board (ChArUco or chessboard) seen by the bottom camera, through the camera model.

The board is a plane in its own frame K (autoland.vision.calibration: origin at the printed
board's top-left corner, x_K right, y_K down, z_K into the board); a view is the board's pose in
the camera frame C, (R_CK, t_C). Every rendered pixel's distorted position is undistorted once to
a normalised ray (x/z, y/z, 1); the plane z_K = 0 seen from a pose is the homography
[r1 r2 t]^-1 of those rays, so one `perspectiveTransform` and one `remap` give a frame, with the
camera's distortion exact. Pixels are supersampled x2 and averaged, and the board texture is
mip-mapped by the pixel footprint, so edges are anti-aliased as a real sensor's are.

The simulated drone shows it on request (config `sim.board`, `autoland sim --board`): someone
holds the board under the bottom camera and turns it through `BOARD_POSES`, one every
`hold_frames` frames, whatever the drone does. Pure: the pose follows the frames rendered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from autoland.config import POSITIVE
from autoland.frames import rot_x, rot_y, rot_z
from autoland.vision.calibration import BoardKind, BoardSpec
from autoland.vision.camera import CameraModel
from autoland.vision.params import aruco_dictionary_names

_SUPERSAMPLE = 2
_PX_PER_SQUARE = 128  # finest texture level; coarser levels follow the pixel footprint
_LEVELS = 6
_GRAY = {"min": 0, "max": 255}


@dataclass(frozen=True)
class SimBoardParams:
    """Config `sim.board`: a calibration board held under the simulated bottom camera."""

    kind: Literal["none", "charuco", "chessboard"]  # "none": the floor and the landing marker
    squares: tuple[int, int] = field(metadata={"min": 3, "max": 100})  # columns, rows of squares
    square_size_m: float = field(metadata={**POSITIVE, "max": 1})
    marker_size_m: float = field(metadata={**POSITIVE, "max": 1})  # ChArUco only
    dictionary: str  # ChArUco only
    hold_frames: int = field(metadata={"min": 1, "max": 100000})  # frames per board pose
    background: float = field(metadata=_GRAY)  # what lies behind the board
    white: float = field(metadata=_GRAY)
    black: float = field(metadata=_GRAY)
    noise_std: float = field(metadata={"min": 0, "max": 255})  # gray levels

    def spec(self) -> BoardSpec:
        kind: BoardKind = "chessboard" if self.kind == "chessboard" else "charuco"
        cols, rows = self.squares
        return BoardSpec(kind, (cols, rows), self.square_size_m, self.marker_size_m, self.dictionary)

    def validate(self) -> str | None:
        if self.dictionary not in aruco_dictionary_names():
            return f"dictionary: unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)"
        if self.black >= self.white:
            return "black: must be darker than white"
        return None if self.kind == "none" else self.spec().validate()


# (distance along the optical axis as a multiple of the distance at which the board fills 3/4 of
#  the image, tilt about x_C deg, tilt about y_C deg, turn about z_C deg, offset x, y of the board
#  centre as a fraction of the distance): the spread of a calibration's views, the whole board in view.
BOARD_POSES: tuple[tuple[float, float, float, float, float, float], ...] = (
    (1.1, 0.0, 0.0, 0.0, 0.0, 0.0),
    (1.2, 25.0, 0.0, 5.0, 0.0, 0.03),
    (1.2, -25.0, 0.0, -5.0, 0.0, -0.03),
    (1.2, 0.0, 25.0, 10.0, 0.03, 0.0),
    (1.2, 0.0, -25.0, -10.0, -0.03, 0.0),
    (1.3, 20.0, 20.0, 0.0, 0.05, 0.04),
    (1.3, -20.0, 20.0, 15.0, -0.05, 0.04),
    (1.3, 20.0, -20.0, -15.0, 0.05, -0.04),
    (1.3, -20.0, -20.0, 0.0, -0.05, -0.04),
    (1.5, 30.0, 10.0, 30.0, 0.0, 0.0),
    (1.5, -10.0, 30.0, -30.0, 0.08, 0.05),
    (1.6, 10.0, -10.0, 90.0, -0.05, 0.03),
)


def filling_distance_m(camera: CameraModel, spec: BoardSpec) -> float:
    """How far ahead of the camera a fronto-parallel board spans 3/4 of the image (width or height)."""
    width_m, height_m = spec.size_m
    fx, fy = camera.camera_matrix[0, 0], camera.camera_matrix[1, 1]
    return max(width_m * fx / (0.75 * camera.width_px), height_m * fy / (0.75 * camera.height_px))


def board_pose_c(spec: BoardSpec, distance_m: float, tilt_x_deg: float, tilt_y_deg: float, turn_deg: float,
                 offset_x: float = 0.0, offset_y: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(R_CK, t_C): the board's centre `distance_m` ahead of the camera (shifted by the offsets
    times the distance), turned about z_C, then tilted about y_C and x_C."""
    r_ck = rot_x(math.radians(tilt_x_deg)) @ rot_y(math.radians(tilt_y_deg)) @ rot_z(math.radians(turn_deg))
    width_m, height_m = spec.size_m
    centre_k = np.array([width_m / 2.0, height_m / 2.0, 0.0])
    centre_c = np.array([offset_x * distance_m, offset_y * distance_m, distance_m])
    return r_ck, centre_c - r_ck @ centre_k


class BoardRenderer:
    """Frames of a board through `camera`: `render_pose(R_CK, t_C)`, or `render(...)` as the sim's
    bottom camera (the FloorRenderer interface) with the board held in `BOARD_POSES`."""

    def __init__(self, camera: CameraModel, spec: BoardSpec, *, background: float = 120.0, white: float = 215.0,
                 black: float = 35.0, noise_std: float = 0.0, hold_frames: int = 30):
        problem = spec.validate()
        if problem is not None:
            raise ValueError(problem)
        self.camera = camera
        self.spec = spec
        self.background = float(background)
        self.noise_std = float(noise_std)
        self.hold_frames = int(hold_frames)
        self.frames_rendered = 0
        w, h = camera.width_px, camera.height_px
        # Supersampled pixel centres in stream pixels; undistorted to normalised rays once.
        us = (np.arange(w * _SUPERSAMPLE) + 0.5) / _SUPERSAMPLE - 0.5
        vs = (np.arange(h * _SUPERSAMPLE) + 0.5) / _SUPERSAMPLE - 0.5
        grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
        rays = cv2.undistortPoints(grid, camera.camera_matrix, camera.distortion, criteria=criteria)
        self._rays = rays.reshape(h * _SUPERSAMPLE, w * _SUPERSAMPLE, 2).astype(np.float32)
        self._footprint_per_m = 1.0 / (camera.camera_matrix[0, 0] * _SUPERSAMPLE)  # pixel size at 1 m, in m
        # Texture: the printed board with a white margin of half a square, gray levels white/black.
        printed = spec.image(_PX_PER_SQUARE, margin_squares=0.5).astype(np.float32) / 255.0
        texture = black + printed * (white - black)
        self._levels: list[np.ndarray] = [texture]
        for _ in range(_LEVELS - 1):
            th, tw = self._levels[-1].shape
            self._levels.append(cv2.resize(self._levels[-1], (tw // 2, th // 2), interpolation=cv2.INTER_AREA))
        self._texel_m = spec.square_size_m / _PX_PER_SQUARE
        self._margin_m = round(0.5 * _PX_PER_SQUARE) * self._texel_m

    def render_pose(self, r_ck: np.ndarray, t_c_m: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Gray uint8 (height_px, width_px) of the board at pose (R_CK, t_C); background elsewhere."""
        r_ck = np.asarray(r_ck, dtype=np.float64)
        t = np.asarray(t_c_m, dtype=np.float64).ravel()
        plane_from_ray = np.linalg.inv(np.column_stack([r_ck[:, 0], r_ck[:, 1], t]))  # ray -> (x_K, y_K, 1)
        distance = abs(float(t @ r_ck[:, 2]))  # camera to plane, along the plane normal
        tilt_cos = max(abs(float(r_ck[2, 2])), 0.2)
        footprint_m = distance * self._footprint_per_m / tilt_cos
        level = 0 if footprint_m <= self._texel_m else min(_LEVELS - 1, round(math.log2(footprint_m / self._texel_m)))
        texture = self._levels[level]
        texel = self._texel_m * 2**level
        to_texel = np.array(
            [[1.0 / texel, 0.0, self._margin_m / texel - 0.5], [0.0, 1.0 / texel, self._margin_m / texel - 0.5],
             [0.0, 0.0, 1.0]]
        )
        homography = to_texel @ plane_from_ray
        # Rays that meet the plane behind the camera are kept off the board.
        # (The third row of plane_from_ray is 1 / depth along each ray.)
        rays = self._rays
        inverse_depth = plane_from_ray[2, 0] * rays[..., 0] + plane_from_ray[2, 1] * rays[..., 1] + plane_from_ray[2, 2]
        maps = cv2.perspectiveTransform(rays, homography)
        behind = (inverse_depth <= 0) | ~np.isfinite(maps[..., 0])
        maps[behind] = -1e4
        np.clip(maps, -3e4, 3e4, out=maps)
        fine = cv2.remap(texture, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=self.background)
        image = cv2.resize(fine, (self.camera.width_px, self.camera.height_px), interpolation=cv2.INTER_AREA)
        if rng is not None and self.noise_std > 0:
            image += rng.standard_normal(image.shape, dtype=np.float32) * np.float32(self.noise_std)
        np.clip(image, 0.0, 255.0, out=image)
        return np.round(image).astype(np.uint8)

    def held_pose(self, frame_index: int) -> tuple[np.ndarray, np.ndarray]:
        """The pose `BOARD_POSES` gives the board at this frame."""
        scale, *angles_and_offsets = BOARD_POSES[(frame_index // self.hold_frames) % len(BOARD_POSES)]
        return board_pose_c(self.spec, scale * filling_distance_m(self.camera, self.spec), *angles_and_offsets)

    def render(
        self,
        ground_from_body: np.ndarray,
        body_position_g_m: np.ndarray,
        rng: np.random.Generator | None = None,
        velocity_g_m_s: np.ndarray | None = None,
        angular_rate_body_rad_s: np.ndarray | None = None,
    ) -> np.ndarray:
        """The bottom camera's next frame: the board held still in front of it.

        FloorRenderer.render's signature; the drone's pose and motion play no part (no motion blur).
        """
        r_ck, t_c = self.held_pose(self.frames_rendered)
        self.frames_rendered += 1
        return self.render_pose(r_ck, t_c, rng)


def sim_board_renderer(camera: CameraModel, params: SimBoardParams) -> BoardRenderer | None:
    """The board renderer config `sim.board` asks for, or None (`kind: none`)."""
    if params.kind == "none":
        return None
    return BoardRenderer(camera, params.spec(), background=params.background, white=params.white,
                         black=params.black, noise_std=params.noise_std, hold_frames=params.hold_frames)
