"""Frames of reference and the rotations between them. Every other module uses these.

Ground frame G (also "marker frame"): origin at the marker centre on the floor; x_G along the
  marker's right edge, y_G along its top edge (as OpenCV's ArUco lays out corners), z_G up.
  Right-handed. Heights are z_G > 0. Yaw psi is the rotation of the body about z_G,
  counter-clockwise seen from above, 0 when the nose points along +x_G.
Body frame B: the drone's centre, FLU: x_B forward (nose), y_B left, z_B up.
  Attitude is Z-Y-X Euler (yaw psi, pitch theta, roll phi): R_GB = Rz(psi) Ry(theta) Rx(phi).
  Roll > 0 = right side down; pitch > 0 = nose DOWN (right-hand rule about y_B left).
Camera frame C: OpenCV's: x_C right in the image, y_C down in the image, z_C along the optical
  axis. The bottom camera looks down with image-up towards the nose, so nominally
  x_C = -y_B, y_C = -x_B, z_C = -z_B (see R_BODY_FROM_CAMERA_NOMINAL).
Drone frame D: what the AR.Drone itself reports and obeys (FRD: x forward, y right, z down;
  theta > 0 nose up, phi > 0 right side down, psi > 0 clockwise from above). Only the codec
  boundary and `body_from_drone_*` below know about it.
"""

from __future__ import annotations

import math

import numpy as np


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotate_xy(x: float, y: float, angle_rad: float) -> tuple[float, float]:
    """(x, y) turned counter-clockwise about z by the angle: rot_z(angle)[:2, :2] @ (x, y) on floats.
    The yaw turns a body-frame horizontal vector into frame G; minus the yaw turns it back."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x - s * y, s * x + c * y


def ground_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R_GB of the paper's eq. 9: V_G = R(psi) R(theta) R(phi) V_B."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def euler_from_ground_from_body(rotation: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R_GB, the paper's eqs. 16-17 (atan2 for full quadrants)."""
    r = rotation
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2]))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def wrap_angle(angle_rad: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# Columns are the camera axes expressed in the body frame.
R_BODY_FROM_CAMERA_NOMINAL = np.array(
    [
        [0.0, -1.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0],
    ]
)


def body_from_drone_attitude(theta_rad: float, phi_rad: float, psi_rad: float) -> tuple[float, float, float]:
    """The drone's (theta, phi, psi) in frame D to (roll, pitch, yaw) in frame B."""
    return phi_rad, -theta_rad, -psi_rad


def body_from_drone_vector(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A vector in FRD (the drone's velocities) to FLU."""
    return x, -y, -z
