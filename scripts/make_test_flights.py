#!/usr/bin/env python3
"""Regenerate the recorded test flights in tests/data/ (replayed by tests/test_replay_flights.py).

Each is a real flight of the simulated AR.Drone over real loopback sockets, flown as `autoland fly
--sim` flies: SimDroneServer (the world stepped in real time, H.264 video in PaVE, navdata and AT
over UDP), ArDroneLink, preflight and the RealtimeStation, recorded by FlightRecorder:

    clean.mcap          a clean landing
    marker_lost.mcap    the video stalls for a while over the marker (marker lost), then comes back
    navdata_loss.mcap   15 % of the navdata datagrams never arrive

    .venv/bin/python scripts/make_test_flights.py [--only NAME] [--out DIR]

Flights are real time (~30-40 s each) and not bit-for-bit repeatable (threads, wall clock), so a
regenerated file differs from the committed one; the replay tests compare a file with itself.
Each file must stay under 2 MB (checked here).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autoland.ardrone.link import ArDroneLink  # noqa: E402
from autoland.params import load_config  # noqa: E402
from autoland.record.metadata import flight_metadata  # noqa: E402
from autoland.record.reader import read_recording  # noqa: E402
from autoland.record.recorder import FlightRecorder  # noqa: E402
from autoland.sim.server import SimDroneServer  # noqa: E402
from autoland.sim.world import SimWorld  # noqa: E402
from autoland.station.preflight import run_preflight  # noqa: E402
from autoland.station.realtime import RealtimeStation  # noqa: E402
from autoland.station.replay import replay_recording  # noqa: E402

MAX_BYTES = 2_000_000
# Test data must stay small (<= 2 MB a flight of 30-40 s): video is most of a recording (P-frames
# of the moving floor, ~1.4 KB each), so the simulated camera streams 15 fps with an IDR every 2 s
# a tenth of the renderer's sensor noise and constant quality instead of the drone's 1000 kbps average
# (which alone is 4 MB a flight; the drone: 30 fps, an IDR every 0.5 s). Everything else is the default config.
OVERRIDES = {
    "server": {"video_fps": 15.0, "video_gop": 30},
    "sim": {"camera_fps": 15.0, "render": {"noise_std": 0.25, "video_bitrate_kbps": 0}},
}


class _Events:
    """A status sink for RealtimeStation that calls `on_state(state)` at each transition."""

    def __init__(self, on_state):
        self.on_state = on_state

    def message(self, text: str) -> None:
        state = text.split(":", 1)[0]
        if state.isupper():
            self.on_state(state)

    def update(self, now_s: float, state: str, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def fly(
    name: str,
    out_dir: Path,
    *,
    seed: int,
    faults: dict | None = None,
    stall_in_state: tuple[str, float, float] | None = None,
    max_s: float = 90.0,
) -> Path:
    config = load_config(overrides=OVERRIDES)
    world = SimWorld(config, seed=seed)
    fault_params = dataclasses.replace(config.server.faults, seed=seed, **(faults or {}))
    path = out_dir / f"{name}.mcap"
    path.unlink(missing_ok=True)
    with SimDroneServer(world, params=config.server, faults=fault_params) as server:
        ports = server.ports
        link = ArDroneLink("127.0.0.1", ports["at"], ports["navdata"], ports["video"], params=config.link,
                           control_port=ports["control"])
        metadata = flight_metadata(
            config,
            drone={"simulated": True, "seed": seed, "faults": dataclasses.asdict(fault_params)},
            mode="sim over loopback",
            test_flight=name,
            command_line="scripts/make_test_flights.py",
        )
        stalled: list[str] = []

        def on_state(state):
            if stall_in_state and state == stall_in_state[0] and not stalled:
                stalled.append(state)  # the marker is lost while the video is stalled, once
                threading.Timer(stall_in_state[1], server.stall_video, args=(stall_in_state[2],)).start()

        with FlightRecorder.from_params(path, metadata, config.record) as recorder:
            with link:
                report = run_preflight(link, config)  # as autoland fly: bottom camera, battery ...
                if not report.ok:
                    raise SystemExit(f"{name}: preflight refused: {report.lines()}")
                station = RealtimeStation(config, link, recorder=recorder, status=_Events(on_state))
                result = station.run(max_s=max_s)
                touchdown = server.touchdown
            stats = recorder.stats
    size = path.stat().st_size
    rec = read_recording(path)
    outcome = result.outcome.result if result.outcome else None
    states = [s["state"] for s in result.summary["states"]]
    print(f"{path}: {size / 1e6:.2f} MB, {len(rec.messages)} messages, dropped {stats.dropped}; outcome {outcome} "
          f"(true error {None if touchdown is None else round(touchdown.distance_to_marker_m * 100, 1)} cm); "
          f"states {' > '.join(states)}")
    replay = replay_recording(rec)
    print("  replay: " + "; ".join(line for line in replay.lines() if line.startswith(("estimate", "states"))))
    if size > MAX_BYTES:
        raise SystemExit(f"{path}: {size} bytes is over the {MAX_BYTES}-byte limit for test data")
    return path


FLIGHTS: dict[str, dict[str, Any]] = {
    "clean": dict(seed=1),
    "marker_lost": dict(seed=2, stall_in_state=("CENTRE", 0.8, 2.5)),
    "navdata_loss": dict(seed=5, faults={"navdata_loss": 0.15}),
}


def main() -> None:
    parser = argparse.ArgumentParser(description="Regenerate the recorded test flights.")
    parser.add_argument("--out", type=Path, default=REPO / "tests" / "data")
    parser.add_argument("--only", choices=sorted(FLIGHTS))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, kwargs in FLIGHTS.items():
        if args.only and name != args.only:
            continue
        fly(name, args.out, **kwargs)


if __name__ == "__main__":
    main()
