"""`autoland sim`: serves until Ctrl-C, printing the ports; errors are one line."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys


def test_autoland_sim_serves_until_ctrl_c():
    process = subprocess.Popen(
        [sys.executable, "-m", "autoland", "sim", "--at-port", "0", "--navdata-port", "0", "--video-port", "0",
         "--control-port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()
        match = re.search(r"AT udp/(\d+), navdata udp/(\d+), video tcp/(\d+)", line)
        assert match, line
        navdata_port = int(match.group(2))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.settimeout(2.0)
            client.sendto(b"\x01\x00\x00\x00", ("127.0.0.1", navdata_port))
            packet, _ = client.recvfrom(4096)
        assert len(packet) == 24 and packet[:4] == bytes.fromhex("88776655")
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert "stopped:" in out and "Traceback" not in err


def test_autoland_sim_port_in_use_is_one_line():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", 0))
        port = squatter.getsockname()[1]
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "autoland",
                "sim",
                "--at-port",
                str(port),
                "--navdata-port",
                "0",
                "--video-port",
                "0",
                "--control-port",
                "0",
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
    assert result.returncode == 1
    assert result.stderr.startswith("autoland: error: cannot listen on 127.0.0.1") and result.stderr.count("\n") == 1
