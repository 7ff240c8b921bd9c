"""Navdata (UDP 5554): one datagram <-> typed, frozen records, field by field.

Layout (docs/protocol.md, section 2; SDK 2.0 navdata_common.h): a 16-byte little-endian header
(magic 0x55667788, state word, sequence, vision flag), then options `u16 tag, u16 size` (size
counts these 4 bytes), the last being the checksum (tag 0xFFFF, size 8, the unsigned 32-bit sum
of every byte before it).

Sizes, never assumed layouts, decide: an option is decoded only when its (tag, size) is a known
layout (AR.Drone 2.0 firmware; tag 27 has three); any other option, including AR.Drone 1.0's
shorter variants, is kept as `RawOption(tag, data)` and skipped by its size. Decoded options keep
the wire values in fields named after the SDK with their units (`theta_mdeg`, `altitude_mm`); SI
values (`theta_rad`, `altitude_m`) are properties computed from them, so re-encoding is exact.
Angles and velocities stay in the drone's own frame D (FRD); `autoland.frames.body_from_drone_*`
converts them. Pure: no sockets, no clock.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

from autoland.ardrone.states import DroneState
from autoland.errors import AutolandError

NAVDATA_MAGIC = 0x55667788
HEADER_SIZE = 16
CHECKSUM_TAG = 0xFFFF
CHECKSUM_SIZE = 8
MAX_NAVDATA_BYTES = 4096  # docs/protocol.md: the largest datagram the firmware sends; encode refuses more

_HEADER = struct.Struct("<IIII")
_OPTION_HEADER = struct.Struct("<HH")
_U32 = struct.Struct("<I")
_CHECKSUM_OPTION_HEADER = _OPTION_HEADER.pack(CHECKSUM_TAG, CHECKSUM_SIZE)
_MDEG_TO_RAD = math.pi / 180_000.0
_MG_TO_M_S2 = 9.80665e-3  # milli-g
_DEG_TO_RAD = math.pi / 180.0


class OptionTag(IntEnum):
    DEMO = 0
    TIME = 1
    RAW_MEASURES = 2
    PHYS_MEASURES = 3
    GYROS_OFFSETS = 4
    EULER_ANGLES = 5
    REFERENCES = 6
    TRIMS = 7
    RC_REFERENCES = 8
    PWM = 9
    ALTITUDE = 10
    VISION_RAW = 11
    VISION_OF = 12
    VISION = 13
    VISION_PERF = 14
    TRACKERS_SEND = 15
    VISION_DETECT = 16
    WATCHDOG = 17
    ADC_DATA_FRAME = 18
    VIDEO_STREAM = 19
    GAMES = 20
    PRESSURE_RAW = 21
    MAGNETO = 22
    WIND_SPEED = 23
    KALMAN_PRESSURE = 24
    HDVIDEO_STREAM = 25
    WIFI = 26
    GPS = 27  # SDK 2.0.1 calls the 12-byte variant zimmu_3000
    CHECKSUM = 0xFFFF


# Errors -----------------------------------------------------------------------------------------


class NavdataError(AutolandError, ValueError):
    """A datagram that is not valid navdata; `.offset` is the byte where the problem is."""

    def __init__(self, message: str, offset: int | None = None) -> None:
        self.offset = offset
        self.detail = message
        super().__init__(message if offset is None else f"{message} (byte {offset})")


class BadMagic(NavdataError):
    pass


class Truncated(NavdataError):
    pass


class OptionOverrun(NavdataError):
    """An option whose size runs past the end of the datagram."""


class BadOptionSize(NavdataError):
    """An option whose size field is below its own 4-byte header (or a checksum not 8 bytes)."""


class TrailingData(NavdataError):
    """Bytes after the checksum option, which the checksum does not cover."""


class BadChecksum(NavdataError):
    pass


# Declarative option layouts ---------------------------------------------------------------------


def _wire(code: str, count: int = 1) -> Any:
    """A dataclass field stored on the wire as `count` struct items of `code` ('s': bytes)."""
    if code == "s":
        default: Any = bytes(count)
    elif count == 1:
        default = 0.0 if code in "fd" else 0
    else:
        default = (0.0 if code in "fd" else 0,) * count
    return field(default=default, metadata={"wire": (code, count)})


@dataclass(frozen=True)
class NavdataOption:
    """Base of every decoded option; subclasses declare TAG, SIZE and their wire fields."""

    TAG: ClassVar[int]
    SIZE: ClassVar[int]
    NAME: ClassVar[str]
    _STRUCT: ClassVar[struct.Struct]
    _SPECS: ClassVar[tuple[tuple[str, str, int], ...]]
    _NAMES: ClassVar[tuple[str, ...]]
    _PLAN: ClassVar[tuple[tuple[int, int | None], ...] | None]  # None: one struct item per field

    @property
    def tag(self) -> int:
        return self.TAG

    @classmethod
    def decode(cls, body: bytes) -> NavdataOption:
        values = cls._STRUCT.unpack(body)
        if cls._PLAN is not None:
            values = tuple(values[start] if stop is None else values[start:stop] for start, stop in cls._PLAN)
        # Full navdata arrives at 200 Hz with ~500 fields: filling __dict__ at once is ~5x faster
        # than the frozen dataclass __init__ (no validation is lost: the struct already decided).
        record = object.__new__(cls)
        record.__dict__.update(zip(cls._NAMES, values, strict=False))
        return record

    def encode(self) -> bytes:
        """The option with its tag/size header."""
        flat: list[Any] = []
        for name, code, count in self._SPECS:
            value = getattr(self, name)
            if code == "s" or count == 1:
                if code == "s" and (not isinstance(value, bytes) or len(value) != count):
                    raise NavdataError(f"{type(self).__name__}.{name}: expected {count} bytes, got {value!r}")
                flat.append(value)
            else:
                if not isinstance(value, tuple) or len(value) != count:
                    raise NavdataError(f"{type(self).__name__}.{name}: expected a tuple of {count}, got {value!r}")
                flat.extend(value)
        try:
            body = self._STRUCT.pack(*flat)
        except (struct.error, OverflowError, TypeError) as exc:
            bad = _find_bad_field(self)
            raise NavdataError(f"{type(self).__name__}: cannot encode {bad}: {exc}") from None
        return _OPTION_HEADER.pack(self.TAG, self.SIZE) + body


def _find_bad_field(option: NavdataOption) -> str:
    for name, code, count in option._SPECS:
        value = getattr(option, name)
        items = value if (count > 1 and code != "s") else (value,)
        for item in items:
            try:
                struct.pack("<" + (f"{count}s" if code == "s" else code), item)
            except (struct.error, OverflowError, TypeError):
                return f"{name}={value!r}"
    return "a field"


_LAYOUTS: dict[tuple[int, int], type[NavdataOption]] = {}
_O = TypeVar("_O", bound=type[NavdataOption])

if TYPE_CHECKING:
    from typing_extensions import dataclass_transform
else:

    def dataclass_transform(**_kwargs):  # the type checker's marker only: nothing to do at run time
        return lambda decorator: decorator


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field,))
def _option(tag: int, size: int, name: str):
    """Register a layout; checks at import that the declared fields add up to the wire size."""

    def wrap(cls: _O) -> _O:
        dataclass(frozen=True)(cls)  # in place: the same class object, now a frozen dataclass
        specs = []
        plan: list[tuple[int, int | None]] = []
        fmt = "<"
        index = 0
        for f in dataclasses.fields(cls):
            code, count = f.metadata["wire"]
            specs.append((f.name, code, count))
            fmt += f"{count}s" if code == "s" else (code if count == 1 else f"{count}{code}")
            items = 1 if code == "s" else count
            plan.append((index, None) if items == 1 else (index, index + items))
            index += items
        layout = struct.Struct(fmt)
        if layout.size + 4 != size:
            raise AssertionError(f"{cls.__name__}: fields add up to {layout.size + 4} bytes, not {size}")
        cls.TAG, cls.SIZE, cls.NAME = tag, size, name
        cls._STRUCT, cls._SPECS = layout, tuple(specs)
        cls._NAMES = tuple(name for name, _, _ in specs)
        cls._PLAN = None if all(stop is None for _, stop in plan) else tuple(plan)
        _LAYOUTS[(tag, size)] = cls
        return cls

    return wrap


def _f32(x: float) -> float:
    """Round to the nearest float32, as the wire stores it (so from_si records round-trip)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _tsecdec_s(packed: int) -> float:
    """The firmware's 32-bit time: top 11 bits seconds, low 21 bits microseconds."""
    return (packed >> 21) + (packed & 0x1FFFFF) * 1e-6


# The options (SDK 2.0 navdata_common.h) ---------------------------------------------------------


@_option(0, 148, "demo")
class DemoOption(NavdataOption):
    """What every client reads, ~15 Hz in demo mode. Angles and velocities in frame D (FRD)."""

    ctrl_state: int = _wire("I")  # major << 16 | minor
    battery_pct: int = _wire("I")  # the SDK comment says mV; real packets say percent
    theta_mdeg: float = _wire("f")  # pitch, > 0 nose up
    phi_mdeg: float = _wire("f")  # roll, > 0 right side down
    psi_mdeg: float = _wire("f")  # yaw, > 0 clockwise from above
    altitude_mm: int = _wire("i")  # the SDK says cm; drivers and real flights say mm
    vx_mm_s: float = _wire("f")
    vy_mm_s: float = _wire("f")
    vz_mm_s: float = _wire("f")
    num_frames: int = _wire("I")
    # Deprecated by Parrot ("Don't use"), kept so the option re-encodes exactly.
    detection_camera_rot: tuple[float, ...] = _wire("f", 9)
    detection_camera_trans: tuple[float, ...] = _wire("f", 3)
    detection_tag_index: int = _wire("I")
    detection_camera_type: int = _wire("I")
    drone_camera_rot: tuple[float, ...] = _wire("f", 9)
    drone_camera_trans: tuple[float, ...] = _wire("f", 3)

    @classmethod
    def from_si(
        cls,
        ctrl_state_major: int,
        ctrl_state_minor: int,
        battery_pct: float,
        theta_rad: float,
        phi_rad: float,
        psi_rad: float,
        altitude_m: float,
        vx_m_s: float,
        vy_m_s: float,
        vz_m_s: float,
        num_frames: int = 0,
    ) -> DemoOption:
        """A demo option from SI values in frame D, rounded as the wire stores them."""
        for what, value in (("ctrl_state_major", ctrl_state_major), ("ctrl_state_minor", ctrl_state_minor)):
            if not 0 <= int(value) <= 0xFFFF:
                raise NavdataError(f"DemoOption.from_si: {what} must be in 0..65535, got {value!r}")
        values = (theta_rad, phi_rad, psi_rad, altitude_m, vx_m_s, vy_m_s, vz_m_s, battery_pct)
        if not all(math.isfinite(v) for v in values):
            raise NavdataError(f"DemoOption.from_si: values must be finite, got {values!r}")
        return cls(
            ctrl_state=(int(ctrl_state_major) << 16) | int(ctrl_state_minor),
            battery_pct=min(100, max(0, int(round(battery_pct)))),
            theta_mdeg=_f32(math.degrees(theta_rad) * 1000.0),
            phi_mdeg=_f32(math.degrees(phi_rad) * 1000.0),
            psi_mdeg=_f32(math.degrees(psi_rad) * 1000.0),
            altitude_mm=int(round(altitude_m * 1000.0)),
            vx_mm_s=_f32(vx_m_s * 1000.0),
            vy_mm_s=_f32(vy_m_s * 1000.0),
            vz_mm_s=_f32(vz_m_s * 1000.0),
            num_frames=int(num_frames),
        )

    @property
    def ctrl_state_major(self) -> int:
        return self.ctrl_state >> 16

    @property
    def ctrl_state_minor(self) -> int:
        return self.ctrl_state & 0xFFFF

    @property
    def theta_rad(self) -> float:
        return self.theta_mdeg * _MDEG_TO_RAD

    @property
    def phi_rad(self) -> float:
        return self.phi_mdeg * _MDEG_TO_RAD

    @property
    def psi_rad(self) -> float:
        return self.psi_mdeg * _MDEG_TO_RAD

    @property
    def altitude_m(self) -> float:
        return self.altitude_mm / 1000.0

    @property
    def vx_m_s(self) -> float:
        return self.vx_mm_s / 1000.0

    @property
    def vy_m_s(self) -> float:
        return self.vy_mm_s / 1000.0

    @property
    def vz_m_s(self) -> float:
        return self.vz_mm_s / 1000.0


@_option(1, 8, "time")
class TimeOption(NavdataOption):
    time_packed: int = _wire("I")  # top 11 bits seconds, low 21 bits microseconds

    @property
    def seconds(self) -> int:
        return self.time_packed >> 21

    @property
    def microseconds(self) -> int:
        return self.time_packed & 0x1FFFFF

    @property
    def time_s(self) -> float:
        return _tsecdec_s(self.time_packed)


@_option(2, 52, "raw_measures")
class RawMeasuresOption(NavdataOption):
    raw_accs: tuple[int, ...] = _wire("H", 3)  # filtered accelerometers, LSB
    raw_gyros: tuple[int, ...] = _wire("h", 3)  # filtered gyrometers, LSB
    raw_gyros_110: tuple[int, ...] = _wire("h", 2)  # x/y gyrometers, 110 deg/s range
    vbat_raw_mv: int = _wire("I")  # battery voltage
    us_debut_echo: int = _wire("H")
    us_fin_echo: int = _wire("H")
    us_association_echo: int = _wire("H")
    us_distance_echo: int = _wire("H")
    us_courbe_temps: int = _wire("H")
    us_courbe_valeur: int = _wire("H")
    us_courbe_ref: int = _wire("H")
    flag_echo_ini: int = _wire("H")
    nb_echo: int = _wire("H")
    sum_echo: int = _wire("I")
    alt_temp_raw_mm: int = _wire("i")  # raw ultrasound altitude
    gradient: int = _wire("h")

    @property
    def battery_v(self) -> float:
        return self.vbat_raw_mv / 1000.0

    @property
    def alt_temp_raw_m(self) -> float:
        return self.alt_temp_raw_mm / 1000.0


@_option(3, 46, "phys_measures")
class PhysMeasuresOption(NavdataOption):
    accs_temp: float = _wire("f")
    gyro_temp: int = _wire("H")
    phys_accs_mg: tuple[float, ...] = _wire("f", 3)  # milli-g
    phys_gyros_deg_s: tuple[float, ...] = _wire("f", 3)
    alim3v3: int = _wire("I")  # 3.3 V supply, LSB
    vref_epson: int = _wire("I")  # Epson gyro reference, LSB
    vref_idg: int = _wire("I")  # IDG gyro reference, LSB

    @property
    def accs_m_s2(self) -> tuple[float, float, float]:
        return tuple(a * _MG_TO_M_S2 for a in self.phys_accs_mg)  # type: ignore[return-value]

    @property
    def gyros_rad_s(self) -> tuple[float, float, float]:
        return tuple(g * _DEG_TO_RAD for g in self.phys_gyros_deg_s)  # type: ignore[return-value]


@_option(4, 16, "gyros_offsets")
class GyrosOffsetsOption(NavdataOption):
    offset_g: tuple[float, ...] = _wire("f", 3)


@_option(5, 12, "euler_angles")
class EulerAnglesOption(NavdataOption):
    theta_a_mdeg: float = _wire("f")  # from the accelerometers
    phi_a_mdeg: float = _wire("f")

    @property
    def theta_a_rad(self) -> float:
        return self.theta_a_mdeg * _MDEG_TO_RAD

    @property
    def phi_a_rad(self) -> float:
        return self.phi_a_mdeg * _MDEG_TO_RAD


@_option(6, 88, "references")
class ReferencesOption(NavdataOption):
    ref_theta_mdeg: int = _wire("i")
    ref_phi_mdeg: int = _wire("i")
    ref_theta_i: int = _wire("i")
    ref_phi_i: int = _wire("i")
    ref_pitch: int = _wire("i")
    ref_roll: int = _wire("i")
    ref_yaw: int = _wire("i")
    ref_psi_mdeg: int = _wire("i")
    vx_ref: float = _wire("f")
    vy_ref: float = _wire("f")
    theta_mod: float = _wire("f")
    phi_mod: float = _wire("f")
    k_v_x: float = _wire("f")
    k_v_y: float = _wire("f")
    k_mode: int = _wire("I")
    ui_time: float = _wire("f")
    ui_theta: float = _wire("f")
    ui_phi: float = _wire("f")
    ui_psi: float = _wire("f")
    ui_psi_accuracy: float = _wire("f")
    ui_seq: int = _wire("i")

    @property
    def ref_theta_rad(self) -> float:
        return self.ref_theta_mdeg * _MDEG_TO_RAD

    @property
    def ref_phi_rad(self) -> float:
        return self.ref_phi_mdeg * _MDEG_TO_RAD

    @property
    def ref_psi_rad(self) -> float:
        return self.ref_psi_mdeg * _MDEG_TO_RAD


@_option(7, 16, "trims")
class TrimsOption(NavdataOption):
    angular_rates_trim_r: float = _wire("f")
    euler_angles_trim_theta_mdeg: float = _wire("f")
    euler_angles_trim_phi_mdeg: float = _wire("f")

    @property
    def euler_angles_trim_theta_rad(self) -> float:
        return self.euler_angles_trim_theta_mdeg * _MDEG_TO_RAD

    @property
    def euler_angles_trim_phi_rad(self) -> float:
        return self.euler_angles_trim_phi_mdeg * _MDEG_TO_RAD


@_option(8, 24, "rc_references")
class RcReferencesOption(NavdataOption):
    rc_ref_pitch: int = _wire("i")
    rc_ref_roll: int = _wire("i")
    rc_ref_yaw: int = _wire("i")
    rc_ref_gaz: int = _wire("i")
    rc_ref_ag: int = _wire("i")


@_option(9, 76, "pwm")
class PwmOption(NavdataOption):
    motors: tuple[int, ...] = _wire("B", 4)  # PWM commands 0-255
    sat_motors: tuple[int, ...] = _wire("B", 4)
    gaz_feed_forward: float = _wire("f")
    gaz_altitude: float = _wire("f")
    altitude_integral: float = _wire("f")
    vz_ref: float = _wire("f")
    u_pitch: int = _wire("i")
    u_roll: int = _wire("i")
    u_yaw: int = _wire("i")
    yaw_u_i: float = _wire("f")
    u_pitch_planif: int = _wire("i")
    u_roll_planif: int = _wire("i")
    u_yaw_planif: int = _wire("i")
    u_gaz_planif: float = _wire("f")
    current_motors: tuple[int, ...] = _wire("H", 4)
    altitude_prop: float = _wire("f")
    altitude_der: float = _wire("f")


@_option(10, 56, "altitude")
class AltitudeOption(NavdataOption):
    altitude_vision_mm: int = _wire("i")
    altitude_vz_mm_s: float = _wire("f")
    altitude_ref_mm: int = _wire("i")
    altitude_raw_mm: int = _wire("i")
    obs_acc_z: float = _wire("f")
    obs_alt: float = _wire("f")
    obs_x: tuple[float, ...] = _wire("f", 3)
    obs_state: int = _wire("I")
    est_vb: tuple[float, ...] = _wire("f", 2)
    est_state: int = _wire("I")

    @property
    def altitude_vision_m(self) -> float:
        return self.altitude_vision_mm / 1000.0

    @property
    def altitude_vz_m_s(self) -> float:
        return self.altitude_vz_mm_s / 1000.0

    @property
    def altitude_ref_m(self) -> float:
        return self.altitude_ref_mm / 1000.0

    @property
    def altitude_raw_m(self) -> float:
        return self.altitude_raw_mm / 1000.0


@_option(11, 16, "vision_raw")
class VisionRawOption(NavdataOption):
    vision_tx_raw: float = _wire("f")
    vision_ty_raw: float = _wire("f")
    vision_tz_raw: float = _wire("f")


@_option(12, 44, "vision_of")
class VisionOfOption(NavdataOption):
    of_dx: tuple[float, ...] = _wire("f", 5)
    of_dy: tuple[float, ...] = _wire("f", 5)


@_option(13, 92, "vision")
class VisionOption(NavdataOption):
    vision_state: int = _wire("I")
    vision_misc: int = _wire("i")
    vision_phi_trim: float = _wire("f")
    vision_phi_ref_prop: float = _wire("f")
    vision_theta_trim: float = _wire("f")
    vision_theta_ref_prop: float = _wire("f")
    new_raw_picture: int = _wire("i")
    # The attitude when the picture was taken: radians, despite the SDK's milli-degree comment
    # (the firmware 2.4.7 capture reads 0.0519 beside a demo theta of 2974 mdeg).
    theta_capture: float = _wire("f")
    phi_capture: float = _wire("f")
    psi_capture: float = _wire("f")
    altitude_capture_mm: int = _wire("i")
    time_capture_packed: int = _wire("I")  # top 11 bits seconds, low 21 bits microseconds
    body_v_mm_s: tuple[float, ...] = _wire("f", 3)
    delta_phi: float = _wire("f")
    delta_theta: float = _wire("f")
    delta_psi: float = _wire("f")
    gold_defined: int = _wire("I")
    gold_reset: int = _wire("I")
    gold_x: float = _wire("f")
    gold_y: float = _wire("f")

    @property
    def theta_capture_rad(self) -> float:
        return self.theta_capture

    @property
    def phi_capture_rad(self) -> float:
        return self.phi_capture

    @property
    def psi_capture_rad(self) -> float:
        return self.psi_capture

    @property
    def altitude_capture_m(self) -> float:
        return self.altitude_capture_mm / 1000.0

    @property
    def time_capture_s(self) -> float:
        return _tsecdec_s(self.time_capture_packed)

    @property
    def body_v_m_s(self) -> tuple[float, float, float]:
        return tuple(v / 1000.0 for v in self.body_v_mm_s)  # type: ignore[return-value]


@_option(14, 108, "vision_perf")
class VisionPerfOption(NavdataOption):
    time_szo: float = _wire("f")
    time_corners: float = _wire("f")
    time_compute: float = _wire("f")
    time_tracking: float = _wire("f")
    time_trans: float = _wire("f")
    time_update: float = _wire("f")
    time_custom: tuple[float, ...] = _wire("f", 20)


@_option(15, 364, "trackers_send")
class TrackersSendOption(NavdataOption):
    locked: tuple[int, ...] = _wire("i", 30)
    point_xy: tuple[int, ...] = _wire("i", 60)  # 30 screen points, x then y

    @property
    def points(self) -> tuple[tuple[int, int], ...]:
        return tuple(zip(self.point_xy[0::2], self.point_xy[1::2], strict=False))


@_option(16, 328, "vision_detect")
class VisionDetectOption(NavdataOption):
    """The firmware's own tag detection, up to 4 results."""

    nb_detected: int = _wire("I")
    type: tuple[int, ...] = _wire("I", 4)
    xc: tuple[int, ...] = _wire("I", 4)  # 0..1000 across the image
    yc: tuple[int, ...] = _wire("I", 4)
    width: tuple[int, ...] = _wire("I", 4)
    height: tuple[int, ...] = _wire("I", 4)
    dist_cm: tuple[int, ...] = _wire("I", 4)
    orientation_angle_deg: tuple[float, ...] = _wire("f", 4)
    rotation: tuple[float, ...] = _wire("f", 36)  # 4 row-major 3x3 matrices
    translation: tuple[float, ...] = _wire("f", 12)  # 4 vectors
    camera_source: tuple[int, ...] = _wire("I", 4)

    @property
    def dist_m(self) -> tuple[float, ...]:
        return tuple(d / 100.0 for d in self.dist_cm)

    @property
    def orientation_angle_rad(self) -> tuple[float, ...]:
        return tuple(a * _DEG_TO_RAD for a in self.orientation_angle_deg)


@_option(17, 8, "watchdog")
class WatchdogOption(NavdataOption):
    watchdog: int = _wire("i")


@_option(18, 40, "adc_data_frame")
class AdcDataFrameOption(NavdataOption):
    version: int = _wire("I")
    data_frame: bytes = _wire("s", 32)


@_option(19, 65, "video_stream")
class VideoStreamOption(NavdataOption):
    quant: int = _wire("B")  # quantizer of the last encoded frame, 1..31
    frame_size: int = _wire("I")  # bytes
    frame_number: int = _wire("I")
    atcmd_ref_seq: int = _wire("I")
    atcmd_mean_ref_gap_ms: int = _wire("I")
    atcmd_var_ref_gap: float = _wire("f")
    atcmd_ref_quality: int = _wire("I")
    out_bitrate: int = _wire("I")  # measured throughput of the video TCP socket
    desired_bitrate: int = _wire("I")
    data: tuple[int, ...] = _wire("i", 5)
    tcp_queue_level: int = _wire("I")
    fifo_queue_level: int = _wire("I")

    @property
    def atcmd_mean_ref_gap_s(self) -> float:
        return self.atcmd_mean_ref_gap_ms / 1000.0


@_option(20, 12, "games")
class GamesOption(NavdataOption):
    double_tap_counter: int = _wire("I")
    finish_line_counter: int = _wire("I")


@_option(21, 18, "pressure_raw")
class PressureRawOption(NavdataOption):
    up: int = _wire("i")  # barometer raw pressure
    ut: int = _wire("h")  # barometer raw temperature
    temperature_meas: int = _wire("i")  # 0.1 degC
    pressure_meas_pa: int = _wire("i")

    @property
    def temperature_c(self) -> float:
        return self.temperature_meas / 10.0

    @property
    def pressure_pa(self) -> float:
        return float(self.pressure_meas_pa)


@_option(22, 75, "magneto")
class MagnetoOption(NavdataOption):
    mx: int = _wire("h")
    my: int = _wire("h")
    mz: int = _wire("h")
    magneto_raw_mg: tuple[float, ...] = _wire("f", 3)  # body frame, milli-gauss
    magneto_rectified: tuple[float, ...] = _wire("f", 3)
    magneto_offset: tuple[float, ...] = _wire("f", 3)
    heading_unwrapped_deg: float = _wire("f")
    heading_gyro_unwrapped_deg: float = _wire("f")
    heading_fusion_unwrapped_deg: float = _wire("f")
    magneto_calibration_ok: int = _wire("B")
    magneto_state: int = _wire("I")
    magneto_radius: float = _wire("f")
    error_mean: float = _wire("f")
    error_var: float = _wire("f")

    @property
    def heading_unwrapped_rad(self) -> float:
        return self.heading_unwrapped_deg * _DEG_TO_RAD

    @property
    def heading_gyro_unwrapped_rad(self) -> float:
        return self.heading_gyro_unwrapped_deg * _DEG_TO_RAD

    @property
    def heading_fusion_unwrapped_rad(self) -> float:
        return self.heading_fusion_unwrapped_deg * _DEG_TO_RAD

    @property
    def magneto_raw_t(self) -> tuple[float, float, float]:
        return tuple(m * 1e-7 for m in self.magneto_raw_mg)  # type: ignore[return-value]  # 1 mG = 1e-7 T


@_option(23, 56, "wind_speed")
class WindSpeedOption(NavdataOption):
    wind_speed_m_s: float = _wire("f")
    wind_angle_rad: float = _wire("f")  # direction in the North-East frame
    wind_compensation_theta: float = _wire("f")
    wind_compensation_phi: float = _wire("f")
    state_x: tuple[float, ...] = _wire("f", 6)
    magneto_debug: tuple[float, ...] = _wire("f", 3)


@_option(24, 72, "kalman_pressure")
class KalmanPressureOption(NavdataOption):
    offset_pressure: float = _wire("f")
    est_z: float = _wire("f")
    est_zdot: float = _wire("f")
    est_bias_pwm: float = _wire("f")
    est_biais_pression: float = _wire("f")
    offset_us: float = _wire("f")
    prediction_us: float = _wire("f")
    cov_alt: float = _wire("f")
    cov_pwm: float = _wire("f")
    cov_vitesse: float = _wire("f")
    bool_effet_sol: int = _wire("i")  # ground effect
    somme_inno: float = _wire("f")
    flag_rejet_us: int = _wire("i")
    u_multisinus: float = _wire("f")
    gaz_altitude: float = _wire("f")
    flag_multisinus: int = _wire("i")
    flag_multisinus_debut: int = _wire("i")


@_option(25, 32, "hdvideo_stream")
class HdVideoStreamOption(NavdataOption):
    hdvideo_state: int = _wire("I")
    storage_fifo_nb_packets: int = _wire("I")
    storage_fifo_size: int = _wire("I")
    usbkey_size_kb: int = _wire("I")
    usbkey_freespace_kb: int = _wire("I")
    frame_number: int = _wire("I")
    usbkey_remaining_time_s: int = _wire("I")


@_option(26, 8, "wifi")
class WifiOption(NavdataOption):
    link_quality: int = _wire("I")


@_option(27, 12, "zimmu_3000")
class Zimmu3000Option(NavdataOption):
    """Tag 27 in SDK 2.0.1 firmware (before GPS)."""

    vzimmu_lsb: int = _wire("i")
    vzfind: float = _wire("f")


@_option(27, 216, "gps")
class GpsOption(NavdataOption):
    """Tag 27 from firmware 2.4 (Flight Recorder GPS), 216-byte layout (node-ar-drone)."""

    latitude_deg: float = _wire("d")
    longitude_deg: float = _wire("d")
    elevation_m: float = _wire("d")
    hdop: float = _wire("d")
    data_available: int = _wire("i")
    zero_validated: int = _wire("i")
    wpt_validated: int = _wire("i")
    lat0_deg: float = _wire("d")
    lon0_deg: float = _wire("d")
    lat_fuse_deg: float = _wire("d")
    lon_fuse_deg: float = _wire("d")
    gps_state: int = _wire("I")
    x_traj: float = _wire("f")
    x_ref: float = _wire("f")
    y_traj: float = _wire("f")
    y_ref: float = _wire("f")
    theta_p: float = _wire("f")
    phi_p: float = _wire("f")
    theta_i: float = _wire("f")
    phi_i: float = _wire("f")
    theta_d: float = _wire("f")
    phi_d: float = _wire("f")
    vdop: float = _wire("d")
    pdop: float = _wire("d")
    speed: float = _wire("f")
    last_frame_timestamp_packed: int = _wire("I")
    degree: float = _wire("f")
    degree_mag: float = _wire("f")
    ehpe: float = _wire("f")
    ehve: float = _wire("f")
    c_n0: float = _wire("f")
    nb_satellites: int = _wire("I")
    channels: tuple[int, ...] = _wire("B", 24)  # 12 (satellite id, C/N0) pairs
    gps_plugged: int = _wire("i")
    ephemeris_status: int = _wire("I")
    vx_traj: float = _wire("f")
    vy_traj: float = _wire("f")
    firmware_status: int = _wire("I")

    @property
    def latitude_rad(self) -> float:
        return self.latitude_deg * _DEG_TO_RAD

    @property
    def longitude_rad(self) -> float:
        return self.longitude_deg * _DEG_TO_RAD

    @property
    def last_frame_timestamp_s(self) -> float:
        return _tsecdec_s(self.last_frame_timestamp_packed)

    @property
    def satellite_channels(self) -> tuple[tuple[int, int], ...]:
        return tuple(zip(self.channels[0::2], self.channels[1::2], strict=False))


@_option(27, 480, "gps")
class GpsExtendedOption(GpsOption):
    """Tag 27 from firmware 2.4.7: the 216-byte layout then more (paparazzi's at_com.h)."""

    unknown_216: bytes = _wire("s", 92)
    gps_time_s: float = _wire("d")  # time of week
    week: int = _wire("H")
    gps_fix: int = _wire("B")
    num_satellites: int = _wire("B")
    unknown_320: bytes = _wire("s", 24)
    ned_velocity: tuple[float, ...] = _wire("d", 3)
    position_accuracy: tuple[float, ...] = _wire("d", 3)
    speed_accuracy: float = _wire("f")
    time_accuracy: float = _wire("f")
    unknown_400: bytes = _wire("s", 72)
    temperature: float = _wire("f")
    pressure: float = _wire("f")


@dataclass(frozen=True)
class RawOption:
    """An option kept as bytes: an unknown tag, or a known tag whose size is not a known layout
    (AR.Drone 1.0). `data` is the body after the 4-byte tag/size header."""

    tag: int
    data: bytes

    @property
    def name(self) -> str:
        try:
            return OptionTag(self.tag).name.lower()
        except ValueError:
            return f"tag_{self.tag}"

    def encode(self) -> bytes:
        if not 0 <= self.tag < CHECKSUM_TAG:
            raise NavdataError(f"RawOption tag must be in 0..65534, got {self.tag!r}")
        if len(self.data) > 0xFFFF - 4:
            raise NavdataError(f"RawOption tag {self.tag}: {len(self.data)} bytes do not fit a u16 size")
        return _OPTION_HEADER.pack(self.tag, 4 + len(self.data)) + bytes(self.data)


AnyOption = NavdataOption | RawOption


def option_layouts() -> dict[tuple[int, int], type[NavdataOption]]:
    """Every known (tag, size) and the record it decodes to."""
    return dict(_LAYOUTS)


def _full_mode_layouts() -> dict[int, type[NavdataOption]]:
    tags = {tag for tag, _ in _LAYOUTS}
    layouts = {}
    for tag in sorted(tags):
        sizes = sorted(size for t, size in _LAYOUTS if t == tag)
        layouts[tag] = _LAYOUTS[(tag, sizes[-1])]  # tag 27: firmware 2.4.7's 480-byte GPS option
    return layouts


# The options a firmware-2.4 drone sends in full mode with general:navdata_options unset: every
# tag 0-27, each with the layout (size) of the firmware 2.4.7 capture (docs/protocol.md, section 2).
FULL_MODE_LAYOUTS: dict[int, type[NavdataOption]] = _full_mode_layouts()
FULL_MODE_OPTIONS_MASK = sum(1 << tag for tag in FULL_MODE_LAYOUTS)


def decode_option(tag: int, body: bytes) -> AnyOption:
    """One option body (without its header) by tag and size; unknown layouts stay raw."""
    layout = _LAYOUTS.get((tag, len(body) + 4))
    if layout is None:
        return RawOption(tag, bytes(body))
    return layout.decode(body)


# The datagram -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Navdata:
    """One navdata datagram. `options` are in packet order, the checksum option excluded."""

    state: DroneState
    sequence: int
    vision_flag: int
    options: tuple[AnyOption, ...] = ()
    checksum_ok: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.state, DroneState):
            object.__setattr__(self, "state", DroneState(int(self.state) & 0xFFFFFFFF))
        if not isinstance(self.options, tuple):
            object.__setattr__(self, "options", tuple(self.options))

    @property
    def demo(self) -> DemoOption | None:
        found = self.option(DemoOption)
        return found if isinstance(found, DemoOption) else None

    def option(self, tag_or_type: int | type) -> AnyOption | None:
        """The first option with this tag (int) or of this record type, or None."""
        for opt in self.options:
            if isinstance(tag_or_type, type):
                if isinstance(opt, tag_or_type):
                    return opt
            elif opt.tag == tag_or_type:
                return opt
        return None

    @property
    def tags(self) -> list[int]:
        return [opt.tag for opt in self.options]


def navdata_checksum(data: bytes) -> int:
    """The unsigned 32-bit sum of every byte."""
    return sum(data) & 0xFFFFFFFF


def parse_navdata(data: bytes, *, verify_checksum: bool = True) -> Navdata:
    """Decode one whole datagram. Raises only NavdataError subclasses, naming the byte offset.

    With `verify_checksum` a wrong sum raises BadChecksum before the options are walked (so any
    corrupted byte under the checksum reports as such); without it `checksum_ok` tells.
    """
    navdata, end = _parse(data, verify_checksum)
    if end != len(data):
        raise TrailingData(f"{len(data) - end} bytes after the checksum option", end)
    return navdata


def parse_navdata_stream(data: bytes, *, verify_checksum: bool = True) -> list[Navdata]:
    """Datagrams stored back to back (a capture file): each ends with its checksum option."""
    result = []
    offset = 0
    view = memoryview(data)
    while offset < len(data):
        try:
            navdata, end = _parse(view[offset:], verify_checksum, whole=False)
        except NavdataError as exc:
            if exc.offset is not None:
                raise type(exc)(exc.detail, offset + exc.offset) from None
            raise
        result.append(navdata)
        offset += end
    return result


def _parse(data: bytes, verify: bool, whole: bool = True) -> tuple[Navdata, int]:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise NavdataError(f"navdata must be bytes, got {type(data).__name__}")
    data = bytes(data)
    size = len(data)
    if size < HEADER_SIZE:
        raise Truncated(f"navdata header needs {HEADER_SIZE} bytes, datagram has {size}", size)
    magic, state, sequence, vision_flag = _HEADER.unpack_from(data)
    if magic != NAVDATA_MAGIC:
        raise BadMagic(f"bad navdata magic 0x{magic:08x}, expected 0x{NAVDATA_MAGIC:08x}", 0)
    verified_at = None
    if verify and whole and size >= HEADER_SIZE + CHECKSUM_SIZE and data[-8:-4] == _CHECKSUM_OPTION_HEADER:
        verified_at = size - CHECKSUM_SIZE
        _check_sum(data, verified_at)

    options: list[AnyOption] = []
    offset = HEADER_SIZE
    checksum_at: int | None = None
    while offset < size:
        if size - offset < 4:
            raise Truncated(f"option header needs 4 bytes, {size - offset} left", offset)
        tag, option_size = _OPTION_HEADER.unpack_from(data, offset)
        if option_size < 4:
            raise BadOptionSize(f"option tag {tag} has size {option_size}, below its 4-byte header", offset)
        if offset + option_size > size:
            raise OptionOverrun(
                f"option tag {tag} of {option_size} bytes runs {offset + option_size - size} bytes "
                f"past the end of the {size}-byte datagram",
                offset,
            )
        if tag == CHECKSUM_TAG:
            if option_size != CHECKSUM_SIZE:
                raise BadOptionSize(f"checksum option has size {option_size}, expected {CHECKSUM_SIZE}", offset)
            checksum_at = offset
            offset += option_size
            break
        options.append(decode_option(tag, data[offset + 4 : offset + option_size]))
        offset += option_size

    checksum_ok = False
    if checksum_at is None:
        if verify:
            raise Truncated("datagram ends before its checksum option (tag 0xFFFF)", size)
    elif verify:
        if checksum_at != verified_at:
            _check_sum(data, checksum_at)
        checksum_ok = True
    else:
        checksum_ok = navdata_checksum(data[:checksum_at]) == _U32.unpack_from(data, checksum_at + 4)[0]
    return Navdata(DroneState(state), sequence, vision_flag, tuple(options), checksum_ok), offset


def _check_sum(data: bytes, checksum_at: int) -> None:
    expected = navdata_checksum(data[:checksum_at])
    found = _U32.unpack_from(data, checksum_at + 4)[0]
    if found != expected:
        raise BadChecksum(f"navdata checksum {found} does not match the byte sum {expected}", checksum_at)


def encode_navdata(navdata: Navdata) -> bytes:
    """The datagram for `navdata`, with a correct checksum (its `checksum_ok` is not consulted)."""
    for what, value in (("sequence", navdata.sequence), ("vision_flag", navdata.vision_flag)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFFFFFFFF:
            raise NavdataError(f"Navdata.{what} must be a u32, got {value!r}")
    parts = [_HEADER.pack(NAVDATA_MAGIC, int(navdata.state) & 0xFFFFFFFF, navdata.sequence, navdata.vision_flag)]
    for opt in navdata.options:
        if not isinstance(opt, (NavdataOption, RawOption)):
            raise NavdataError(f"not a navdata option: {opt!r}")
        parts.append(opt.encode())
    body = b"".join(parts)
    datagram = body + _OPTION_HEADER.pack(CHECKSUM_TAG, CHECKSUM_SIZE) + _U32.pack(navdata_checksum(body))
    if len(datagram) > MAX_NAVDATA_BYTES:
        raise NavdataError(f"navdata of {len(datagram)} bytes exceeds the {MAX_NAVDATA_BYTES}-byte maximum")
    return datagram


def demo_navdata_bytes(
    state: int, sequence: int, demo: DemoOption, vision_flag: int = 1, extra_options: Iterable[AnyOption] = ()
) -> bytes:
    """A demo-mode datagram as the firmware sends it: header, demo, extra options, checksum."""
    return encode_navdata(Navdata(DroneState(state & 0xFFFFFFFF), sequence, vision_flag, (demo, *extra_options)))


def bootstrap_navdata_bytes(state: int, sequence: int, vision_flag: int = 0) -> bytes:
    """The 24-byte datagram of a drone in bootstrap mode: header and checksum only."""
    return encode_navdata(Navdata(DroneState(state & 0xFFFFFFFF), sequence, vision_flag, ()))


def option_to_dict(opt: AnyOption) -> dict[str, Any]:
    """The wire fields of an option (raw options: tag and hex data), for JSON and logs."""
    if isinstance(opt, RawOption):
        return {"tag": opt.tag, "name": opt.name, "raw": opt.data.hex()}
    result: dict[str, Any] = {"tag": opt.TAG, "name": opt.NAME}
    for f in dataclasses.fields(opt):
        value = getattr(opt, f.name)
        if isinstance(value, bytes):
            value = value.hex()
        elif isinstance(value, tuple):
            value = list(value)
        result[f.name] = value
    return result
