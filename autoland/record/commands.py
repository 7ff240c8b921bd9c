"""What the station asked of a replayed drone, against what the recorded flight sent.

`ReplayDrone` logs the calls it receives as `ReceivedCommand`s; `recorded_at_timeline` reads the
recorded AT datagrams into the control state each left the drone with; `compare_commands` holds
the two against each other (each replayed PCMD against the PCMD the drone flew with meanwhile,
and the REF edges the calls imply against those recorded).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

from autoland.ardrone.at import REF_EMERGENCY_BIT, REF_TAKEOFF_BIT, AtError, parse_at_datagram, parsed_pcmd
from autoland.ardrone.drone_link import navdata_airborne, navdata_emergency
from autoland.ardrone.navdata import Navdata
from autoland.record.reader import RecordedMessage
from autoland.types import PilotCommand


@dataclass(frozen=True)
class ReceivedCommand:
    """What the station asked of the ReplayDrone, at replay time t_s."""

    t_s: float
    name: str  # takeoff land emergency reset_emergency pilot flat_trim set_config select_camera
    value: object = None  # the PilotCommand, (key, value), camera name; for actions the Navdata then



# -- what the original flight sent ---------------------------------------------------------


@dataclass(frozen=True)
class AtState:
    """The control state an AT datagram left the drone with."""

    t_s: float
    takeoff: bool
    emergency: bool
    pilot: PilotCommand | None  # the datagram's PCMD, None if it had none
    others: tuple[str, ...]  # the other commands' names (CONFIG, CTRL, FTRIM, COMWDG ...)


def recorded_at_timeline(messages: list[RecordedMessage]) -> tuple[list[AtState], int]:
    """Every recorded AT datagram as the state it sent; plus how many could not be parsed."""
    states, bad = [], 0
    takeoff = emergency = False
    for message in messages:
        try:
            commands = parse_at_datagram(message.data)
        except AtError:
            bad += 1
            continue
        pilot, others = None, []
        for command in commands:
            try:
                if command.name == "REF" and command.args and isinstance(command.args[0], int):
                    takeoff = bool(command.args[0] & REF_TAKEOFF_BIT)
                    emergency = bool(command.args[0] & REF_EMERGENCY_BIT)
                elif command.name in ("PCMD", "PCMD_MAG"):
                    pilot = parsed_pcmd(command)[1]
                else:
                    others.append(command.name)
            except AtError:
                bad += 1
        states.append(AtState(message.t_s, takeoff, emergency, pilot, tuple(others)))
    return states, bad


@dataclass
class CommandComparison:
    pilot_compared: int = 0
    pilot_unmatched: int = 0  # no recorded AT datagram near the replayed command
    hover_mismatches: int = 0
    max_value_diff: float = 0.0  # largest |replayed - recorded| of roll/pitch/gaz/yaw
    value_diffs: list[float] = field(default_factory=list, repr=False)  # one per PCMD compared (0 for hovers)
    replayed_actions: list[tuple[float, str]] = field(default_factory=list)
    recorded_actions: list[tuple[float, str]] = field(default_factory=list)  # REF bit edges
    recorded_datagrams: int = 0
    unparsable_datagrams: int = 0

    def fraction_within(self, tolerance: float) -> float:
        """Share of the compared PCMDs that agree (same hover flag, values within tolerance)."""
        if not self.value_diffs:
            return 1.0
        return sum(1 for d in self.value_diffs if d <= tolerance) / len(self.value_diffs)

    @property
    def actions_agree(self) -> bool:
        return [a for _, a in self.replayed_actions] == [a for _, a in self.recorded_actions]


def expected_ref_edges(received: list[ReceivedCommand]) -> list[tuple[float, str]]:
    """The REF bit edges ArDroneLink would have sent for these calls, by its own rules: takeoff
    raises bit 9 unless already airborne; land and emergency drop it; emergency pulses bit 8
    unless navdata already shows emergency, reset_emergency only if it does."""
    edges: list[tuple[float, str]] = []
    takeoff_bit = False
    for call in received:
        if call.name not in ("takeoff", "land", "emergency", "reset_emergency"):
            continue
        navdata = call.value if isinstance(call.value, Navdata) else None
        in_emergency = navdata is not None and navdata_emergency(navdata)
        if call.name == "takeoff":
            if in_emergency or (navdata is not None and navdata_airborne(navdata)):
                continue
            if not takeoff_bit:
                edges.append((call.t_s, "takeoff"))
                takeoff_bit = True
        elif call.name == "land":
            if takeoff_bit:
                edges.append((call.t_s, "land"))
                takeoff_bit = False
        elif call.name in ("emergency", "reset_emergency"):
            if in_emergency == (call.name == "emergency"):
                continue  # already where it was asked to be: the link sends nothing
            if takeoff_bit:
                edges.append((call.t_s, "land"))
                takeoff_bit = False
            edges.append((call.t_s, "emergency"))
    return edges


def compare_commands(received: list[ReceivedCommand], recorded: tuple[list[AtState], int]) -> CommandComparison:
    """Replayed calls against the recorded AT datagrams: each replayed PCMD against the PCMD the
    drone was last sent before the next replayed one (what it flew with in between), and the
    REF edges the calls imply against those recorded."""
    states, bad = recorded
    result = CommandComparison(recorded_datagrams=len(states), unparsable_datagrams=bad)
    takeoff = emergency = False
    for state in states:
        if state.takeoff != takeoff:
            result.recorded_actions.append((state.t_s, "takeoff" if state.takeoff else "land"))
            takeoff = state.takeoff
        if state.emergency and not emergency:
            result.recorded_actions.append((state.t_s, "emergency"))
        emergency = state.emergency
    result.replayed_actions = expected_ref_edges(received)
    with_pilot = [s for s in states if s.pilot is not None]
    times = [s.t_s for s in with_pilot]
    pilots = [c for c in received if c.name == "pilot"]
    for k, command in enumerate(pilots):
        until = pilots[k + 1].t_s if k + 1 < len(pilots) else command.t_s + 0.1
        first = bisect.bisect_left(times, command.t_s - 1e-6)
        last = bisect.bisect_left(times, until - 1e-6) - 1
        if last < first:
            result.pilot_unmatched += 1  # nothing sent in between (AT loss, or the end)
            continue
        sent, got = with_pilot[last].pilot, command.value
        if sent is None or not isinstance(got, PilotCommand):
            continue  # not reached: with_pilot has a PCMD each, and "pilot" calls log a PilotCommand
        result.pilot_compared += 1
        if sent.hover != got.hover:
            result.hover_mismatches += 1
            result.value_diffs.append(math.inf)
        elif not got.hover:
            sent_values = (sent.roll, sent.pitch, sent.gaz, sent.yaw)
            got_values = (got.roll, got.pitch, got.gaz, got.yaw)
            diff = max(abs(a - b) for a, b in zip(sent_values, got_values, strict=True))
            result.max_value_diff = max(result.max_value_diff, diff)
            result.value_diffs.append(diff)
        else:
            result.value_diffs.append(0.0)
    return result
