"""The simulated drone's navdata datagrams, from what the simulated firmware knows (pure; the
server sends them).

Which options: those of general:navdata_options, else the firmware's default for the mode (demo:
DEMO | VISION_DETECT; full: every tag 0-27, FULL_MODE_OPTIONS), each with the layout and size of
the firmware 2.4.7 capture (`FULL_MODE_LAYOUTS`, autoland/ardrone/navdata.py: one source of truth
for the sizes). What they carry (docs/simulator.md, "Navdata options", has the table):

- the demo, vision, altitude and wind options carry the firmware's report (the world's sensors,
  delayed by its navdata delay, frame D);
- the IMU options (raw and physical measures, accelerometer euler angles, PWM) carry the true
  motion when the packet leaves: specific force and body rates differenced from the world's
  truth between two packets, in frame D;
- references (the last PCMD times the maxima the world flies with), trims (the level error FTRIM
  removes), the barometer (ISA pressure at the true height), the video stream's counters;
- zeros where nothing is simulated (GPS, magnetometer field, USB recording, games, trackers,
  the firmware's own tag detection: it looks for its roundel and stripes, not ArUco).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autoland.ardrone.navdata import (
    FULL_MODE_LAYOUTS,
    FULL_MODE_OPTIONS_MASK,
    AltitudeOption,
    AnyOption,
    DemoOption,
    EulerAnglesOption,
    KalmanPressureOption,
    MagnetoOption,
    Navdata,
    OptionTag,
    PhysMeasuresOption,
    PressureRawOption,
    PwmOption,
    RawMeasuresOption,
    RawOption,
    ReferencesOption,
    TimeOption,
    TrimsOption,
    VideoStreamOption,
    VisionOption,
    WindSpeedOption,
    bootstrap_navdata_bytes,
    encode_navdata,
)
from autoland.ardrone.states import CtrlState, DroneState
from autoland.types import PilotCommand

if TYPE_CHECKING:
    from autoland.sim.world import NavdataReport, SimTruth

VISION_FLAG = 1  # as real demo packets carry it
FULL_MODE_OPTIONS = FULL_MODE_OPTIONS_MASK  # full mode with general:navdata_options unset: tags 0-27
# Config keys the world flies with (autoland/sim/world.py SimWorld.set_config); a refusal is logged.
FLOWN_CONFIG_KEYS = frozenset({
    "control:euler_angle_max", "control:control_vz_max", "control:control_yaw", "control:altitude_max",
    "control:altitude_min", "video:video_channel",
})

_STANDARD_G_M_S2 = 9.80665  # milli-g on the wire
# Raw sensor scales: a nominal calibration, chosen near the firmware 2.4.7 capture (z reads ~2528
# at rest) and the gyro gains of a published config dump (~7e-3 rad/s and ~1.55e-3 rad/s per LSB).
_RAW_ACC_ZERO = 2048
_RAW_ACC_LSB_PER_MG = 0.5
_RAW_GYRO_DEG_S_PER_LSB = 0.401
_RAW_GYRO_110_DEG_S_PER_LSB = 0.0888
# Battery: a 3-cell LiPo read linearly from empty to full (chosen).
_VBAT_EMPTY_MV, _VBAT_FULL_MV = 10_200, 12_500
_HOVER_PWM = 170  # chosen: the PWM option's motor value at hover thrust (not measured)
_SATURATION_PWM = 255  # sat_motors, as the capture shows
_VISION_STATE = 2  # as the capture shows
# ISA sea level (the barometer option).
_ISA_PRESSURE_PA = 101_325.0
_ISA_TEMPERATURE_DECI_C = 150


@dataclass(frozen=True)
class FirmwareView:
    """What the simulated firmware knows when it builds one packet."""

    t_s: float  # the world's time
    truth: SimTruth  # now (autoland/sim/world.py)
    report: NavdataReport  # the sensors as delivered now (delayed)
    euler_angle_max_rad: float
    control_vz_max_m_s: float
    control_yaw_rad_s: float
    trim_error_rad: tuple[float, float]  # (roll, pitch), FLU
    hold_height_m: float
    ground_effect_height_m: float
    pcmd: PilotCommand | None  # the last PCMD received, None before the first
    pcmd_seq: int
    ref_seq: int
    frames_encoded: int
    last_frame_bytes: int
    gravity_m_s2: float = 9.81


@dataclass(frozen=True)
class ImuSample:
    """Specific force (mg) and body rates (deg/s), frame D (FRD)."""

    accs_mg: tuple[float, float, float] = (0.0, 0.0, -1000.0)
    gyros_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


def bootstrap_packet(state: int, sequence: int) -> bytes:
    """The 24-byte datagram of a drone in bootstrap mode."""
    return bootstrap_navdata_bytes(state, sequence)


def demo_option(report, num_frames: int = 0) -> DemoOption:
    """The demo option of a world report (frame D, SI)."""
    return DemoOption.from_si(
        report.ctrl_state_major,
        report.ctrl_state_minor,
        report.battery_pct,
        report.theta_rad,
        report.phi_rad,
        report.psi_rad,
        report.altitude_m,
        report.vx_m_s,
        report.vy_m_s,
        report.vz_m_s,
        num_frames,
    )


def pack_time(t_s: float) -> int:
    """The firmware's 32-bit time: top 11 bits seconds (wrapping after 2048 s), low 21 microseconds."""
    t_s = max(0.0, t_s)
    seconds = int(t_s) & 0x7FF
    microseconds = min(int((t_s - int(t_s)) * 1e6), 999_999)
    return (seconds << 21) | microseconds


def time_option(t_s: float) -> TimeOption:
    """Tag 1: top 11 bits seconds, low 21 bits microseconds (the seconds wrap after 2048 s)."""
    return TimeOption(time_packed=pack_time(t_s))


def _i32(x: float) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, int(round(x))))


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def _u16(x: float) -> int:
    return max(0, min(0xFFFF, int(round(x))))


def _u8(x: float) -> int:
    return max(0, min(255, int(round(x))))


def isa_pressure_pa(height_m: float) -> float:
    """The ISA pressure at `height_m` above a sea-level floor."""
    return _ISA_PRESSURE_PA * (1.0 - 2.25577e-5 * height_m) ** 5.25588


class FullNavdataBuilder:
    """Builds each datagram; keeps the previous true motion to difference it (the IMU options)."""

    def __init__(self) -> None:
        self._previous: tuple[float, np.ndarray, float, float] | None = None  # (t, velocity G, roll, pitch)
        self._imu = ImuSample()
        self._zero: dict[int, RawOption] = {}
        self._builders = {
            int(OptionTag.TIME): self._time,
            int(OptionTag.RAW_MEASURES): self._raw_measures,
            int(OptionTag.PHYS_MEASURES): self._phys_measures,
            int(OptionTag.EULER_ANGLES): self._euler_angles,
            int(OptionTag.REFERENCES): self._references,
            int(OptionTag.TRIMS): self._trims,
            int(OptionTag.PWM): self._pwm,
            int(OptionTag.ALTITUDE): self._altitude,
            int(OptionTag.VISION): self._vision,
            int(OptionTag.VIDEO_STREAM): self._video_stream,
            int(OptionTag.PRESSURE_RAW): self._pressure_raw,
            int(OptionTag.MAGNETO): self._magneto,
            int(OptionTag.WIND_SPEED): self._wind_speed,
            int(OptionTag.KALMAN_PRESSURE): self._kalman_pressure,
        }

    @property
    def imu(self) -> ImuSample:
        return self._imu

    def packet(self, view: FirmwareView, state: int, sequence: int, options_mask: int, demo_mode: bool) -> bytes:
        """A demo-mode (demo always first) or full-mode datagram with the options of `options_mask`
        (bit n = tag n), in tag order, then the checksum."""
        self._update_imu(view)
        options: list[AnyOption] = []
        for tag, layout in FULL_MODE_LAYOUTS.items():
            if tag == OptionTag.DEMO:
                if demo_mode or options_mask & 1:
                    options.append(demo_option(view.report, view.frames_encoded))
                continue
            if not options_mask >> tag & 1:
                continue
            build = self._builders.get(tag)
            options.append(build(view) if build is not None else self._zero_option(tag, layout.SIZE))
        return encode_navdata(Navdata(DroneState(state), sequence, VISION_FLAG, tuple(options)))

    def _zero_option(self, tag: int, size: int) -> RawOption:
        option = self._zero.get(tag)
        if option is None:
            option = self._zero[tag] = RawOption(tag, bytes(size - 4))
        return option

    # -- the IMU, from the true motion ------------------------------------------------------

    def _update_imu(self, view: FirmwareView) -> None:
        truth = view.truth
        velocity = np.asarray(truth.velocity_g_m_s, dtype=np.float64)
        previous, self._previous = self._previous, (view.t_s, velocity, truth.roll_rad, truth.pitch_rad)
        if previous is None or view.t_s - previous[0] <= 1e-9:
            if previous is None:
                self._imu = self._imu_from(view, np.zeros(3), 0.0, 0.0)
            return
        dt = view.t_s - previous[0]
        accel_g = (velocity - previous[1]) / dt
        roll_rate = (truth.roll_rad - previous[2]) / dt
        pitch_rate = (truth.pitch_rad - previous[3]) / dt
        self._imu = self._imu_from(view, accel_g, roll_rate, pitch_rate)

    @staticmethod
    def _imu_from(view: FirmwareView, accel_g: np.ndarray, roll_rate: float, pitch_rate: float) -> ImuSample:
        truth = view.truth
        specific_force_g = accel_g + np.array([0.0, 0.0, view.gravity_m_s2])  # G, z up
        fx, fy, fz = truth.ground_from_body.T @ specific_force_g  # B, FLU
        to_mg = 1000.0 / _STANDARD_G_M_S2
        # FLU -> FRD: (x, -y, -z); rates likewise (small-angle body rates from the Euler rates).
        return ImuSample(
            accs_mg=(fx * to_mg, -fy * to_mg, -fz * to_mg),
            gyros_deg_s=(math.degrees(roll_rate), -math.degrees(pitch_rate), -math.degrees(truth.yaw_rate_rad_s)),
        )

    # -- the options ------------------------------------------------------------------------

    def _time(self, view: FirmwareView) -> TimeOption:
        return time_option(view.t_s)

    def _raw_measures(self, view: FirmwareView) -> RawMeasuresOption:
        ax, ay, az = self._imu.accs_mg
        gx, gy, gz = self._imu.gyros_deg_s
        report = view.report
        battery = max(0.0, min(100.0, float(report.battery_pct))) / 100.0
        return RawMeasuresOption(
            raw_accs=(
                _u16(_RAW_ACC_ZERO + ax * _RAW_ACC_LSB_PER_MG),
                _u16(_RAW_ACC_ZERO - ay * _RAW_ACC_LSB_PER_MG),
                _u16(_RAW_ACC_ZERO - az * _RAW_ACC_LSB_PER_MG),
            ),
            raw_gyros=tuple(_i16(g / _RAW_GYRO_DEG_S_PER_LSB) for g in (gx, gy, gz)),
            raw_gyros_110=tuple(_i16(g / _RAW_GYRO_110_DEG_S_PER_LSB) for g in (gx, gy)),
            vbat_raw_mv=int(round(_VBAT_EMPTY_MV + (_VBAT_FULL_MV - _VBAT_EMPTY_MV) * battery)),
            alt_temp_raw_mm=_i32(report.altitude_m * 1000.0),
        )

    def _phys_measures(self, view: FirmwareView) -> PhysMeasuresOption:
        return PhysMeasuresOption(phys_accs_mg=self._imu.accs_mg, phys_gyros_deg_s=self._imu.gyros_deg_s)

    def _euler_angles(self, view: FirmwareView) -> EulerAnglesOption:
        """The attitude the accelerometer alone gives (theta from x, phi from y; FRD)."""
        ax, ay, az = self._imu.accs_mg
        return EulerAnglesOption(
            theta_a_mdeg=math.degrees(math.atan2(ax, -az)) * 1000.0,
            phi_a_mdeg=math.degrees(math.atan2(-ay, -az)) * 1000.0,
        )

    def _references(self, view: FirmwareView) -> ReferencesOption:
        """The attitude and yaw-rate references of the last PCMD (flag 1) in frame D, and the
        user inputs; the own hover's (flag 0) internal references are not modelled: zero."""
        pilot = view.pcmd
        if pilot is None:
            return ReferencesOption()
        active = not pilot.hover and int(view.truth.ctrl_state_major) == int(CtrlState.FLYING)
        emax_mdeg = math.degrees(view.euler_angle_max_rad) * 1000.0
        yaw_mdeg_s = math.degrees(view.control_yaw_rad_s) * 1000.0
        return ReferencesOption(
            # PCMD pitch < 0 = nose down = theta < 0; roll > 0 = right down = phi > 0; yaw > 0 clockwise.
            ref_theta_mdeg=_i32(pilot.pitch * emax_mdeg) if active else 0,
            ref_phi_mdeg=_i32(pilot.roll * emax_mdeg) if active else 0,
            ref_yaw=_i32(pilot.yaw * yaw_mdeg_s) if active else 0,
            ui_theta=pilot.pitch,
            ui_phi=pilot.roll,
            ui_psi=pilot.yaw,
            ui_seq=_i32(view.pcmd_seq),
            ui_time=float(view.t_s),
        )

    def _trims(self, view: FirmwareView) -> TrimsOption:
        roll_trim, pitch_trim = view.trim_error_rad
        return TrimsOption(
            euler_angles_trim_theta_mdeg=-math.degrees(pitch_trim) * 1000.0,  # FLU pitch > 0 = nose down
            euler_angles_trim_phi_mdeg=math.degrees(roll_trim) * 1000.0,
        )

    def _pwm(self, view: FirmwareView) -> PwmOption:
        """Motor PWM from the thrust the motion needs (hover thrust = `_HOVER_PWM`), zero when off;
        vz_ref (mm/s, up) is the climb rate the last PCMD asks for."""
        truth = view.truth
        thrust = 0.0
        if truth.motors_on:
            thrust = max(0.0, -self._imu.accs_mg[2] / 1000.0)  # in units of the hover thrust
        pwm = _u8(_HOVER_PWM * thrust) if truth.motors_on else 0
        pilot = view.pcmd
        vz_ref = 0.0
        if pilot is not None and not pilot.hover and int(truth.ctrl_state_major) == int(CtrlState.FLYING):
            vz_ref = pilot.gaz * view.control_vz_max_m_s * 1000.0
        return PwmOption(motors=(pwm,) * 4, sat_motors=(_SATURATION_PWM,) * 4, vz_ref=vz_ref)

    def _altitude(self, view: FirmwareView) -> AltitudeOption:
        report, truth = view.report, view.truth
        altitude_mm = _i32(report.altitude_m * 1000.0)
        hovering = int(truth.ctrl_state_major) == int(CtrlState.HOVERING)
        return AltitudeOption(
            altitude_vision_mm=altitude_mm,
            altitude_vz_mm_s=report.vz_m_s * 1000.0,  # frame D: z down, as the demo option
            altitude_ref_mm=_i32(view.hold_height_m * 1000.0) if hovering else 0,
            altitude_raw_mm=altitude_mm,
            obs_alt=float(report.altitude_m),
        )

    def _vision(self, view: FirmwareView) -> VisionOption:
        report = view.report
        return VisionOption(
            vision_state=_VISION_STATE,
            theta_capture=float(report.theta_rad),
            phi_capture=float(report.phi_rad),
            psi_capture=float(report.psi_rad),
            altitude_capture_mm=_i32(report.altitude_m * 1000.0),
            time_capture_packed=pack_time(report.t_capture_s),
            body_v_mm_s=(report.vx_m_s * 1000.0, report.vy_m_s * 1000.0, report.vz_m_s * 1000.0),
        )

    def _video_stream(self, view: FirmwareView) -> VideoStreamOption:
        return VideoStreamOption(
            frame_size=max(0, int(view.last_frame_bytes)),
            frame_number=max(0, int(view.frames_encoded)) & 0xFFFFFFFF,
            atcmd_ref_seq=max(0, int(view.ref_seq)) & 0xFFFFFFFF,
        )

    def _pressure_raw(self, view: FirmwareView) -> PressureRawOption:
        height = max(0.0, float(view.truth.position_g_m[2]))
        return PressureRawOption(temperature_meas=_ISA_TEMPERATURE_DECI_C,
                                 pressure_meas_pa=_i32(isa_pressure_pa(height)))

    def _magneto(self, view: FirmwareView) -> MagnetoOption:
        """No magnetometer field is simulated; the gyro heading is the firmware's own (demo psi)."""
        psi_deg = math.degrees(view.report.psi_rad)
        return MagnetoOption(heading_gyro_unwrapped_deg=psi_deg, heading_fusion_unwrapped_deg=psi_deg)

    def _wind_speed(self, view: FirmwareView) -> WindSpeedOption:
        """The world's true air velocity: its speed, and its direction in G (0 along x_G, counter-
        clockwise; the simulator has no north); state_x starts with the firmware's vx, vy (mm/s)."""
        wind = np.asarray(view.truth.wind_g_m_s, dtype=np.float64)
        report = view.report
        return WindSpeedOption(
            wind_speed_m_s=float(math.hypot(wind[0], wind[1])),
            wind_angle_rad=float(math.atan2(wind[1], wind[0])),
            state_x=(report.vx_m_s * 1000.0, report.vy_m_s * 1000.0, 0.0, 0.0, 0.0, 0.0),
        )

    def _kalman_pressure(self, view: FirmwareView) -> KalmanPressureOption:
        report = view.report
        return KalmanPressureOption(
            offset_pressure=_ISA_PRESSURE_PA,
            est_z=float(report.altitude_m),
            est_zdot=-float(report.vz_m_s),  # up
            bool_effet_sol=int(report.altitude_m < view.ground_effect_height_m),
        )
