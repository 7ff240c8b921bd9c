"""The link to an AR.Drone 2.0 over Wi-Fi: `ArDroneLink` and its threads, one module each."""

from autoland.ardrone.drone_link import LinkError, LinkHealth, LinkTimeout, VideoFrame
from autoland.ardrone.link.ardrone_link import CAMERA_CHANNELS, ArDroneLink

__all__ = ["CAMERA_CHANNELS", "ArDroneLink", "LinkError", "LinkHealth", "LinkTimeout", "VideoFrame"]
