"""Config section `link:` of the station's link to an AR.Drone 2.0 (sources in config/default.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field

from autoland.config import PORT, POSITIVE


@dataclass(frozen=True)
class DroneSettings:
    """The drone configuration the station assumes: the preflight writes each key (AT*CONFIG) and
    reads it back from the configuration file (TCP 5559), refusing to fly on a difference. The
    ranges are the firmware's (SDK 2.0 config_keys.h; the simulated world's set_config has them too)."""

    # control:euler_angle_max
    euler_angle_max_rad: float = field(metadata={"min": 0, "min_exclusive": True, "max": 0.52})
    control_vz_max_m_s: float = field(metadata={"min": 0.2, "max": 2.0})  # control:control_vz_max (written in mm/s)
    control_yaw_rad_s: float = field(metadata={"min": 0.7, "max": 6.11})  # control:control_yaw
    outdoor: bool  # control:outdoor (the firmware's outdoor tuning)
    flight_without_shell: bool  # control:flight_without_shell (the outdoor hull: FALSE = indoor hull on)

    def config_values(self) -> dict[str, str]:
        """{"control:key": value text} as AT*CONFIG sends them (docs/protocol.md, section 1)."""
        return {
            "control:euler_angle_max": repr(float(self.euler_angle_max_rad)),
            "control:control_vz_max": f"{round(self.control_vz_max_m_s * 1000.0, 3):g}",
            "control:control_yaw": repr(float(self.control_yaw_rad_s)),
            "control:outdoor": "TRUE" if self.outdoor else "FALSE",
            "control:flight_without_shell": "TRUE" if self.flight_without_shell else "FALSE",
        }


@dataclass(frozen=True)
class LinkParams:
    host: str  # the drone is the Wi-Fi access point
    at_port: int = field(metadata=PORT)
    navdata_port: int = field(metadata=PORT)
    video_port: int = field(metadata=PORT)
    control_port: int = field(metadata=PORT)  # TCP: the configuration file after AT*CTRL=seq,4,0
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
    # Reading the configuration file (autoland/ardrone/link/config_reader.py): the whole read gives
    # up after timeout_s; CTRL 4 is sent again every retry_s while nothing came; without the NUL
    # that ends the simulated drone's dump, idle_s of silence ends it; more than max_bytes is refused.
    config_read_timeout_s: float = field(metadata={**POSITIVE, "max": 3600})
    config_read_retry_s: float = field(metadata={**POSITIVE, "max": 3600})
    config_read_idle_s: float = field(metadata={**POSITIVE, "max": 3600})
    config_read_max_bytes: int = field(metadata={"min": 1024, "max": 1 << 24})
    # What the preflight writes and verifies.
    drone: DroneSettings

    def validate(self) -> str | None:
        if self.config_ids is not None:
            for value in self.config_ids:
                if len(value) != 8 or any(c not in "0123456789abcdef" for c in value):
                    return f"config_ids: expected 8 lowercase hex digits each, got {value!r}"
        if self.ctrl_ack_interval_s >= self.config_ack_timeout_s:
            return "ctrl_ack_interval_s: must be shorter than config_ack_timeout_s"
        if self.config_read_retry_s >= self.config_read_timeout_s:
            return "config_read_retry_s: must be shorter than config_read_timeout_s"
        return None
