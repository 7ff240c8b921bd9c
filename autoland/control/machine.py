"""A small clock-injected state machine: entry actions, guards, per-state timeouts, and a logged
reason for every transition. The landing states are autoland.control.states.State."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from autoland.control.states import State
from autoland.types import FlightAction, PilotCommand


class Transition(NamedTuple):
    state: State  # the state entered
    t_s: float
    reason: str


@dataclass(frozen=True)
class Go:
    """A state's step asks to leave: where to, and why (the reason is logged)."""

    state: State
    reason: str


@dataclass(frozen=True)
class StateSpec:
    # Entry action, run once on entering; its FlightAction is sent before the next PCMD.
    enter: Callable[[float], FlightAction]
    # One tick: the PCMD to send, or a Go (the next state's step then runs in the same tick).
    step: Callable[[float], PilotCommand | Go]
    timeout_s: float | None = None
    on_timeout: Callable[[float], Go] | None = None
    terminal: bool = False


class StateMachine:
    MAX_CHAIN = 6  # transitions within one tick; more is a bug in the guards

    def __init__(self, specs: dict[State, StateSpec], initial: State):
        self.specs = specs
        self.initial = initial
        self.state: State | None = None
        self.entered_s = 0.0
        self.transitions: list[Transition] = []
        self._pending_actions: list[FlightAction] = []

    def time_in_state(self, now_s: float) -> float:
        return now_s - self.entered_s

    def go(self, state: State, now_s: float, reason: str) -> None:
        if state not in self.specs:
            raise KeyError(f"no state {state!r}")
        self.state = state
        self.entered_s = now_s
        self.transitions.append(Transition(state, now_s, reason))
        action = self.specs[state].enter(now_s)
        if action is not FlightAction.NONE:
            self._pending_actions.append(action)

    def step(self, now_s: float,
             guard: Callable[[float], Go | None] | None = None) -> tuple[FlightAction, PilotCommand]:
        """One tick: start, global guards (failsafes), the state's timeout, then its step."""
        if self.state is None:
            self.go(self.initial, now_s, "start")
        for _ in range(self.MAX_CHAIN):
            state = self.state
            assert state is not None
            spec = self.specs[state]
            decision = guard(now_s) if guard is not None else None
            if decision is None and spec.timeout_s is not None and self.time_in_state(now_s) >= spec.timeout_s:
                decision = spec.on_timeout(now_s) if spec.on_timeout else Go(state, "timeout")
            if decision is None:
                result = spec.step(now_s)
                if not isinstance(result, Go):
                    return self._pop_action(), result
                decision = result
            self.go(decision.state, now_s, decision.reason)
        raise RuntimeError(f"state machine did not settle within one tick: {self.transitions[-self.MAX_CHAIN:]}")

    def _pop_action(self) -> FlightAction:
        # One action per tick, oldest first; a later tick sends the rest.
        return self._pending_actions.pop(0) if self._pending_actions else FlightAction.NONE
