"""The simulated AR.Drone 2.0: flight model, firmware behaviour, sensors and delays. Pure.

No sockets, threads or clock: the caller advances time with `step(dt_s)`. Commands take effect
`command_delay_s` after they are given; `navdata_report()` and `render_bottom()` return what the
drone would deliver now, captured `navdata_delay_s` / `video_delay_s` ago, from a short bounded
history. docs/simulator.md states the model and the source of every constant.

Frames as in autoland.frames: the truth is in G (marker frame, z up) with FLU body attitude;
PCMD values keep the drone's signs; the navdata report is in the drone's frame D.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from autoland.ardrone.states import CtrlState, DroneState
from autoland.frames import ground_from_body, wrap_angle
from autoland.sim.flight_model import GAZ_RELEASED, FlightModel, FlightState
from autoland.sim.params import ScenarioParams, SimParams
from autoland.sim.render import FloorRenderer
from autoland.types import FlightAction, PilotCommand
from autoland.vision.camera import CameraModel

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

# The contract's name for one flight's starting conditions (config `sim.scenario`).
Scenario = ScenarioParams

# State-word bits the firmware itself sets; COMMAND_ACK, NAVDATA_DEMO, BOOTSTRAP, COM_LOST and
# COM_WATCHDOG belong to the link layer: the server ORs them in.
_ALWAYS_BITS = int(
    DroneState.VIDEO
    | DroneState.VISION
    | DroneState.CAMERA_READY
    | DroneState.PIC_VERSION_OK
    | DroneState.ATCODEC_THREAD
    | DroneState.NAVDATA_THREAD
    | DroneState.VIDEO_THREAD
    | DroneState.ACQUISITION_THREAD
)
_MOTORS_BITS = int(DroneState.FLYING | DroneState.ALTITUDE)
_EMERGENCY_BITS = int(DroneState.EMERGENCY | DroneState.USER_EMERGENCY)

_HISTORY_MARGIN_S = 0.5  # kept beyond the longest delay
_HISTORY_MAX_SAMPLES = 8192  # hard bound whatever the caller's step
_PENDING_MAX = 1024  # commands in flight; at the 30 ms AT cadence a 0.1 s delay holds ~4
_CONFIG_MAX_KEYS = 256
_TAKEOFF_DONE_M = 0.05  # takeoff hands over to the hover's altitude hold this close to the top
_N_NORMALS = 15  # per substep, always the same count: the random stream stays aligned
# An ultrasound glitch lasts one reading of the sensor, which measures at 25 Hz (Bristeau et al.
# 2011, "The navigation and control technology inside the AR.Drone micro UAV").
_GLITCH_HOLD_S = 0.04
# An ultrasound outlier lasts one altitude update of the navdata, ~92 Hz (TUD's real flights).
_OUTLIER_HOLD_S = 1.0 / 92.0


class Mode(Enum):
    LANDED = "landed"
    TAKING_OFF = "taking_off"
    FLYING = "flying"  # following PCMD values (flag 1)
    HOVERING = "hovering"  # the firmware's own optical-flow hover (flag 0)
    LANDING = "landing"
    EMERGENCY = "emergency"  # motors cut: falling, or on the floor until reset


# The demo option's ctrl_state major each mode reports (plain ints, as on the wire).
_MAJOR = {
    Mode.LANDED: int(CtrlState.LANDED),
    Mode.TAKING_OFF: int(CtrlState.TAKING_OFF),
    Mode.FLYING: int(CtrlState.FLYING),
    Mode.HOVERING: int(CtrlState.HOVERING),
    Mode.LANDING: int(CtrlState.LANDING),
    Mode.EMERGENCY: int(CtrlState.DEFAULT),
}


@dataclass(frozen=True)
class SimTruth:
    """The world as it is at `t_s` (not as the drone reports it)."""

    t_s: float
    position_g_m: np.ndarray  # (3,) body origin in G
    velocity_g_m_s: np.ndarray  # (3,)
    roll_rad: float
    pitch_rad: float  # > 0 nose down (FLU)
    yaw_rad: float  # > 0 counter-clockwise from above, 0 along x_G
    yaw_rate_rad_s: float
    mode: Mode
    ctrl_state_major: int
    motors_on: bool
    airborne: bool
    emergency: bool
    battery_pct: float
    wind_g_m_s: np.ndarray  # (2,) air velocity

    @property
    def ground_from_body(self) -> np.ndarray:
        return ground_from_body(self.roll_rad, self.pitch_rad, self.yaw_rad)

    @property
    def height_m(self) -> float:
        return float(self.position_g_m[2])


@dataclass(frozen=True)
class NavdataReport:
    """The firmware's demo report, SI, frame D (the drone's own signs) plus the state word."""

    t_capture_s: float  # when the drone measured it
    state_word: int  # firmware bits only; the server adds the link bits
    ctrl_state_major: int
    ctrl_state_minor: int
    battery_pct: float
    theta_rad: float  # > 0 nose up
    phi_rad: float  # > 0 right side down
    psi_rad: float  # > 0 clockwise from above, the drone's own drifting reference
    altitude_m: float  # ultrasound
    vx_m_s: float  # optical flow, x forward
    vy_m_s: float  # y right
    vz_m_s: float  # z down

    @property
    def ctrl_state(self) -> int:
        return (self.ctrl_state_major << 16) | self.ctrl_state_minor

    def demo_kwargs(self) -> dict:
        """Keyword arguments of `DemoOption.from_si` (autoland.ardrone.navdata)."""
        return {
            "ctrl_state_major": self.ctrl_state_major,
            "ctrl_state_minor": self.ctrl_state_minor,
            "battery_pct": self.battery_pct,
            "theta_rad": self.theta_rad,
            "phi_rad": self.phi_rad,
            "psi_rad": self.psi_rad,
            "altitude_m": self.altitude_m,
            "vx_m_s": self.vx_m_s,
            "vy_m_s": self.vy_m_s,
            "vz_m_s": self.vz_m_s,
        }


@dataclass(frozen=True)
class BottomFrame:
    gray: np.ndarray  # (height, width) uint8, the stream's frame
    t_capture_s: float
    t_delivery_s: float


@dataclass(frozen=True)
class Touchdown:
    """Where and how the drone met the floor; a landing is scored on this."""

    t_s: float
    position_g_m: np.ndarray  # (3,) body origin, z = 0
    yaw_rad: float  # true heading in G
    descent_speed_m_s: float  # vertical speed at contact, > 0 downwards
    horizontal_speed_m_s: float
    # "land" (the firmware's landing), "emergency" (motors cut), "contact" (flown into it), "restart"
    # (the firmware rebooted in the air: a fall)
    cause: str

    @property
    def distance_to_marker_m(self) -> float:
        return float(math.hypot(self.position_g_m[0], self.position_g_m[1]))

    @property
    def yaw_error_rad(self) -> float:
        """Heading relative to the marker's x_G axis (the paper's alignment goal), wrapped."""
        return wrap_angle(self.yaw_rad)


class _Sample:
    """One firmware tick: truth for the renderer, measurements for navdata."""

    __slots__ = ("t", "x", "y", "z", "roll", "pitch", "yaw", "report")

    def __init__(self, t, x, y, z, roll, pitch, yaw, report):
        self.t, self.x, self.y, self.z = t, x, y, z
        self.roll, self.pitch, self.yaw = roll, pitch, yaw
        self.report = report


class SimWorld:
    """One simulated AR.Drone 2.0 over a floor with the landing marker at G's origin."""

    def __init__(self, config: AutolandConfig, seed: int, scenario: Scenario | None = None):
        self.config = config
        self.params: SimParams = config.sim
        self.scenario: Scenario = scenario if scenario is not None else self.params.scenario
        problem = self.scenario.validate()
        if problem:
            raise ValueError(f"scenario: {problem}")
        self.seed = int(seed)
        world_seq, render_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._rng = np.random.default_rng(world_seq)
        # Frames draw from their own stream, so rendering or not never changes the flight.
        self._render_rng = np.random.default_rng(render_seq)
        self._renderer = None

        p = self.params
        self._dyn = p.dynamics
        self._flight = p.flight
        self._sensors = p.sensors
        self.euler_angle_max_rad = p.euler_angle_max_rad
        self.control_vz_max_m_s = p.control_vz_max_m_s
        self.control_yaw_rad_s = p.control_yaw_rad_s
        self._model = FlightModel.from_sim_params(p)
        self.altitude_max_m = p.flight.altitude_max_m
        self.altitude_min_m = p.flight.altitude_min_m
        self.video_channel = 0
        self.config_values: dict[str, str] = {}
        self.flat_trims = 0

        sc = self.scenario
        self._t = 0.0
        x0, y0, z0 = (float(v) for v in sc.start_position_g_m)
        self._s = FlightState(x=x0, y=y0, z=z0, yaw=float(sc.start_yaw_rad))
        self._mode = Mode.LANDED if self._s.z <= 0.0 else Mode.HOVERING
        self._motors = self._mode is not Mode.LANDED
        self._emergency = False
        self._takeoff_t = 0.0
        self._hold_height_m = self._s.z  # the altitude loop's reference (own hover, gaz released)
        self._pcmd = PilotCommand.hovering()
        self._battery = float(sc.start_battery_pct)
        self._gust = [0.0, 0.0]

        # Per-flight sensor errors, scaled by noise_scale (all zero at noise_scale 0).
        s, k = self._sensors, sc.noise_scale
        draws = self._rng.standard_normal(8).tolist()
        self._flow_bias = [k * s.flow_bias_m_s * draws[0], k * s.flow_bias_m_s * draws[1]]
        self._flow_scale = [
            s.flow_scale * (1.0 + k * s.flow_scale_error * draws[2]),
            s.flow_scale * (1.0 + k * s.flow_scale_error * draws[3]),
        ]
        self._yaw_drift_rate = s.yaw_drift_offset_rad_s + k * s.yaw_drift_rad_s * draws[4]
        self._trim = [k * s.trim_error_rad * draws[5], k * s.trim_error_rad * draws[6]]  # roll, pitch
        self._yaw_drift = 0.0
        self._flow_meas = (0.0, 0.0, 0.0)  # body FLU, what the firmware's hover loop sees
        self._height_lagged = self._s.z  # the ultrasound's reading before noise (first-order lag)
        self._outlier_until_t = -math.inf
        self._outlier_offset_m = 0.0
        self.height_outliers = 0

        self._pending: deque = deque()
        self._pending_pcmd: deque = deque()  # PCMDs wait the firmware's dead time on top
        self.commands_dropped = 0
        self.touchdowns: list[Touchdown] = []
        self.takeoffs: list[float] = []  # times the motors started for a takeoff
        self.reboots = 0
        self._unpowered_cause = "emergency"  # what a fall with the motors off is reported as
        # Sensor faults (config server.faults; the server changes them with set_sensor_faults). No
        # random draws: with them off the flight is the same, draw for draw.
        faults = getattr(getattr(config, "server", None), "faults", None)
        self.altitude_glitches = 0
        self.set_sensor_faults(
            getattr(faults, "altitude_glitch_every_s", 0.0), getattr(faults, "altitude_glitch_m", 0.0)
        )
        longest = max(sc.command_delay_s + self._dyn.command_dead_time_s, sc.navdata_delay_s, sc.video_delay_s)
        self._history_s = longest + _HISTORY_MARGIN_S
        self._history: deque[_Sample] = deque(maxlen=_HISTORY_MAX_SAMPLES)
        self._record_sample(self._rng.standard_normal(_N_NORMALS).tolist())

    # -- time -------------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def frame_period_s(self) -> float:
        return 1.0 / self.params.camera_fps

    def step(self, dt_s: float) -> None:
        """Advance the world by `dt_s` (split into substeps of at most `dynamics.max_substep_s`)."""
        if not (dt_s >= 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"step: dt_s must be a finite number >= 0, got {dt_s!r}")
        t_end = self._t + dt_s
        max_h = self._dyn.max_substep_s
        self._apply_due()
        while self._t < t_end:
            t_next = min(t_end, self._t + max_h)
            for queue in (self._pending, self._pending_pcmd):
                if queue and queue[0][0] < t_next:
                    t_next = queue[0][0]  # > now: due commands were applied; split the step there
            h = t_next - self._t
            normals = self._rng.standard_normal(_N_NORMALS).tolist()
            self._integrate(h, normals)
            self._t = t_next
            self._sense(h, normals)
            self._record_sample(normals)
            self._apply_due()

    # -- inputs (take effect after the command delay) ---------------------------------------------

    def command(self, action: FlightAction) -> None:
        if not isinstance(action, FlightAction):
            raise TypeError(f"command: expected a FlightAction, got {action!r}")
        if action is not FlightAction.NONE:
            self._queue("action", action)

    def pcmd(self, command: PilotCommand) -> None:
        if not isinstance(command, PilotCommand):
            raise TypeError(f"pcmd: expected a PilotCommand, got {command!r}")
        values = (command.roll, command.pitch, command.gaz, command.yaw)
        if not all(math.isfinite(v) for v in values):
            return  # the firmware drops a non-finite PCMD (the server may hand one over from the wire)
        self._queue("pcmd", command)

    def flat_trim(self) -> None:
        self._queue("ftrim", None)

    def set_config(self, key: str, value) -> bool:
        """An AT*CONFIG the firmware honours now; False when the key is unknown or the value invalid.

        Understood: control:euler_angle_max (rad), control:control_vz_max (mm/s),
        control:control_yaw (rad/s), control:altitude_max / altitude_min (mm),
        video:video_channel (0 front, 1 bottom). Other keys are remembered, not acted upon.
        """
        key, text = str(key), str(value).strip().strip('"')
        ranges = {
            "control:euler_angle_max": (0.0, 0.52, 1.0),
            "control:control_vz_max": (200.0, 2000.0, 0.001),
            "control:control_yaw": (0.7, 6.11, 1.0),
            "control:altitude_max": (500.0, 100000.0, 0.001),
            "control:altitude_min": (0.0, 500.0, 0.001),
        }
        if key in ranges:
            lo, hi, to_si = ranges[key]
            try:
                number = float(text)
            except ValueError:
                return False
            if not (math.isfinite(number) and lo <= number <= hi):
                return False
            if number == 0.0 and key != "control:altitude_min":
                return False  # a zero maximum would leave the drone unable even to brake
            si = number * to_si
            if key == "control:euler_angle_max":
                self.euler_angle_max_rad = si
            elif key == "control:control_vz_max":
                self.control_vz_max_m_s = si
            elif key == "control:control_yaw":
                self.control_yaw_rad_s = si
            elif key == "control:altitude_max":
                self.altitude_max_m = si
            else:
                self.altitude_min_m = si
            self._model = self.flight_model_now()
        elif key == "video:video_channel":
            if text not in ("0", "1"):
                return False
            self.video_channel = int(text)
        else:
            if key not in self.config_values and len(self.config_values) >= _CONFIG_MAX_KEYS:
                return False
            self.config_values[key] = text
            return False
        self.config_values[key] = text
        return True

    def flight_model_now(self) -> FlightModel:
        """The flight model as the drone flies now: the configured constants under the configuration
        values AT*CONFIG left (control:euler_angle_max, control_vz_max, control_yaw)."""
        return FlightModel.from_sim_params(
            self.params,
            euler_angle_max_rad=self.euler_angle_max_rad,
            control_vz_max_m_s=self.control_vz_max_m_s,
            control_yaw_rad_s=self.control_yaw_rad_s,
        )

    @property
    def flight_model(self) -> FlightModel:
        return self._model

    def set_sensor_faults(self, altitude_glitch_every_s: float, altitude_glitch_m: float) -> None:
        """Ultrasound glitches: from now on, every `altitude_glitch_every_s` of simulated time (0 = never)
        one ultrasound reading (40 ms of samples) reports `altitude_glitch_m` instead of the altitude
        (a spurious echo, e.g. 0.05 m at 1.3 m), while airborne."""
        if not (math.isfinite(altitude_glitch_every_s) and altitude_glitch_every_s >= 0.0
                and math.isfinite(altitude_glitch_m) and altitude_glitch_m >= 0.0):
            raise ValueError(f"set_sensor_faults: got {altitude_glitch_every_s!r} s, {altitude_glitch_m!r} m")
        self._glitch_every_s = float(altitude_glitch_every_s)
        self._glitch_m = float(altitude_glitch_m)
        self._next_glitch_t = self._t + self._glitch_every_s if self._glitch_every_s > 0.0 else math.inf
        self._glitch_until_t = -math.inf

    def reboot(self) -> None:
        """The firmware restarts: motors off at once (airborne, the drone falls), commands in flight
        lost, the emergency cleared; it comes back landed. The flight model and sensors go on."""
        self._pending.clear()
        self._pending_pcmd.clear()
        self._pcmd = PilotCommand.hovering()
        self._motors = False
        self._emergency = False
        self._mode = Mode.LANDED
        self._s.yaw_rate = 0.0
        self._unpowered_cause = "restart"
        self.video_channel = 0
        self.reboots += 1

    def _queue(self, kind: str, payload) -> None:
        delay = self.scenario.command_delay_s
        queue = self._pending
        if kind == "pcmd":  # the loops answer a PCMD the firmware's dead time after it arrives
            delay += self._dyn.command_dead_time_s
            queue = self._pending_pcmd
        if len(queue) >= _PENDING_MAX:
            queue.popleft()
            self.commands_dropped += 1
        queue.append((self._t + delay, kind, payload))

    def _apply_due(self) -> None:
        while self._pending_pcmd and self._pending_pcmd[0][0] <= self._t:
            self._apply_pcmd(self._pending_pcmd.popleft()[2])
        while self._pending and self._pending[0][0] <= self._t:
            _, kind, payload = self._pending.popleft()
            if kind == "action":
                self._apply_action(payload)
            elif kind == "ftrim":
                if self._mode is Mode.LANDED:
                    self._trim = [0.0, 0.0]
                    self.flat_trims += 1

    def _apply_pcmd(self, command: PilotCommand) -> None:
        previous = self._pcmd
        self._pcmd = command
        if self._mode in (Mode.FLYING, Mode.HOVERING):
            was_flying = self._mode is Mode.FLYING
            self._enter(Mode.HOVERING if command.hover else Mode.FLYING)
            released = not command.hover and abs(command.gaz) <= GAZ_RELEASED
            if released and not (was_flying and abs(previous.gaz) <= GAZ_RELEASED):
                self._hold_height_m = self._s.z  # gaz released (flag 1): the firmware holds this altitude

    def _enter(self, mode: Mode) -> None:
        if mode is Mode.HOVERING and self._mode is not Mode.HOVERING:
            self._hold_height_m = self._s.z
        self._mode = mode

    def _apply_action(self, action: FlightAction) -> None:
        mode = self._mode
        if action is FlightAction.TAKEOFF:
            if mode is Mode.LANDED and self._s.z <= 0.0 and self._battery >= self._sensors.battery_low_pct:
                self._mode, self._motors, self._takeoff_t = Mode.TAKING_OFF, True, self._t
                self.takeoffs.append(self._t)
            elif mode is Mode.LANDING:
                self._enter(Mode.HOVERING)  # the start bit set again while landing: stay up
        elif action is FlightAction.LAND:
            if mode in (Mode.FLYING, Mode.HOVERING, Mode.TAKING_OFF):
                if mode is Mode.TAKING_OFF and self._s.z <= 0.0:
                    self._mode, self._motors = Mode.LANDED, False  # still spinning up: just stop
                else:
                    self._mode = Mode.LANDING
        elif action is FlightAction.EMERGENCY:
            if mode is not Mode.EMERGENCY:
                self._mode, self._motors, self._emergency = Mode.EMERGENCY, False, True
                self._unpowered_cause = "emergency"
        elif action is FlightAction.RESET_EMERGENCY:
            if mode is Mode.EMERGENCY and self._s.z <= 0.0:
                self._mode, self._emergency = Mode.LANDED, False

    # -- dynamics ---------------------------------------------------------------------------------

    def _integrate(self, h: float, n: list) -> None:
        fl, sc = self._flight, self.scenario
        # Air velocity: mean wind plus Ornstein-Uhlenbeck gusts.
        if sc.gust_std_m_s > 0.0:
            a = h / sc.gust_time_constant_s
            sigma = sc.gust_std_m_s * math.sqrt(2.0 * a)
            self._gust[0] += -a * self._gust[0] + sigma * n[9]
            self._gust[1] += -a * self._gust[1] + sigma * n[10]
        wind_x = sc.wind_mean_g_m_s[0] + self._gust[0]
        wind_y = sc.wind_mean_g_m_s[1] + self._gust[1]

        mode = self._mode
        if not self._motors:
            self._integrate_unpowered(h, wind_x, wind_y)
            return
        if mode is Mode.TAKING_OFF and self._t - self._takeoff_t < fl.takeoff_spinup_s:
            return  # motors spinning up on the floor

        # Targets of the firmware's inner loops (autoland/sim/flight_model.py).
        m = self._model
        z = self._s.z
        if mode is Mode.FLYING:
            c = self._pcmd
            roll_t, pitch_t = m.attitude_targets(c.roll, c.pitch)
            yaw_rate_t = m.yaw_rate_target_rad_s(c.yaw)
            vz_t = m.vertical_target_m_s(c.gaz, z, self._hold_height_m)
        else:
            # Own hover: tilt against the measured velocity (it brakes to what it *measures* as rest).
            roll_t, pitch_t = m.hover_attitude_targets(self._flow_meas[0], self._flow_meas[1])
            yaw_rate_t = 0.0
            if mode is Mode.TAKING_OFF:
                vz_t = min(fl.takeoff_climb_speed_m_s, fl.altitude_hold_gain_1_s * (fl.takeoff_height_m - z))
            elif mode is Mode.LANDING:
                vz_t = -fl.land_descent_speed_m_s
            else:
                vz_t = fl.altitude_hold_gain_1_s * (self._hold_height_m - z)
        # Near-ground effect (paper, section 4.4): a cushion under descents and random slip.
        ge = 0.0
        if fl.ground_effect_height_m > 0.0 and z < fl.ground_effect_height_m:
            ge = 1.0 - max(z, 0.0) / fl.ground_effect_height_m
            if vz_t < 0.0:
                vz_t = min(0.0, vz_t + fl.ground_effect_lift_m_s * ge)
        # The altitude limits are the firmware's closed loop on the ultrasound: they hold through the cushion.
        if mode in (Mode.FLYING, Mode.HOVERING):
            vz_t = min(vz_t, fl.altitude_hold_gain_1_s * (self.altitude_max_m - z))
            vz_t = max(vz_t, fl.altitude_hold_gain_1_s * (self.altitude_min_m - z))
        # The drone levels its *estimated* attitude: an untrimmed IMU flies tilted by the trim error.
        roll_t += self._trim[0]
        pitch_t += self._trim[1]

        m.advance(self._s, roll_t, pitch_t, yaw_rate_t, vz_t, (wind_x, wind_y), h)
        if ge > 0.0 and fl.ground_effect_turbulence_m_s_sqrt_s > 0.0 and self._s.z > 0.0:
            kick = fl.ground_effect_turbulence_m_s_sqrt_s * ge * math.sqrt(h)
            self._s.vx += kick * n[11]
            self._s.vy += kick * n[12]

        if mode is Mode.TAKING_OFF and self._s.z >= fl.takeoff_height_m - _TAKEOFF_DONE_M:
            self._enter(Mode.HOVERING if self._pcmd.hover else Mode.FLYING)
            self._hold_height_m = fl.takeoff_height_m
        if self._s.z <= 0.0:
            if mode is Mode.TAKING_OFF and self._s.vz >= 0.0:
                self._s.z = 0.0  # lifting off
            else:
                self._touch_down("land" if mode is Mode.LANDING else "contact", h)

    def _integrate_unpowered(self, h: float, wind_x: float, wind_y: float) -> None:
        if self._s.z <= 0.0:
            self._s.z = 0.0
            self._s.vx = self._s.vy = self._s.vz = 0.0
            return
        a_v = 1.0 - math.exp(-h / self._dyn.velocity_time_constant_s)
        vx0, vy0, vz0 = self._s.vx, self._s.vy, self._s.vz
        self._s.vx += (wind_x - vx0) * a_v
        self._s.vy += (wind_y - vy0) * a_v
        self._s.vz -= self._flight.gravity_m_s2 * h
        self._s.x += 0.5 * (vx0 + self._s.vx) * h
        self._s.y += 0.5 * (vy0 + self._s.vy) * h
        self._s.z += 0.5 * (vz0 + self._s.vz) * h
        if self._s.z <= 0.0:
            self._touch_down(self._unpowered_cause, h)

    def _touch_down(self, cause: str, h: float) -> None:
        # Back up to the contact point along the last step's velocity (linear, the step is short).
        back = 0.0
        if self._s.vz < 0.0:
            back = min(h, self._s.z / self._s.vz)  # >= 0 seconds before the end of this substep
            self._s.x -= self._s.vx * back
            self._s.y -= self._s.vy * back
        self._s.z = 0.0
        self.touchdowns.append(
            Touchdown(
                t_s=self._t + h - back,
                position_g_m=np.array([self._s.x, self._s.y, 0.0]),
                yaw_rad=self._s.yaw,
                descent_speed_m_s=max(0.0, -self._s.vz),
                horizontal_speed_m_s=math.hypot(self._s.vx, self._s.vy),
                cause=cause,
            )
        )
        self._s.vx = self._s.vy = self._s.vz = 0.0
        self._s.roll = self._s.pitch = 0.0
        self._s.yaw_rate = 0.0
        self._motors = False
        if self._mode is not Mode.EMERGENCY:
            self._mode = Mode.LANDED

    # -- sensors ----------------------------------------------------------------------------------

    def _sense(self, h: float, n: list) -> None:
        s, k = self._sensors, self.scenario.noise_scale
        # The ultrasound reading lags the height (first-order); outliers start at random.
        if s.height_lag_s > 0.0:
            self._height_lagged += (self._s.z - self._height_lagged) * (1.0 - math.exp(-h / s.height_lag_s))
        else:
            self._height_lagged = self._s.z
        if s.height_outlier_fraction > 0.0 and self._t >= self._outlier_until_t and self._s.z > 0.0:
            # A Poisson start rate that puts the given fraction of readings in an outlier.
            p_start = 1.0 - math.exp(-h * s.height_outlier_fraction / _OUTLIER_HOLD_S)
            if 0.5 * (1.0 + math.erf(n[13] / math.sqrt(2.0))) < p_start:
                self._outlier_until_t = self._t + _OUTLIER_HOLD_S
                self._outlier_offset_m = k * s.height_outlier_m * n[14]
                self.height_outliers += 1
        walk = k * s.flow_bias_walk_m_s_sqrt_s * math.sqrt(h)
        self._flow_bias[0] += walk * n[0]
        self._flow_bias[1] += walk * n[1]
        self._yaw_drift += self._yaw_drift_rate * h
        drain = s.battery_flying_drain_pct_s if self._motors else s.battery_idle_drain_pct_s
        self._battery = max(0.0, self._battery - drain * h)
        if self._battery <= 0.0 and self._motors and self._mode in (Mode.FLYING, Mode.HOVERING, Mode.TAKING_OFF):
            self._mode = Mode.LANDING  # flat battery: the firmware lands

    def _record_sample(self, n: list) -> None:
        s, k = self._sensors, self.scenario.noise_scale
        fl = self._flight
        airborne = self._s.z > 0.0
        near = 1.0
        if fl.ground_effect_height_m > 0.0 and self._s.z < fl.ground_effect_height_m:
            near = s.ground_effect_noise_factor
        if airborne:
            bx, by, bz = _body_from_ground(self._s.vx, self._s.vy, self._s.vz, self._s.roll, self._s.pitch, self._s.yaw)
            noise = k * s.flow_noise_m_s * near
            fx = self._flow_scale[0] * bx + self._flow_bias[0] + noise * n[2]
            fy = self._flow_scale[1] * by + self._flow_bias[1] + noise * n[3]
            fz = bz + noise * n[4]
            height = self._height_lagged + k * s.height_noise_m * near * n[5]
            if self._t < self._outlier_until_t:
                height += self._outlier_offset_m
            height = max(0.0, height)
        else:
            fx = fy = fz = 0.0
            height = 0.0
        if self._t >= self._next_glitch_t:
            periods_missed = math.floor((self._t - self._next_glitch_t) / self._glitch_every_s)
            self._next_glitch_t += (periods_missed + 1) * self._glitch_every_s
            if airborne:
                self._glitch_until_t = self._t + _GLITCH_HOLD_S
                self.altitude_glitches += 1
        if airborne and self._t < self._glitch_until_t:
            height = self._glitch_m  # one reading of a spurious echo
        self._flow_meas = (fx, fy, fz)
        # The IMU's attitude is off by the trim error (it believes level when it is not).
        roll_m = self._s.roll - self._trim[0] + k * s.attitude_noise_rad * n[6]
        pitch_m = self._s.pitch - self._trim[1] + k * s.attitude_noise_rad * n[7]
        yaw_m = wrap_angle(
            self._s.yaw - self.scenario.start_yaw_rad + self.scenario.reported_yaw_at_start_rad
            + self._yaw_drift + k * s.yaw_noise_rad * n[8]
        )
        report = NavdataReport(
            t_capture_s=self._t,
            state_word=self._state_word(),
            ctrl_state_major=_MAJOR[self._mode],
            ctrl_state_minor=0,
            battery_pct=self._battery,
            # Frame B -> D: theta = -pitch, phi = roll, psi = -yaw; velocities (x, -y, -z).
            theta_rad=-pitch_m,
            phi_rad=roll_m,
            psi_rad=-yaw_m,
            altitude_m=height,
            vx_m_s=fx,
            vy_m_s=-fy,
            vz_m_s=-fz,
        )
        history, st = self._history, self._s
        history.append(_Sample(self._t, st.x, st.y, st.z, st.roll, st.pitch, st.yaw, report))
        horizon = self._t - self._history_s
        while len(history) > 2 and history[1].t <= horizon:
            history.popleft()

    def _state_word(self) -> int:
        word = _ALWAYS_BITS
        if self._motors and self._mode is not Mode.LANDED:
            word |= _MOTORS_BITS
        if self._battery < self._sensors.battery_low_pct:
            word |= int(DroneState.BATTERY_LOW)
        if self._emergency:
            word |= _EMERGENCY_BITS
        return word

    # -- outputs ----------------------------------------------------------------------------------

    @property
    def truth(self) -> SimTruth:
        sc = self.scenario
        return SimTruth(
            t_s=self._t,
            position_g_m=np.array([self._s.x, self._s.y, self._s.z]),
            velocity_g_m_s=np.array([self._s.vx, self._s.vy, self._s.vz]),
            roll_rad=self._s.roll,
            pitch_rad=self._s.pitch,
            yaw_rad=self._s.yaw,
            yaw_rate_rad_s=self._s.yaw_rate,
            mode=self._mode,
            ctrl_state_major=_MAJOR[self._mode],
            motors_on=self._motors,
            airborne=self._s.z > 0.0,
            emergency=self._emergency,
            battery_pct=self._battery,
            wind_g_m_s=np.array([sc.wind_mean_g_m_s[0] + self._gust[0], sc.wind_mean_g_m_s[1] + self._gust[1]]),
        )

    @property
    def touchdown(self) -> Touchdown | None:
        """The latest touchdown (None before the first)."""
        return self.touchdowns[-1] if self.touchdowns else None

    def _delivery_time(self, t_s: float | None, what: str) -> float:
        if t_s is None:
            return self._t
        if not math.isfinite(t_s) or t_s > self._t + 1e-9:
            raise ValueError(f"{what}: t_s {t_s!r} is not a time the world has reached (now {self._t!r})")
        return float(t_s)

    def navdata_report(self, t_s: float | None = None) -> NavdataReport:
        """What the drone sends at `t_s` (default now): its last tick at or before t_s - navdata delay."""
        t_capture = self._delivery_time(t_s, "navdata_report") - self.scenario.navdata_delay_s
        for sample in reversed(self._history):
            if sample.t <= t_capture + 1e-12:
                return sample.report
        return self._history[0].report  # before the first tick (or beyond the history): the oldest

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_GB, body position in G) at a past time within the history, linearly interpolated."""
        history = self._history
        if t_s <= history[0].t:
            a = b = history[0]
        else:
            b = history[-1]
            a = b
            for sample in reversed(history):
                if sample.t <= t_s:
                    a = sample
                    break
                b = sample
        if b.t > a.t:
            w = (t_s - a.t) / (b.t - a.t)
            w = min(1.0, max(0.0, w))
        else:
            w = 0.0
        position = np.array([a.x + w * (b.x - a.x), a.y + w * (b.y - a.y), a.z + w * (b.z - a.z)])
        roll = a.roll + w * (b.roll - a.roll)
        pitch = a.pitch + w * (b.pitch - a.pitch)
        yaw = a.yaw + w * wrap_angle(b.yaw - a.yaw)
        return ground_from_body(roll, pitch, yaw), position

    @property
    def renderer(self):
        if self._renderer is None:
            self._renderer = FloorRenderer(
                CameraModel.from_params(self.config.camera), self.config.marker, self.params.render
            )
        return self._renderer

    def bottom_frame(self, t_s: float | None = None) -> BottomFrame:
        """The bottom-camera frame delivered at `t_s` (default now), captured video_delay earlier."""
        t_delivery = self._delivery_time(t_s, "bottom_frame")
        t_capture = t_delivery - self.scenario.video_delay_s
        r_gb, position = self.pose_at(t_capture)
        gray = self.renderer.render(r_gb, position, self._render_rng)
        return BottomFrame(gray=gray, t_capture_s=t_capture, t_delivery_s=t_delivery)

    def render_bottom(self, t_s: float | None = None) -> np.ndarray:
        """Gray uint8 (height, width) of the bottom camera as delivered at `t_s` (default now)."""
        return self.bottom_frame(t_s).gray

    def with_scenario(self, **changes) -> Scenario:
        """This world's scenario with some fields changed (for building another world)."""
        return replace(self.scenario, **changes)


def _body_from_ground(
    vx: float, vy: float, vz: float, roll: float, pitch: float, yaw: float
) -> tuple[float, float, float]:
    """R_GB^T v for R_GB = Rz(yaw) Ry(pitch) Rx(roll), written out (called every substep)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    ax, ay = cy * vx + sy * vy, -sy * vx + cy * vy
    cp, sp = math.cos(pitch), math.sin(pitch)
    bx, bz = cp * ax - sp * vz, sp * ax + cp * vz
    cr, sr = math.cos(roll), math.sin(roll)
    return bx, cr * ay + sr * bz, -sr * ay + cr * bz
