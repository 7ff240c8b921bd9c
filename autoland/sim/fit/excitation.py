"""A scripted identification flight of the simulated drone, recorded as a fit takes it.

`fly_excitation(world, seed)` takes off, then sends PCMD steps of random length and sign on one axis
at a time (flag 1, every 30 ms as the station's AT sender does; gaz released after each step), each
block followed by the own hover (flag 0) so its braking is seen, and records the commands, the
world's truth as a motion capture would see it and the navdata the drone reports. Drives `SimWorld`
directly: no sockets.
"""

from __future__ import annotations

import numpy as np

from autoland.frames import body_from_drone_attitude, body_from_drone_vector
from autoland.sim.fit.data import CommandSeries, FlightData, NavdataSeries, PoseSeries
from autoland.sim.world import Mode, SimWorld
from autoland.types import FlightAction, PilotCommand

AT_PERIOD_S = 0.03  # the station's AT sender resends the latest PCMD this often
MOCAP_PERIOD_S = 0.01  # 100 Hz, a motion capture's rate
NAVDATA_PERIOD_S = 0.005  # full navdata, 200 Hz
_TAKEOFF_TIMEOUT_S = 15.0


def _steps(rng: np.random.Generator, amplitude: float, count: int) -> list[tuple[float, float]]:
    """(value, duration) steps of alternating sign (the drone stays near where it started)."""
    sign = 1.0 if rng.random() < 0.5 else -1.0
    out = []
    for _ in range(count):
        out.append((sign * amplitude * rng.uniform(0.6, 1.0), float(rng.uniform(0.4, 1.2))))
        if rng.random() < 0.8:
            sign = -sign
    return out


def excitation_script(seed: int, amplitude: float = 0.1, yaw_amplitude: float = 0.3, gaz_amplitude: float = 0.3,
                      steps_per_axis: int = 8, hover_s: float = 2.5) -> list[tuple[PilotCommand, float]]:
    """(command, duration) pairs: steps on pitch, roll, gaz and yaw in turn, a hover after each block."""
    rng = np.random.default_rng(seed)
    script: list[tuple[PilotCommand, float]] = []
    for axis, amp in (("pitch", amplitude), ("roll", amplitude), ("gaz", gaz_amplitude), ("yaw", yaw_amplitude)):
        for value, duration in _steps(rng, amp, steps_per_axis):
            script.append((PilotCommand(hover=False, **{axis: value}), duration))
            if axis == "gaz":  # gaz released (flag 1) after each step: the altitude hold is seen
                script.append((PilotCommand(hover=False), float(rng.uniform(0.8, 1.5))))
        if axis in ("pitch", "roll"):  # leave it moving into the hover: the braking is then seen
            script.append((PilotCommand(hover=False, **{axis: amp if rng.random() < 0.5 else -amp}), 2.0))
        script.append((PilotCommand.hovering(), hover_s))
    return script


def fly_excitation(world: SimWorld, seed: int, **script_options) -> FlightData:
    """Fly `excitation_script(seed)` on `world` after a takeoff; the commands, truth and navdata."""
    cmd_t: list[float] = []
    cmd: list[tuple[bool, float, float, float, float]] = []
    pose_rows: list[tuple[float, ...]] = []
    nav_rows: list[tuple[float, ...]] = []
    next_pose = [0.0]
    next_nav = [0.0]

    def advance_to(t_end: float) -> None:
        while world.t_s < t_end - 1e-12:
            t_next = min(t_end, next_pose[0], next_nav[0])
            if t_next > world.t_s:
                world.step(t_next - world.t_s)
            if world.t_s >= next_pose[0] - 1e-12:
                truth = world.truth
                pose_rows.append((truth.t_s, *truth.position_g_m.tolist(), truth.roll_rad, truth.pitch_rad,
                                  truth.yaw_rad))
                next_pose[0] += MOCAP_PERIOD_S
            if world.t_s >= next_nav[0] - 1e-12:
                report = world.navdata_report()
                roll, pitch, yaw = body_from_drone_attitude(report.theta_rad, report.phi_rad, report.psi_rad)
                velocity = body_from_drone_vector(report.vx_m_s, report.vy_m_s, report.vz_m_s)
                airborne = report.ctrl_state_major in (3, 4, 7)  # flying, hovering, go-to-fix
                if not nav_rows or report.t_capture_s > nav_rows[-1][0]:
                    nav_rows.append((report.t_capture_s, roll, pitch, yaw, report.altitude_m, *velocity,
                                     float(airborne)))
                next_nav[0] += NAVDATA_PERIOD_S

    def send(command: PilotCommand, duration_s: float) -> None:
        t_end = world.t_s + duration_s
        while world.t_s < t_end - 1e-9:
            world.pcmd(command)
            cmd_t.append(world.t_s)
            cmd.append((command.hover, command.roll, command.pitch, command.gaz, command.yaw))
            advance_to(min(t_end, world.t_s + AT_PERIOD_S))

    world.command(FlightAction.TAKEOFF)
    deadline = world.t_s + _TAKEOFF_TIMEOUT_S
    while world.truth.mode is not Mode.HOVERING and world.t_s < deadline:
        send(PilotCommand.hovering(), 0.3)
    send(PilotCommand.hovering(), 1.0)
    for command, duration in excitation_script(seed, **script_options):
        send(command, duration)

    c = np.array(cmd, dtype=float)
    p = np.array(pose_rows)
    n = np.array(nav_rows)
    return FlightData(
        source=f"simulated excitation flight, seed {seed}",
        commands=CommandSeries(np.array(cmd_t), c[:, 0] > 0.5, c[:, 1], c[:, 2], c[:, 3], c[:, 4]),
        pose=PoseSeries(p[:, 0], p[:, 1:4], p[:, 4], p[:, 5], p[:, 6]),
        navdata=NavdataSeries(n[:, 0], n[:, 1], n[:, 2], n[:, 3], n[:, 4], n[:, 5:8], n[:, 8] > 0.5),
    )
