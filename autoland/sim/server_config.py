"""The simulated drone's configuration file (TCP 5559 after `AT*CTRL=seq,4,0`). Pure.

The keys of an AR.Drone 2.0 on firmware 2.4.8 in the firmware's order, with their defaults
(SDK 2.0 `config_keys.h`; the control maxima are docs/protocol.md's), overlaid with what the
simulated firmware holds now: the values AT*CONFIG wrote (typed as the firmware stores them: a
float key reads back as `%.7e` of its float32, a boolean as TRUE/FALSE; a value that does not
parse is refused and the old one stays), the maxima the world actually flies with (a value the
world refused reads back as the one it kept), and the server's navdata and video settings. Keys
the firmware does not know are not in the file, as on the real drone.
"""

from __future__ import annotations

import re

from autoland.ardrone.config_file import float32, format_bool, format_config_file, format_float

FIRMWARE_VERSION = "2.4.8"  # general:num_version_soft: a released AR.Drone 2.0 firmware

_FLOAT_RE = re.compile(r"-?[0-9]\.[0-9]{7}e[+-][0-9]{2}")
_INT_RE = re.compile(r"-?[0-9]+")

# (key, default text). Floats are written as the firmware prints them.
DEFAULT_CONFIG: tuple[tuple[str, str], ...] = (
    ("general:num_version_config", "1"),
    ("general:num_version_mb", "34"),
    ("general:num_version_soft", FIRMWARE_VERSION),
    ("general:drone_serial", "000000000000"),
    ("general:soft_build_date", "autoland sim"),
    ("general:ardrone_name", "My ARDrone"),
    ("general:flying_time", "0"),
    ("general:navdata_demo", "TRUE"),
    ("general:navdata_options", "65537"),
    ("general:com_watchdog", "2"),
    ("general:video_enable", "TRUE"),
    ("general:vision_enable", "TRUE"),
    ("general:vbat_min", "9000"),
    ("control:altitude_max", "3000"),
    ("control:altitude_min", "50"),
    ("control:control_level", "0"),
    ("control:euler_angle_max", format_float(0.2094)),
    ("control:control_iphone_tilt", format_float(0.3491)),
    ("control:control_vz_max", format_float(700.0)),
    ("control:control_yaw", format_float(1.745)),
    ("control:outdoor", "FALSE"),
    ("control:flight_without_shell", "FALSE"),
    ("control:autonomous_flight", "FALSE"),
    ("control:manual_trim", "FALSE"),
    ("control:indoor_euler_angle_max", format_float(0.2094)),
    ("control:indoor_control_vz_max", format_float(700.0)),
    ("control:indoor_control_yaw", format_float(1.745)),
    ("control:outdoor_euler_angle_max", format_float(0.3491)),
    ("control:outdoor_control_vz_max", format_float(1000.0)),
    ("control:outdoor_control_yaw", format_float(3.491)),
    ("control:flying_mode", "0"),
    ("control:hovering_range", "1000"),
    ("control:flight_anim", "0,0"),
    ("network:ssid_single_player", "ardrone2_sim"),
    ("network:ssid_multi_player", "ardrone2_sim"),
    ("network:wifi_mode", "0"),
    ("network:wifi_rate", "0"),
    ("network:owner_mac", "00:00:00:00:00:00"),
    ("pic:ultrasound_freq", "8"),
    ("pic:ultrasound_watchdog", "3"),
    ("video:camif_fps", "30"),
    ("video:codec_fps", "30"),
    ("video:camif_buffers", "2"),
    ("video:num_trackers", "12"),
    ("video:video_codec", "129"),
    ("video:video_slices", "0"),
    ("video:video_live_socket", "0"),
    ("video:bitrate", "1000"),
    ("video:max_bitrate", "4000"),
    ("video:bitrate_control_mode", "0"),
    ("video:video_channel", "0"),
    ("video:video_on_usb", "FALSE"),
    ("leds:leds_anim", "0,0,0"),
    ("detect:enemy_colors", "1"),
    ("detect:groundstripe_colors", "16"),
    ("detect:enemy_without_shell", "0"),
    ("detect:detect_type", "3"),
    ("detect:detections_select_h", "0"),
    ("detect:detections_select_v_hsync", "0"),
    ("detect:detections_select_v", "0"),
    ("syslog:output", "7"),
    ("syslog:max_size", "102400"),
    ("syslog:nb_files", "5"),
    ("custom:application_id", "00000000"),
    ("custom:application_desc", "Default application configuration"),
    ("custom:profile_id", "00000000"),
    ("custom:profile_desc", "Default profile configuration"),
    ("custom:session_id", "00000000"),
    ("custom:session_desc", "Default session configuration"),
)
_DEFAULTS = dict(DEFAULT_CONFIG)


def stored_value(key: str, written: str, current: str) -> str:
    """What the firmware stores for `AT*CONFIG=key,written`, typed like the key's `current` value;
    a value that does not parse as that type is refused (`current` stays)."""
    text = written.strip().strip('"')
    try:
        if _FLOAT_RE.fullmatch(current):
            return format_float(float32(float(text)))
        if current in ("TRUE", "FALSE"):
            return format_bool(text.upper() == "TRUE") if text.upper() in ("TRUE", "FALSE") else current
        if _INT_RE.fullmatch(current):
            return str(int(text)) if _INT_RE.fullmatch(text) else current
    except (ValueError, OverflowError):
        return current
    return text


def config_file_text(world, written: dict[str, str], protocol: dict[str, str]) -> str:
    """The file for a world (its maxima, altitude limits) after the CONFIGs `written` (key -> last
    value sent) with the server's own `protocol` values (navdata mode and options, video channel)."""
    values = dict(_DEFAULTS)
    for key, text in written.items():
        if key in values:
            values[key] = stored_value(key, text, values[key])
    flown = {
        "control:euler_angle_max": format_float(world.euler_angle_max_rad),
        "control:control_vz_max": format_float(world.control_vz_max_m_s * 1000.0),
        "control:control_yaw": format_float(world.control_yaw_rad_s),
        "control:altitude_max": str(int(round(world.altitude_max_m * 1000.0))),
        "control:altitude_min": str(int(round(world.altitude_min_m * 1000.0))),
    }
    values.update(flown)
    values.update({key: text for key, text in protocol.items() if key in values})
    return format_config_file(values.items())
