"""The operator's commands to the autopilot (config `control.operator`): land now, cut the motors,
pause the autopilot (the drone's own hover), nudge it by hand while paused, resume.

Pure: a command comes in with its time (`command(cmd, now_s)`), and the autopilot asks each step
whether the operator takes over (`guard`), or holds the machine while paused (`hold`). The keys
that send them are the station's (autoland/station/keys.py).

While paused the landing state machine does not step (its state's timeout waits; the flight's
own time and its limits do not), the failsafes and the limits keep guarding (one taking over
ends the pause). A nudge is a PCMD of `nudge_command` on one axis for
`nudge_s`, then the hover again. Resuming re-enters a state that starts from where the drone now
is: ACQUIRE when the marker is in view, else the searching state it was paused in (CLIMB,
APPROACH, HOLD) or HOLD (from which a lost marker is searched for as after any loss).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

from autoland.config import FRACTION, POSITIVE
from autoland.control.machine import Go, StateMachine
from autoland.control.states import AIRBORNE, State
from autoland.types import FlightAction, PilotCommand

if TYPE_CHECKING:
    from collections.abc import Callable

    from autoland.control.failsafe import Failsafes


class OperatorCommand(str, Enum):
    LAND = "land"  # land where it is (the result is "aborted", like Ctrl-C)
    CUT = "cut"  # motors off at once (the result is "emergency")
    PAUSE = "pause"
    RESUME = "resume"
    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    UP = "up"
    DOWN = "down"


# The PCMD field each nudge moves and its sign (the drone's conventions, autoland.types.PilotCommand).
NUDGES: dict[OperatorCommand, tuple[str, float]] = {
    OperatorCommand.FORWARD: ("pitch", -1.0),
    OperatorCommand.BACK: ("pitch", 1.0),
    OperatorCommand.LEFT: ("roll", -1.0),
    OperatorCommand.RIGHT: ("roll", 1.0),
    OperatorCommand.TURN_LEFT: ("yaw", -1.0),
    OperatorCommand.TURN_RIGHT: ("yaw", 1.0),
    OperatorCommand.UP: ("gaz", 1.0),
    OperatorCommand.DOWN: ("gaz", -1.0),
}

# Where a pause may begin: flying under the autopilot's commands, not taking off or landing.
PAUSABLE = frozenset({
    State.CLIMB, State.APPROACH, State.ACQUIRE, State.CENTRE, State.ALIGN, State.DESCEND, State.HOLD,
    State.REACQUIRE,
})
_RESUMED_AS_IS = frozenset({State.CLIMB, State.APPROACH, State.HOLD})


@dataclass(frozen=True)
class OperatorParams:
    nudge_command: float = field(metadata={**FRACTION, "min": 0, "min_exclusive": True})  # PCMD fraction of a nudge
    nudge_s: float = field(metadata={**POSITIVE, "max": 10})  # how long one key press pushes


@dataclass(frozen=True)
class OperatorEvent:
    t_s: float
    command: str
    note: str  # what it did ("paused in APPROACH", "ignored: not flying" ...)


class Operator:
    def __init__(self, params: OperatorParams):
        self.params = params
        self.paused_state: State | None = None  # the state paused in (None: not paused)
        self.paused_since_s: float | None = None
        self.events: list[OperatorEvent] = []
        self._request: tuple[str, str, str] | None = None  # (kind, result, reason): land or cut, taken by guard
        self._nudge: tuple[PilotCommand, float] | None = None  # (command, until)
        self._resume = False

    @property
    def paused(self) -> bool:
        return self.paused_state is not None

    def _log(self, now_s: float, command: str, note: str) -> str:
        self.events.append(OperatorEvent(now_s, command, note))
        return note

    def command(self, command: OperatorCommand, now_s: float, state: State | None) -> str:
        """Take one command; returns one line saying what it does."""
        name = command.value
        if command is OperatorCommand.LAND:
            self._request = ("land", "aborted", "operator: land now")
            return self._log(now_s, name, "landing where it is")
        if command is OperatorCommand.CUT:
            self._request = ("cut", "emergency", "operator: motors cut")
            return self._log(now_s, name, "cutting the motors")
        if command is OperatorCommand.PAUSE:
            if self.paused:
                return self._log(now_s, name, "already paused")
            if state not in PAUSABLE:
                return self._log(now_s, name, f"not in {state}: only while the autopilot flies")
            self.paused_state, self.paused_since_s, self._nudge = state, now_s, None
            return self._log(now_s, name, f"paused in {state}: hovering (nudge, or resume)")
        if command is OperatorCommand.RESUME:
            if not self.paused:
                return self._log(now_s, name, "not paused")
            self._resume = True
            return self._log(now_s, name, "resuming the autopilot")
        axis, sign = NUDGES[command]
        if not self.paused:
            return self._log(now_s, name, "ignored: pause first")
        values = {"roll": 0.0, "pitch": 0.0, "gaz": 0.0, "yaw": 0.0}
        values[axis] = sign * self.params.nudge_command
        push = PilotCommand(False, values["roll"], values["pitch"], values["gaz"], values["yaw"])
        self._nudge = (push, now_s + self.params.nudge_s)
        return self._log(now_s, name, f"nudge {name.replace('_', ' ')} for {self.params.nudge_s:g} s")

    def request_land(self, result: str, reason: str) -> None:
        """A landing the station decides (e.g. the wrong marker in view), with its own result."""
        if self._request is None:
            self._request = ("land", result, reason)

    def guard(self, now_s: float, state: State | None, failsafes: Failsafes) -> Go | None:
        """A land or cut request, taken over in this tick (a failsafe guard, after the autopilot's own)."""
        if self._request is None:
            return None
        (kind, result, reason), self._request = self._request, None
        self._end_pause()
        if kind == "cut":
            if state in (State.EMERGENCY, State.DONE):
                return None
            failsafes.result, failsafes.reason = result, reason
            return Go(State.EMERGENCY, reason)
        if state in (State.IDLE, State.DRY_RUN):
            return failsafes.finish("dry_run" if failsafes.dry_run else result, f"{reason} before takeoff")
        if state in AIRBORNE and state is not State.LAND_HERE:
            return failsafes.land_here(result, reason)
        return None

    def _end_pause(self) -> None:
        self.paused_state = self.paused_since_s = self._nudge = None
        self._resume = False

    def hold(self, now_s: float, machine: StateMachine, guard: Callable[[float], Go | None],
             acquired: bool) -> tuple[FlightAction, PilotCommand] | None:
        """While paused: this tick's hover or nudge, the machine held (None: the machine steps)."""
        if self.paused_state is None or self.paused_since_s is None:
            return None
        paused_for_s = now_s - self.paused_since_s
        if machine.state is not self.paused_state:  # cannot happen while held; never hold a foreign state
            self._end_pause()
            return None
        decision = guard(now_s)
        if decision is not None:  # a failsafe or a limit: it takes over, the pause ends
            self._end_pause()
            machine.go(decision.state, now_s, decision.reason)
            return None
        if self._resume:
            state = self.paused_state
            self._end_pause()
            target = State.ACQUIRE if acquired else (state if state in _RESUMED_AS_IS else State.HOLD)
            machine.go(target, now_s, f"operator: resumed after {paused_for_s:.1f} s paused in {state}")
            return None
        if self._nudge is not None and now_s < self._nudge[1]:
            return FlightAction.NONE, self._nudge[0]
        self._nudge = None
        return FlightAction.NONE, PilotCommand.hovering()
