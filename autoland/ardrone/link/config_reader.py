"""Reading the drone's configuration file: TCP to the control port (5559), `AT*CTRL=seq,4,0`,
then the dump (docs/protocol.md, section 1, "Config file").

A real socket with a bounded read: the whole read gives up after `timeout_s`; while nothing has
come, the request is sent again every `retry_s` (the AT datagram may be lost); the dump ends at a
NUL byte (the simulated drone's), at `idle_s` of silence after data (a real drone just stops
sending), or when the drone closes the connection; more than `max_bytes` is refused.
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from autoland.ardrone.drone_link import LinkError, LinkTimeout


def fetch_config_file(address: tuple[str, int], request: Callable[[], None], *, timeout_s: float, retry_s: float,
                      idle_s: float, max_bytes: int, clock: Callable[[], float]) -> str:
    """The dump's text (up to its NUL). `request()` sends AT*CTRL=seq,4,0 once the connection is up.
    Raises LinkError when the port refuses, LinkTimeout when nothing arrives within `timeout_s`."""
    host, port = address
    deadline = clock() + timeout_s
    try:
        sock = socket.create_connection(address, timeout=timeout_s)
    except OSError as exc:
        raise LinkError(f"cannot connect to the control port {host}:{port} (TCP): {exc}") from None
    data = bytearray()
    with sock:
        request()
        next_request = clock() + retry_s
        last_data_t = clock()
        while b"\x00" not in data:
            now = clock()
            if data and now - last_data_t >= idle_s:
                break
            if now >= deadline:
                if data:
                    break
                raise LinkTimeout(f"no configuration file from {host}:{port} within {timeout_s} s "
                                  f"of AT*CTRL=seq,4,0")
            if not data and now >= next_request:
                request()
                next_request = now + retry_s
            until = min(deadline, last_data_t + idle_s if data else next_request)
            sock.settimeout(max(0.001, until - now))
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:
                raise LinkError(f"control port {host}:{port}: {exc}") from None
            if not chunk:
                break  # the drone closed the connection: the dump is complete
            data += chunk
            last_data_t = clock()
            if len(data) > max_bytes:
                raise LinkError(f"configuration file from {host}:{port} longer than {max_bytes} bytes")
    if not data:
        raise LinkTimeout(f"control port {host}:{port} closed without sending the configuration file")
    return bytes(data).split(b"\x00", 1)[0].decode("ascii", "replace")
