"""The real-time station's flight actions: a landing never waits behind a blocking takeoff.

`ArDroneLink.takeoff` holds the takeoff bit until navdata says the drone flies (up to
`link.takeoff_timeout_s`). A LAND the autopilot asks meanwhile (navdata lost during the takeoff,
an abort) must go out at once, not after the climb. Real sockets on loopback: the simulated drone,
its takeoff slowed by a long motor spin-up so the window is wide.
"""

from __future__ import annotations

import threading
import time

import pytest

from autoland.cli.fly import open_link
from autoland.params import load_config
from autoland.station.realtime import RealtimeStation
from autoland.types import FlightAction

pytestmark = [pytest.mark.slow, pytest.mark.timeout(60)]


def _max_height_m(server, seconds: float) -> float:
    highest, end = 0.0, time.monotonic() + seconds
    while time.monotonic() < end:
        highest = max(highest, float(server.truth.position_g_m[2]))
        time.sleep(0.05)
    return highest


def test_a_land_asked_during_a_blocking_takeoff_goes_out_at_once():
    config = load_config(overrides={"sim": {"flight": {"takeoff_spinup_s": 3.0}}})
    with open_link("sim://", config) as (link, server):
        deadline = time.monotonic() + 5.0
        while link.latest_navdata() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        station = RealtimeStation(config, link, strategy="slicing")
        threading.Thread(target=station._action_loop, daemon=True).start()
        station._dispatch(FlightAction.TAKEOFF)  # blocks the action thread until the drone flies
        time.sleep(1.0)  # the motors spin up: the takeoff is under way
        assert server.takeoffs, "the takeoff did not start"
        station._dispatch(FlightAction.LAND)
        # Queued behind the takeoff, the land would go out only once the drone flies (spin-up 3 s,
        # then the climb to about 1 m): sent at once, the drone never leaves the floor.
        assert _max_height_m(server, 6.0) < 0.05
        station._stop.set()
