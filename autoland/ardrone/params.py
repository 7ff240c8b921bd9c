"""Config section `link:` of the station's link to an AR.Drone 2.0 (sources in config/default.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field

from autoland.config import PORT, POSITIVE


@dataclass(frozen=True)
class LinkParams:
    host: str  # the drone is the Wi-Fi access point
    at_port: int = field(metadata=PORT)
    navdata_port: int = field(metadata=PORT)
    video_port: int = field(metadata=PORT)
    # AT sender: the full control state (REF + PCMD) goes out this often.
    at_interval_s: float = field(metadata={"min": 0.005, "max": 0.1})
    # Navdata: the wake-up is re-sent after this long without a datagram.
    navdata_wake_after_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Sequence rules (autoland.ardrone.acceptor): a packet is accepted within this many numbers
    # ahead of the last one; this many suspicious packets in a row, following each other, are a
    # restart of the numbering the drone did not announce.
    navdata_sequence_window: int = field(metadata={"min": 1, "max": 2**31})
    navdata_resync_count: int = field(metadata={"min": 1, "max": 1000})
    # No navdata accepted for this long: the link clears the REF takeoff bit (the drone lands).
    link_lost_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Exit bootstrap into demo navdata (~15 Hz) or full navdata (~200 Hz).
    navdata_demo: bool
    # Config ACK handshake: wait this long for bit 6 after each CONFIG, resend up to `retries`.
    config_ack_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    config_retries: int = field(metadata={"min": 1})
    ctrl_ack_interval_s: float = field(metadata={**POSITIVE, "max": 3600})
    # CONFIG_IDS sent in front of every CONFIG; null = the default session (no CONFIG_IDS).
    config_ids: tuple[str, str, str] | None
    # Blocking calls give up after these.
    connect_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    takeoff_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    land_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    emergency_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    # Video: reconnect delay, silence that counts as a dead connection, decoder backlog bound.
    video_connect_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    video_reconnect_delay_s: float = field(metadata={"min": 0, "max": 3600})
    video_silence_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    video_max_pending_frames: int = field(metadata={"min": 1})
    video_max_payload_bytes: int = field(metadata={"min": 1024})

    def validate(self) -> str | None:
        if self.config_ids is not None:
            for value in self.config_ids:
                if len(value) != 8 or any(c not in "0123456789abcdef" for c in value):
                    return f"config_ids: expected 8 lowercase hex digits each, got {value!r}"
        if self.ctrl_ack_interval_s >= self.config_ack_timeout_s:
            return "ctrl_ack_interval_s: must be shorter than config_ack_timeout_s"
        return None
