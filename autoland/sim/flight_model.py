"""The AR.Drone 2.0's flight model: its constants and one step of its inner loops. Pure.

`SimWorld` (autoland/sim/world.py) flies every substep through `FlightModel.advance`, and anything
that fits the constants to flight data can call the same code: `FlightModel.from_sim_params` builds
the model of a config's `sim:` section, `simulate_pcmd` flies a series of flag-1 PCMD values open
loop (dead time, lags, the release hold) and returns the states at the command times.
docs/simulator.md gives each constant's real figure and source.

Frames as in autoland.frames: position and velocity in G (z up), attitude FLU (roll > 0 right side
down, pitch > 0 nose down, yaw > 0 counter-clockwise from above); PCMD values keep the drone's signs
(pitch < 0 nose down, yaw > 0 clockwise).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autoland.frames import wrap_angle

if TYPE_CHECKING:
    from autoland.sim.params import SimParams

# Below this |gaz| a flag-1 PCMD counts as "gaz released": the firmware holds the altitude.
GAZ_RELEASED = 1e-6


@dataclass(frozen=True)
class FlightModel:
    """The constants of the firmware's inner loops and the airframe, in SI.

    Command -> tilt: tilt = clip(tilt_gain_rad_per_unit * command, -tilt_limit_rad, tilt_limit_rad),
    each axis, then a first-order lag tilt_time_constant_s. Tilt -> speed: dv/dt = (K f_xy - (v -
    wind)) / tau_v with f the thrust direction (K sin(tilt) at a steady tilt). Gaz -> climb rate:
    climb_rate_per_gaz_m_s * gaz, lag vertical_time_constant_s; gaz 0 (flag 1) holds the altitude the
    firmware had when gaz was released, at altitude_hold_gain_1_s per metre of error. Flag 0 (the
    firmware's own hover) tilts against the *measured* velocity so that the true speed decays with
    hover_brake_time_constant_s. Every PCMD acts command_dead_time_s after it reaches the firmware.
    """

    tilt_gain_rad_per_unit: float  # tilt per unit roll/pitch command, small commands
    tilt_limit_rad: float  # the largest tilt a command gives: control:euler_angle_max
    tilt_time_constant_s: float
    command_dead_time_s: float  # a PCMD received -> the loops start to answer
    velocity_per_sin_tilt_m_s: float  # K: steady horizontal speed per unit sin(tilt)
    velocity_time_constant_s: float  # tau_v
    yaw_rate_per_unit_rad_s: float  # control:control_yaw
    yaw_rate_time_constant_s: float
    climb_rate_per_gaz_m_s: float
    vertical_time_constant_s: float
    altitude_hold_gain_1_s: float  # climb rate per metre below the held altitude
    hover_brake_time_constant_s: float  # flag 0: true speed decays with this time constant
    flow_scale: float  # the optical flow's velocity reading / the true velocity (the hover brakes on it)

    @classmethod
    def from_sim_params(
        cls,
        sim: SimParams,
        *,
        euler_angle_max_rad: float | None = None,
        control_vz_max_m_s: float | None = None,
        control_yaw_rad_s: float | None = None,
    ) -> FlightModel:
        """The model of a `sim:` section, with the drone's configuration values as AT*CONFIG left them.

        A PCMD is a fraction of the configured maxima: the tilt gain and the climb rate measured at
        the section's own `euler_angle_max_rad` / `control_vz_max_m_s` scale with the values in
        effect (a drone told a 6 degree maximum tilts half as much per unit command, with a limit of
        6 degrees); the yaw rate per unit is control:control_yaw itself.
        """
        d = sim.dynamics
        emax = sim.euler_angle_max_rad if euler_angle_max_rad is None else float(euler_angle_max_rad)
        vzmax = sim.control_vz_max_m_s if control_vz_max_m_s is None else float(control_vz_max_m_s)
        yaw = sim.control_yaw_rad_s if control_yaw_rad_s is None else float(control_yaw_rad_s)
        return cls(
            tilt_gain_rad_per_unit=d.tilt_gain_rad_per_unit * emax / sim.euler_angle_max_rad,
            tilt_limit_rad=emax,
            tilt_time_constant_s=d.tilt_time_constant_s,
            command_dead_time_s=d.command_dead_time_s,
            velocity_per_sin_tilt_m_s=d.velocity_per_sin_tilt_m_s,
            velocity_time_constant_s=d.velocity_time_constant_s,
            yaw_rate_per_unit_rad_s=yaw,
            yaw_rate_time_constant_s=d.yaw_rate_time_constant_s,
            climb_rate_per_gaz_m_s=d.climb_rate_per_gaz_m_s * vzmax / sim.control_vz_max_m_s,
            vertical_time_constant_s=d.vertical_time_constant_s,
            altitude_hold_gain_1_s=sim.flight.altitude_hold_gain_1_s,
            hover_brake_time_constant_s=d.hover_brake_time_constant_s,
            flow_scale=sim.sensors.flow_scale,
        )

    # -- targets of the inner loops ---------------------------------------------------------------

    def tilt_target_rad(self, command: float) -> float:
        """Tilt for one roll or pitch PCMD value (the value's own sign)."""
        tilt = self.tilt_gain_rad_per_unit * clip1(command)
        return max(-self.tilt_limit_rad, min(self.tilt_limit_rad, tilt))

    def attitude_targets(self, roll_command: float, pitch_command: float) -> tuple[float, float]:
        """(roll, pitch) FLU targets of a flag-1 PCMD (PCMD pitch < 0 = nose down = FLU pitch > 0)."""
        return self.tilt_target_rad(roll_command), -self.tilt_target_rad(pitch_command)

    def yaw_rate_target_rad_s(self, yaw_command: float) -> float:
        """FLU yaw rate of a PCMD yaw value (> 0 = clockwise = FLU negative)."""
        return -clip1(yaw_command) * self.yaw_rate_per_unit_rad_s

    def vertical_target_m_s(self, gaz: float, height_m: float, held_height_m: float) -> float:
        """Climb-rate target of a flag-1 PCMD: gaz x the climb rate, or the release hold at gaz 0."""
        if abs(gaz) <= GAZ_RELEASED:
            return self.altitude_hold_gain_1_s * (held_height_m - height_m)
        return self.climb_rate_per_gaz_m_s * clip1(gaz)

    @property
    def hover_brake_gain(self) -> float:
        """Flag 0's braking force per measured speed, in units of the drag at that speed.

        Linearised, flag 0 is the loop tau_v v' = -v + K tilt, tau_tilt tilt' = -tilt - (g s / K) v
        (s the flow scale): poles of tau_v tau_tilt p^2 + (tau_v + tau_tilt) p + 1 + g s. The gain
        puts the slower pole at -1 / hover_brake_time_constant_s, so that the true speed decays with
        that time constant, as measured on real drones (0 when the drag alone is faster).
        """
        tau_v, tau_t, tau_b = self.velocity_time_constant_s, self.tilt_time_constant_s, self.hover_brake_time_constant_s
        loop_gain = (tau_v + tau_t) / tau_b - tau_v * tau_t / tau_b**2 - 1.0
        return max(0.0, loop_gain / self.flow_scale)

    def hover_attitude_targets(self, flow_x_m_s: float, flow_y_m_s: float) -> tuple[float, float]:
        """(roll, pitch) FLU targets of the own hover from the measured body-frame velocity."""
        k = self.hover_brake_gain / self.velocity_per_sin_tilt_m_s
        smax = math.sin(self.tilt_limit_rad)
        pitch = math.asin(max(-smax, min(smax, -k * flow_x_m_s)))
        roll = math.asin(max(-smax, min(smax, k * flow_y_m_s)))
        return roll, pitch

    def settled_speed_m_s(self, command: float) -> float:
        """Steady horizontal speed (still air) under one constant roll or pitch command."""
        return self.velocity_per_sin_tilt_m_s * math.sin(abs(self.tilt_target_rad(command)))

    # -- one step ---------------------------------------------------------------------------------

    def advance(
        self,
        state: FlightState,
        roll_target_rad: float,
        pitch_target_rad: float,
        yaw_rate_target_rad_s: float,
        climb_target_m_s: float,
        wind_g_m_s: tuple[float, float],
        h_s: float,
    ) -> None:
        """Move `state` (in place) by `h_s` towards the loops' targets: exact first-order lags over
        the step, then the trapezoidal position update."""
        s = state
        a_tilt = 1.0 - math.exp(-h_s / self.tilt_time_constant_s)
        s.roll += (roll_target_rad - s.roll) * a_tilt
        s.pitch += (pitch_target_rad - s.pitch) * a_tilt
        s.yaw_rate += (yaw_rate_target_rad_s - s.yaw_rate) * (1.0 - math.exp(-h_s / self.yaw_rate_time_constant_s))
        s.yaw = wrap_angle(s.yaw + s.yaw_rate * h_s)
        # Horizontal: the thrust direction's horizontal part drives, drag is against the air.
        cr, sr = math.cos(s.roll), math.sin(s.roll)
        sp = math.sin(s.pitch)
        cy, sy = math.cos(s.yaw), math.sin(s.yaw)
        force_x = cy * sp * cr + sy * sr
        force_y = sy * sp * cr - cy * sr
        a_v = 1.0 - math.exp(-h_s / self.velocity_time_constant_s)
        vx0, vy0, vz0 = s.vx, s.vy, s.vz
        gain = self.velocity_per_sin_tilt_m_s
        s.vx += (gain * force_x - (vx0 - wind_g_m_s[0])) * a_v
        s.vy += (gain * force_y - (vy0 - wind_g_m_s[1])) * a_v
        s.vz += (climb_target_m_s - vz0) * (1.0 - math.exp(-h_s / self.vertical_time_constant_s))
        s.x += 0.5 * (vx0 + s.vx) * h_s
        s.y += 0.5 * (vy0 + s.vy) * h_s
        s.z += 0.5 * (vz0 + s.vz) * h_s


@dataclass(slots=True)
class FlightState:
    """The airframe's state: position and velocity in G, FLU attitude and yaw rate (SI)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0

    FIELDS = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "yaw_rate")

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, name) for name in FlightState.FIELDS)


def simulate_pcmd(
    model: FlightModel,
    times_s: Sequence[float],
    commands: Sequence[Sequence[float]],
    initial: FlightState | None = None,
    *,
    wind_g_m_s: tuple[float, float] = (0.0, 0.0),
    max_step_s: float = 0.005,
) -> np.ndarray:
    """Fly flag-1 PCMD values open loop; the state at each command time, (N, 10) in `FlightState.FIELDS` order.

    `commands[i]` = (roll, pitch, gaz, yaw) in the drone's signs, received by the firmware at
    `times_s[i]` (increasing) and acting `command_dead_time_s` later; row i is the state at
    `times_s[i]`. Before the first command acts the loops hold level and the initial altitude. No
    ground, no takeoff, no sensors: the world adds those.
    """
    t = np.asarray(times_s, dtype=float)
    u = np.asarray(commands, dtype=float).reshape(len(t), 4)
    if len(t) and not np.all(np.diff(t) >= 0.0):
        raise ValueError("simulate_pcmd: times_s must not decrease")
    state = FlightState() if initial is None else FlightState(*initial.as_tuple())
    out = np.empty((len(t), len(FlightState.FIELDS)))
    if not len(t):
        return out
    acting = t + model.command_dead_time_s  # when each command takes over the loops
    now = float(t[0])
    current = -1  # index of the command in effect (-1: none yet)
    held = state.z
    for i in range(len(t)):
        end = float(t[i])
        while True:
            while current + 1 < len(t) and acting[current + 1] <= now + 1e-12:
                current += 1
                previous_gaz = u[current - 1][2] if current > 0 else 0.0
                if abs(u[current][2]) <= GAZ_RELEASED and (current == 0 or abs(previous_gaz) > GAZ_RELEASED):
                    held = state.z  # gaz released: the firmware holds this altitude
            if now >= end - 1e-12:
                break
            step_end = min(end, now + max_step_s)
            if current + 1 < len(t):
                step_end = min(step_end, float(acting[current + 1]))
            roll_t, pitch_t, yaw_t, vz_t = 0.0, 0.0, 0.0, model.altitude_hold_gain_1_s * (held - state.z)
            if current >= 0:
                roll_c, pitch_c, gaz_c, yaw_c = u[current]
                roll_t, pitch_t = model.attitude_targets(roll_c, pitch_c)
                yaw_t = model.yaw_rate_target_rad_s(yaw_c)
                vz_t = model.vertical_target_m_s(gaz_c, state.z, held)
            model.advance(state, roll_t, pitch_t, yaw_t, vz_t, wind_g_m_s, step_end - now)
            now = step_end
        out[i] = state.as_tuple()
    return out


def clip1(value: float) -> float:
    return max(-1.0, min(1.0, value))
