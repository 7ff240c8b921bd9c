"""`autoland decode navdata|video`: inspect raw AR.Drone captures with the project's codecs."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import click

from autoland.ardrone.navdata import NavdataError, RawOption, parse_navdata_stream
from autoland.ardrone.pave import PaveSplitter
from autoland.ardrone.states import CtrlState, state_flag_names
from autoland.cli.output import UserFacingError

# The runtime stack (OpenCV, PyAV, the simulator, the config's sections) is imported by the
# command when it runs, so that the command line starts without it.

VIDEO_CHUNK_BYTES = 65536  # fed like TCP reads, so the splitter works as it does live


@click.group("decode")
def decode_group() -> None:
    """Decode raw captures: navdata datagrams, PaVE/H.264 video."""


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UserFacingError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: such floats become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def navdata_record(navdata) -> dict[str, Any]:
    """The JSON object of one datagram (every decoded field)."""

    demo = navdata.demo
    return {
        "sequence": navdata.sequence,
        "state": int(navdata.state),
        "flags": state_flag_names(navdata.state),
        "vision_flag": navdata.vision_flag,
        "checksum_ok": navdata.checksum_ok,
        "demo": None
        if demo is None
        else {
            name: _finite(getattr(demo, name))
            for name in (
                "ctrl_state_major", "ctrl_state_minor", "battery_pct", "theta_mdeg", "phi_mdeg",
                "psi_mdeg", "altitude_mm", "vx_mm_s", "vy_mm_s", "vz_mm_s",
            )
        },  # fmt: skip
        "options": navdata.tags,
    }


def _navdata_summary(path: Path, index: int, navdata) -> str:
    lines = [
        f"{path} #{index}: sequence {navdata.sequence}, state 0x{int(navdata.state):08X} "
        f"[{' '.join(state_flag_names(navdata.state)) or '-'}], vision flag {navdata.vision_flag}, "
        f"checksum {'ok' if navdata.checksum_ok else 'BAD'}"
    ]
    demo = navdata.demo
    if demo is not None:
        try:
            ctrl = CtrlState(demo.ctrl_state_major).name.lower()
        except ValueError:
            ctrl = "unknown"
        lines.append(
            f"  demo: {ctrl} ({demo.ctrl_state_major}/{demo.ctrl_state_minor}), battery {demo.battery_pct} %, "
            f"theta {demo.theta_mdeg / 1000:.3f} deg, phi {demo.phi_mdeg / 1000:.3f} deg, "
            f"psi {demo.psi_mdeg / 1000:.3f} deg, altitude {demo.altitude_m:.3f} m, "
            f"v ({demo.vx_m_s:.3f}, {demo.vy_m_s:.3f}, {demo.vz_m_s:.3f}) m/s"
        )
    names = []
    for opt in navdata.options:
        if isinstance(opt, RawOption):
            names.append(f"{opt.tag} {opt.name} (raw, {len(opt.data) + 4} B)")
        else:
            names.append(f"{opt.tag} {opt.NAME}")
    lines.append(f"  options: {', '.join(names) if names else 'none'}")
    return "\n".join(lines)


@decode_group.command("navdata")
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per datagram, one per line.")
def navdata_command(files: tuple[Path, ...], as_json: bool) -> None:
    """Decode navdata datagrams (one per file, or several back to back)."""

    decoded = []
    for path in files:
        data = _read(path)
        if not data:
            raise UserFacingError(f"{path}: empty file")
        try:
            decoded.append((path, parse_navdata_stream(data)))
        except NavdataError as exc:
            raise UserFacingError(f"{path}: not valid navdata: {exc}") from None
    for path, datagrams in decoded:
        for index, navdata in enumerate(datagrams, start=1):
            if as_json:
                click.echo(json.dumps(navdata_record(navdata)))
            else:
                click.echo(_navdata_summary(path, index, navdata))


def decode_video(data: bytes) -> dict[str, Any]:
    """Split and decode a raw PaVE capture: the JSON object of `autoland decode video`, plus
    private keys (leading underscore) for the readable summary."""
    from autoland.ardrone.h264 import H264Decoder

    splitter = PaveSplitter()
    decoder = H264Decoder()
    headers = []
    shape = None
    started = time.perf_counter()
    for start in range(0, len(data), VIDEO_CHUNK_BYTES):
        for frame in splitter.feed(data[start : start + VIDEO_CHUNK_BYTES]):
            headers.append(frame.header_fields())
            if frame.payload:
                for image in decoder.decode(frame.payload):
                    shape = image.shape
    elapsed = time.perf_counter() - started
    return {
        "frames": splitter.frames,
        "decoded": decoder.decoded,
        "resyncs": splitter.resyncs,
        "bytes_skipped": splitter.bytes_skipped,
        "width": None if shape is None else int(shape[1]),
        "height": None if shape is None else int(shape[0]),
        "headers": headers,
        "_errors": decoder.errors,
        "_skipped_before_idr": decoder.skipped_before_idr,
        "_skipped_after_error": decoder.skipped_after_error,
        "_incomplete_bytes": splitter.buffered,
        "_elapsed_s": elapsed,
    }


@decode_group.command("video")
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object: counts, size and every frame header.")
def video_command(file: Path, as_json: bool) -> None:
    """Split a raw PaVE capture (TCP 5555) into frames and decode them."""

    data = _read(file)
    report = decode_video(data)
    if report["frames"] == 0:
        raise UserFacingError(f"{file}: no PaVE frame in {len(data)} bytes")
    if as_json:
        click.echo(json.dumps({key: value for key, value in report.items() if not key.startswith("_")}))
        return
    types = {1: "IDR", 2: "I", 3: "P", 4: "headers"}
    size = "no picture" if report["width"] is None else f"{report['width']}x{report['height']} gray"
    rate = report["decoded"] / report["_elapsed_s"] if report["_elapsed_s"] > 0 else float("inf")
    click.echo(
        f"{file}: {report['frames']} frames, {report['decoded']} decoded ({size}), "
        f"{report['resyncs']} resyncs, {report['bytes_skipped']} bytes skipped, "
        f"{report['_errors']} decode errors, {report['_skipped_before_idr']} skipped before the first IDR"
        + (f", {report['_skipped_after_error']} skipped after errors" if report["_skipped_after_error"] else "")
    )
    if report["_incomplete_bytes"]:
        click.echo(f"  {report['_incomplete_bytes']} bytes at the end are an incomplete frame")
    click.echo(f"  split + decode {report['_elapsed_s'] * 1000:.1f} ms ({rate:.0f} frames/s)")
    for header in report["headers"]:
        click.echo(
            f"  #{header['frame_number']} {types.get(header['frame_type'], header['frame_type'])} "
            f"{header['payload_size']} B, t {header['timestamp_ms']} ms, header {header['header_size']} B, "
            f"{header['display_width']}x{header['display_height']}, stream {header['stream_id']}"
        )
