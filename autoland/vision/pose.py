"""The drone's pose in the ground (marker) frame from one detected marker (paper, section 3.2.2).

solvePnP gives the marker's pose in the camera, x_C = R_CG x_G + t (the paper's R_G, T_G of
eq. 11). Eqs. 13-15 invert it: the camera's rotation in G is R_GC = R_CG^T and its optical centre
is c_G = -R_CG^T t (eq. 16's x, y, z). The body follows through the mounting:
R_GB = R_GC R_CB with R_CB = CameraModel.body_from_camera^T, and the body origin is
c_G - R_GB o_B (o_B = the camera offset in the body). Eqs. 16-17 are then applied to R_GB
(autoland.frames.euler_from_ground_from_body), not to the camera's rotation, so the drone's
roll, pitch and yaw come out right whatever the mounting.

A flat square has two pose solutions that explain the corners almost equally well (the second
flips the tilt about the line of sight). IPPE returns both; EPnP returns one, and we construct
the other (see `_mirrored`). With a navdata roll/pitch hint the solution whose tilt agrees with
the IMU is chosen; otherwise the solver's own best.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from autoland.errors import AutolandError
from autoland.frames import euler_from_ground_from_body, ground_from_body, rot_z
from autoland.types import MarkerFix
from autoland.vision.camera import CameraModel
from autoland.vision.detector import Detection
from autoland.vision.params import MarkerParams, VisionParams

SOLVERS = {"epnp": cv2.SOLVEPNP_EPNP, "ippe_square": cv2.SOLVEPNP_IPPE_SQUARE}
_IDENTITY = np.eye(3)
_RETRY_TURN_RAD = 0.3
_ZERO3 = np.zeros(3)
_SQRT2 = math.sqrt(2.0)


def _transpose3(m: list) -> list:
    return [[m[0][0], m[1][0], m[2][0]], [m[0][1], m[1][1], m[2][1]], [m[0][2], m[1][2], m[2][2]]]


def _mul3(a: list, b: list) -> list:
    """a b for 3x3 matrices as nested lists."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return [
        [a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22],
        [a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22],
        [a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22],
    ]


def _apply3(m: Sequence, v: Sequence) -> list:
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    v0, v1, v2 = v
    return [m00 * v0 + m01 * v1 + m02 * v2, m10 * v0 + m11 * v1 + m12 * v2, m20 * v0 + m21 * v1 + m22 * v2]


def _ground_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list:
    """autoland.frames.ground_from_body, R(psi) R(theta) R(phi), written out on floats."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _hinted_up(hint: tuple[float, float]) -> tuple[float, float, float]:
    """z_G in B for the navdata roll and pitch: row 2 of R(theta) R(phi) (independent of yaw)."""
    cr, sr = math.cos(hint[0]), math.sin(hint[0])
    cp, sp = math.cos(hint[1]), math.sin(hint[1])
    return -sp, cp * sr, cp * cr


def _tilt_disagreement(r_cg: list, body_from_camera: list, hinted: tuple[float, float, float]) -> float:
    """_tilt_disagreement_rad of a solution given as R_CG: z_G in B, row 2 of R_GB = R_CG^T R_CB,
    is R_BC applied to R_CG's last column."""
    up = _apply3(body_from_camera, (r_cg[0][2], r_cg[1][2], r_cg[2][2]))
    dot = up[0] * hinted[0] + up[1] * hinted[1] + up[2] * hinted[2]
    return math.acos(max(-1.0, min(1.0, dot)))


def _rotation_matrix(rvec: list) -> list:
    """cv2.Rodrigues of a rotation vector on floats (to rounding): R = cos I + (1 - cos) k k^T + sin [k]x."""
    rx, ry, rz = rvec
    theta = math.sqrt(rx * rx + ry * ry + rz * rz)
    if theta < 1e-12:
        return [[1.0, -rz, ry], [rz, 1.0, -rx], [-ry, rx, 1.0]]
    kx, ky, kz = rx / theta, ry / theta, rz / theta
    c, s = math.cos(theta), math.sin(theta)
    c1 = 1.0 - c
    xy, xz, yz = c1 * kx * ky, c1 * kx * kz, c1 * ky * kz
    return [
        [c + c1 * kx * kx, xy - s * kz, xz + s * ky],
        [xy + s * kz, c + c1 * ky * ky, yz - s * kx],
        [xz - s * ky, yz + s * kx, c + c1 * kz * kz],
    ]


def _matrix(rvec: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


def _rodrigues(matrix: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(matrix)[0].reshape(3)


class PoseError(AutolandError, ValueError):
    """No physically valid pose for these corners (degenerate quad, marker behind the camera)."""


def marker_object_points(size_m: float) -> np.ndarray:
    """The marker's corners in G, in ArUco's order (as SOLVEPNP_IPPE_SQUARE requires)."""
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class GroundPose:
    """Eqs. 13-17 applied to one marker-in-camera pose."""

    camera_from_ground: np.ndarray  # R_CG (the paper's R_G)
    translation_camera_m: np.ndarray  # t: G's origin (the marker centre) in C (the paper's T_G)
    camera_position_g_m: np.ndarray  # eq. 16: -R_CG^T t
    ground_from_body: np.ndarray  # R_GB
    position_g_m: np.ndarray  # body origin in G
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


def ground_pose(camera_from_ground: np.ndarray, translation_camera_m: np.ndarray, camera: CameraModel) -> GroundPose:
    """Eqs. 13-17 plus the camera mounting: the body's pose in G from the marker's pose in C."""
    r_cg = np.asarray(camera_from_ground, dtype=np.float64)
    t = np.asarray(translation_camera_m, dtype=np.float64).reshape(3)
    r_gc = r_cg.T  # eq. 14: R_C = R_G^T
    camera_position = -r_gc @ t  # eq. 14: T_C = -R_G^T T_G
    r_gb = r_gc @ camera.body_from_camera.T
    position = camera_position - r_gb @ camera.camera_offset_body_m
    roll, pitch, yaw = euler_from_ground_from_body(r_gb)  # eqs. 16-17
    return GroundPose(r_cg, t, camera_position, r_gb, position, roll, pitch, yaw)


@dataclass(frozen=True)
class PoseCandidate:
    rvec: np.ndarray  # (3,) Rodrigues of R_CG
    tvec: np.ndarray  # (3,)
    reprojection_error_px: float  # RMS over the four corners, distorted pixels
    pose: GroundPose


def _tilt_disagreement_rad(r_gb: np.ndarray, hint: tuple[float, float]) -> float:
    """Angle between the vertical seen by a candidate and the vertical of the navdata attitude."""
    up_in_body = r_gb[2, :]  # z_G expressed in B
    hinted = ground_from_body(hint[0], hint[1], 0.0)[2, :]  # independent of yaw
    return math.acos(max(-1.0, min(1.0, float(up_in_body @ hinted))))


def _mirrored(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """The other planar solution to first order: depth along the line of sight reversed.

    Rotating the marker by pi about the line of sight v through its centre and then by pi about
    its own normal maps a marker point p (relative to the centre, in C) to p - 2 v (v . p): the
    image is unchanged to first order, the tilt mirrored. On four coplanar points OpenCV's EPnP
    mostly returns the mirrored tilt itself (docs/vision.md), so this is usually the right one.
    """
    r_cg, _ = cv2.Rodrigues(rvec)
    v = tvec / np.linalg.norm(tvec)
    about_sight = 2.0 * np.outer(v, v) - np.eye(3)
    about_normal = np.diag([-1.0, -1.0, 1.0])
    mirrored, _ = cv2.Rodrigues(about_sight @ r_cg @ about_normal)
    return mirrored.reshape(3)


class PoseEstimator:
    """Marker corners -> MarkerFix, with the planar ambiguity resolved by the IMU's attitude."""

    def __init__(self, camera: CameraModel, marker: MarkerParams, vision: VisionParams):
        self.camera = camera
        self.marker = marker
        self.vision = vision
        self._flag = SOLVERS[vision.pose_solver]
        self._object = marker_object_points(marker.size_m)
        self._half_size_m = marker.size_m / 2.0
        self._body_from_camera = np.asarray(camera.body_from_camera, dtype=np.float64).tolist()  # R_BC
        self._camera_from_body = _transpose3(self._body_from_camera)  # R_CB
        self._camera_offset = np.asarray(camera.camera_offset_body_m, dtype=np.float64).tolist()
        k = camera.camera_matrix
        self._focal_px = np.array([k[0, 0], k[1, 1]])
        self._principal_px = np.array([k[0, 2], k[1, 2]])
        self._focal, self._principal = (float(k[0, 0]), float(k[1, 1])), (float(k[0, 2]), float(k[1, 2]))
        d = np.asarray(camera.distortion, dtype=np.float64).ravel().tolist()
        self._distortion5 = (d + [0.0])[:5] if len(d) in (4, 5) else None  # (k1, k2, p1, p2, k3)
        if abs(k[0, 1]) > 1e-9:
            raise ValueError("camera matrices with skew are not supported")
        self.solved = 0
        self.flips_avoided = 0  # the hint chose the solution the solver ranked second
        self.without_hint = 0

    def candidates(self, corners_px: np.ndarray) -> list[PoseCandidate]:
        """Both planar solutions, the solver's preferred first (distorted corners in)."""
        corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
        if not np.all(np.isfinite(corners)):
            raise PoseError("corners are not finite")
        ideal = self.camera.undistort_pixels(corners)  # pose on ideal pinhole pixels...
        normalized = (ideal - self._principal_px) / self._focal_px  # ...in normalized coordinates
        solutions = self._solve(normalized)
        if not solutions:
            # OpenCV's IPPE returns NaN on some exactly symmetric views. Turning the camera about
            # its optical axis by a known angle is exact and breaks the symmetry; undo it after.
            turn = rot_z(_RETRY_TURN_RAD)
            turned = normalized @ turn[:2, :2].T
            solutions = [(_rodrigues(turn.T @ _matrix(r)), turn.T @ t) for r, t in self._solve(turned)]
        if not solutions:
            raise PoseError("solvePnP found no solution")
        two_from_solver = len(solutions) > 1
        if not two_from_solver:  # EPnP: its mirror is the other solution (no refinement: the paper's method)
            r, t = solutions[0]
            solutions.append((_mirrored(r, t), t.copy()))
        result = []
        for r, t in solutions:
            if t[2] <= 0:  # marker behind the camera
                continue
            r_cg, _ = cv2.Rodrigues(r)
            projected, _ = cv2.projectPoints(self._object, r, t, self.camera.camera_matrix, self.camera.distortion)
            error = float(np.sqrt(np.mean(np.sum((projected.reshape(4, 2) - corners) ** 2, axis=1))))
            result.append(PoseCandidate(r, t, error, ground_pose(r_cg, t, self.camera)))
        if not result:
            raise PoseError("the marker would be behind the camera")
        if two_from_solver:  # IPPE ranks in normalized units; rank in the pixels we report
            result.sort(key=lambda c: c.reprojection_error_px)
        return result

    def _solve(self, normalized: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        try:
            count, rvecs, tvecs, _ = cv2.solvePnPGeneric(self._object, normalized, _IDENTITY, None, flags=self._flag)
        except cv2.error as exc:
            raise PoseError(f"solvePnP failed: {' '.join(str(exc).split())}") from None
        solutions = [
            (np.asarray(r, float).reshape(3), np.asarray(t, float).reshape(3))
            for r, t in zip(rvecs, tvecs, strict=True)
        ]
        return [(r, t) for r, t in solutions[:count] if np.all(np.isfinite(r)) and np.all(np.isfinite(t))]

    def choose(
        self, candidates: list[PoseCandidate], attitude_hint: tuple[float, float] | None
    ) -> tuple[PoseCandidate, bool]:
        """(chosen, flip_avoided): the hint's pick when it is given, the solver's otherwise."""
        primary = candidates[0]
        if attitude_hint is None or not self.vision.use_attitude_hint or len(candidates) < 2:
            return primary, False
        disagreement = [_tilt_disagreement_rad(c.pose.ground_from_body, attitude_hint) for c in candidates]
        best = int(np.argmin(disagreement))
        if best != 0 and disagreement[0] - disagreement[best] > self.vision.attitude_hint_margin_rad:
            return candidates[best], True
        return primary, False

    def final_pose(self, chosen: PoseCandidate, attitude_hint: tuple[float, float] | None) -> GroundPose:
        """The chosen solution, or with `position_tilt: imu` its tilt replaced by the navdata's.

        Four corners of a marker 20-50 px wide pin down where the marker is (t: its centre's ray
        and its apparent size) far better than how it is tilted; the camera position -R^T t
        turns every degree of tilt error into 1.7 % of the height sideways. The IMU's roll and
        pitch are good to a fraction of a degree, so they give the better position; yaw stays
        the solver's.
        """
        if self.vision.position_tilt != "imu" or attitude_hint is None:
            return chosen.pose
        r_gb = ground_from_body(attitude_hint[0], attitude_hint[1], chosen.pose.yaw_rad)
        r_cg = (r_gb @ self.camera.body_from_camera).T
        return ground_pose(r_cg, chosen.tvec, self.camera)

    def estimate(
        self, detection: Detection, t_capture_s: float, attitude_hint: tuple[float, float] | None = None
    ) -> MarkerFix:
        """The drone's pose in G at the frame's capture time; raises PoseError when none is valid.

        The same as candidates -> choose -> final_pose (`estimate_generic`) up to rounding
        (~1e-9 rad), computed with less: one solvePnPGeneric on the distorted corners (its own
        undistortion and reprojection errors), only the chosen one's ground pose, the 3x3
        arithmetic and the centre's projection on floats. Cases off that path (EPnP, IPPE's NaN retry, a solution behind
        the camera) take the generic one."""
        fast = (
            self._estimate_ippe(detection, t_capture_s, attitude_hint)
            if self._flag == cv2.SOLVEPNP_IPPE_SQUARE
            else None
        )
        return fast if fast is not None else self.estimate_generic(detection, t_capture_s, attitude_hint)

    def _estimate_ippe(
        self, detection: Detection, t_capture_s: float, attitude_hint: tuple[float, float] | None
    ) -> MarkerFix | None:
        corners = np.array(detection.corners_px, dtype=np.float64).reshape(4, 2)  # a copy: the fix keeps it
        if not all(map(math.isfinite, corners.ravel().tolist())):
            raise PoseError("corners are not finite")
        camera = self.camera
        # One call does candidates()' work: solvePnPGeneric undistorts the distorted corners
        # straight to normalized coordinates (the generic path goes through ideal pixels: the
        # two differ by ~1e-9 rad, rounding amplified by IPPE) and reprojects both solutions
        # through K and the distortion, returning their RMS per coordinate.
        try:
            count, rvecs, tvecs, rms = cv2.solvePnPGeneric(
                self._object, corners, camera.camera_matrix, camera.distortion, flags=self._flag
            )
        except cv2.error as exc:
            raise PoseError(f"solvePnP failed: {' '.join(str(exc).split())}") from None
        if count != 2:
            return None
        ts = (tvecs[0].ravel().tolist(), tvecs[1].ravel().tolist())
        rs = (rvecs[0].ravel().tolist(), rvecs[1].ravel().tolist())
        if not all(map(math.isfinite, [*rs[0], *rs[1], *ts[0], *ts[1]])) or ts[0][2] <= 0 or ts[1][2] <= 0:
            return None
        # candidates()' RMS over the four corners' pixel distances: sqrt(2) x OpenCV's per coordinate.
        errors = [e * _SQRT2 for e in rms.ravel().tolist()]
        # choose(): the solver ranks in normalized units, we in pixels; the hint's pick if clearly better.
        chosen = 0 if errors[0] <= errors[1] else 1
        flipped = False
        r_cg = _rotation_matrix(rs[chosen])
        if attitude_hint is not None and self.vision.use_attitude_hint:
            other = _rotation_matrix(rs[1 - chosen])
            hinted = _hinted_up(attitude_hint)
            first = _tilt_disagreement(r_cg, self._body_from_camera, hinted)
            second = _tilt_disagreement(other, self._body_from_camera, hinted)
            if second < first and first - second > self.vision.attitude_hint_margin_rad:
                chosen, flipped, r_cg = 1 - chosen, True, other
        self.solved += 1
        self.flips_avoided += flipped
        self.without_hint += attitude_hint is None
        t = ts[chosen]
        (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = self._camera_from_body  # R_CB
        if self.vision.position_tilt == "imu" and attitude_hint is not None:
            # final_pose(): the IMU's tilt with the solver's yaw (from R_GB = R_CG^T R_CB's first
            # column), the solver's t; the camera centre -R_GB (R_BC t).
            g00 = r_cg[0][0] * b00 + r_cg[1][0] * b10 + r_cg[2][0] * b20
            g10 = r_cg[0][1] * b00 + r_cg[1][1] * b10 + r_cg[2][1] * b20
            r_gb = _ground_from_body(attitude_hint[0], attitude_hint[1], math.atan2(g10, g00))
            c0, c1, c2 = _apply3(r_gb, _apply3(self._body_from_camera, t))
        else:
            r_gb = _mul3(_transpose3(r_cg), self._camera_from_body)
            (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r_cg
            t0, t1, t2 = t
            c0, c1, c2 = (
                m00 * t0 + m10 * t1 + m20 * t2,
                m01 * t0 + m11 * t1 + m21 * t2,
                m02 * t0 + m12 * t1 + m22 * t2,
            )  # R_CG^T t
        o0, o1, o2 = _apply3(r_gb, self._camera_offset)
        (_, _, _), (r10, _, _), (r20, r21, r22) = r_gb
        r00 = r_gb[0][0]
        return MarkerFix(
            t_capture_s=float(t_capture_s),
            position_g_m=np.array((-c0 - o0, -c1 - o1, -c2 - o2)),  # eq. 14's camera centre minus the offset
            camera_position_g_m=np.array((-c0, -c1, -c2)),  # eq. 14
            roll_rad=math.atan2(r21, r22),  # eqs. 16-17, as euler_from_ground_from_body
            pitch_rad=math.atan2(-r20, math.hypot(r21, r22)),
            yaw_rad=math.atan2(r10, r00),
            corners_px=corners,
            reprojection_error_px=errors[chosen],
            center_px=self._project_centre(t),
            flip_avoided=flipped,
            t_recv_s=math.nan,  # the station sets when the frame arrived
        )

    def _project_centre(self, t: list) -> tuple[float, float]:
        """The marker centre's distorted pixel (projectPoints of t) on floats for the usual
        (k1, k2, p1, p2[, k3]) model; projectPoints for longer ones."""
        if self._distortion5 is None:
            projected = cv2.projectPoints(
                np.array([t]), _ZERO3, _ZERO3, self.camera.camera_matrix, self.camera.distortion
            )[0]
            u, v = projected.ravel().tolist()
            return u, v
        k1, k2, p1, p2, k3 = self._distortion5
        (fx, fy), (cx, cy) = self._focal, self._principal
        x, y = t[0] / t[2], t[1] / t[2]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return fx * xd + cx, fy * yd + cy

    def estimate_generic(
        self, detection: Detection, t_capture_s: float, attitude_hint: tuple[float, float] | None = None
    ) -> MarkerFix:
        """estimate() through candidates -> choose -> final_pose, as the vision benchmark scores them."""
        candidates = self.candidates(detection.corners_px)
        chosen, flipped = self.choose(candidates, attitude_hint)
        self.solved += 1
        self.flips_avoided += int(flipped)
        self.without_hint += int(attitude_hint is None)
        pose = self.final_pose(chosen, attitude_hint)
        center, _ = cv2.projectPoints(
            np.zeros((1, 3)), chosen.rvec, chosen.tvec, self.camera.camera_matrix, self.camera.distortion
        )
        cx, cy = center.reshape(2)
        return MarkerFix(
            t_capture_s=float(t_capture_s),
            position_g_m=pose.position_g_m.copy(),
            camera_position_g_m=pose.camera_position_g_m.copy(),
            roll_rad=pose.roll_rad,
            pitch_rad=pose.pitch_rad,
            yaw_rad=pose.yaw_rad,
            corners_px=np.asarray(detection.corners_px, dtype=np.float64).reshape(4, 2).copy(),
            reprojection_error_px=chosen.reprojection_error_px,
            center_px=(float(cx), float(cy)),
            flip_avoided=flipped,
        )
