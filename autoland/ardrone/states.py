"""The AR.Drone 2.0's own vocabulary for what it is doing: the navdata state word, the demo
option's control state, and the one rule each for airborne, landed and emergency.

Pure: integers in, enums and booleans out. Every other module asks here instead of testing bits
or control-state numbers itself (docs/protocol.md, section 2).
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class DroneState(IntFlag):
    """The 32-bit state word of every navdata header."""

    FLYING = 1 << 0
    VIDEO = 1 << 1
    VISION = 1 << 2
    CONTROL = 1 << 3  # 0 euler angles control, 1 angular speed control
    ALTITUDE = 1 << 4  # altitude control active
    USER_FEEDBACK = 1 << 5  # start button state
    COMMAND_ACK = 1 << 6  # a CONFIG was received; cleared by AT*CTRL=5
    CAMERA_READY = 1 << 7
    TRAVELLING = 1 << 8
    USB = 1 << 9
    NAVDATA_DEMO = 1 << 10
    NAVDATA_BOOTSTRAP = 1 << 11
    MOTORS_PROBLEM = 1 << 12
    COM_LOST = 1 << 13
    SOFTWARE_FAULT = 1 << 14
    BATTERY_LOW = 1 << 15
    USER_EMERGENCY = 1 << 16
    TIMER_ELAPSED = 1 << 17
    MAGNETO_NEEDS_CALIB = 1 << 18
    ANGLES_OUT_OF_RANGE = 1 << 19
    TOO_MUCH_WIND = 1 << 20
    ULTRASOUND_DEAF = 1 << 21
    CUTOUT = 1 << 22
    PIC_VERSION_OK = 1 << 23
    ATCODEC_THREAD = 1 << 24
    NAVDATA_THREAD = 1 << 25
    VIDEO_THREAD = 1 << 26
    ACQUISITION_THREAD = 1 << 27
    CTRL_WATCHDOG = 1 << 28
    ADC_WATCHDOG = 1 << 29
    COM_WATCHDOG = 1 << 30
    EMERGENCY = 1 << 31


def state_flag_names(state: int) -> list[str]:
    """Names of the bits set in a state word, lowest bit first."""
    return [str(DroneState(1 << bit).name) for bit in range(32) if state >> bit & 1]


class CtrlState(IntEnum):
    """Major control state, the high 16 bits of the demo option's ctrl_state.

    A value the firmware is not known to send decodes as UNKNOWN, never as an error: a malformed
    datagram must not take the station down."""

    UNKNOWN = -1
    DEFAULT = 0
    INIT = 1
    LANDED = 2
    FLYING = 3
    HOVERING = 4
    TEST = 5
    TAKING_OFF = 6
    GOTO_FIX = 7
    LANDING = 8
    LOOPING = 9

    @classmethod
    def _missing_(cls, value: object) -> CtrlState:
        return cls.UNKNOWN

    @property
    def label(self) -> str:
        """The name an operator reads: "taking off", "go-to-fix", ..."""
        return _LABELS[self]


_LABELS = {
    CtrlState.UNKNOWN: "unknown",
    CtrlState.DEFAULT: "default",
    CtrlState.INIT: "init",
    CtrlState.LANDED: "landed",
    CtrlState.FLYING: "flying",
    CtrlState.HOVERING: "hovering",
    CtrlState.TEST: "test",
    CtrlState.TAKING_OFF: "taking off",
    CtrlState.GOTO_FIX: "go-to-fix",
    CtrlState.LANDING: "landing",
    CtrlState.LOOPING: "looping",
}

# Control states in which the drone holds itself in the air under its own control.
AIRBORNE_CTRL_STATES = frozenset({CtrlState.FLYING, CtrlState.HOVERING, CtrlState.GOTO_FIX, CtrlState.LOOPING})


def ctrl_state_of(major: int) -> CtrlState:
    """The CtrlState of a demo option's major value (UNKNOWN for any other value)."""
    return CtrlState(major)


def is_airborne(state_word: int, ctrl: CtrlState | None) -> bool:
    """The drone flies: an airborne control state, or the FLYING bit while it is neither landed
    nor still taking off. Without a demo option (ctrl None) the FLYING bit alone decides."""
    if ctrl is None:
        return bool(state_word & DroneState.FLYING)
    if ctrl in AIRBORNE_CTRL_STATES:
        return True
    return bool(state_word & DroneState.FLYING) and ctrl not in (CtrlState.LANDED, CtrlState.TAKING_OFF)


def is_landed(state_word: int, ctrl: CtrlState | None) -> bool:
    """The drone is on the ground: the landed control state with the FLYING bit clear. Without a
    demo option (ctrl None) the FLYING bit alone decides."""
    if state_word & DroneState.FLYING:
        return False
    return ctrl is None or ctrl is CtrlState.LANDED


def is_emergency(state_word: int) -> bool:
    """The firmware has cut the motors (or will refuse to start them) until an emergency reset."""
    return bool(state_word & DroneState.EMERGENCY)
