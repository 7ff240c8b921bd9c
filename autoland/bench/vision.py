"""`autoland bench vision`: detection and pose accuracy against ground truth, per height band.

Frames come from the simulator's own renderer (autoland.sim.render.FloorRenderer, the code path
`SimWorld.render_bottom` uses), pass through the simulator's H.264 encoder and the station's
decoder, then through the detector and both pose solvers, with and without the navdata attitude
hint. Poses are random: height uniform in the band, roll and pitch normal (clipped), any yaw,
and a lateral offset for which the whole marker is inside the frame ("fully visible"); heights
at which the marker cannot be fully visible are redrawn.

Everything is seeded; only the timings vary between runs. This module measures and formats; the
CLI (autoland/cli/bench.py) only parses options and writes files.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, get_args

import cv2
import numpy as np

from autoland.ardrone.h264 import H264Decoder, H264Encoder
from autoland.bench.vision_photos import photo_markdown, run_photo_bench
from autoland.frames import ground_from_body
from autoland.sim.render import FloorRenderer
from autoland.vision.camera import CameraModel
from autoland.vision.detector import MarkerDetector
from autoland.vision.params import CornerRefinement, PoseSolver
from autoland.vision.pipeline import VisionPipeline
from autoland.vision.pose import PoseError, PoseEstimator, _mirrored, ground_pose, marker_object_points

if TYPE_CHECKING:
    from autoland.params import AutolandConfig

BANDS_M: tuple[tuple[float, float], ...] = ((0.2, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0))
SOLVERS: tuple[PoseSolver, ...] = get_args(PoseSolver)
REFINEMENTS: tuple[CornerRefinement, ...] = get_args(CornerRefinement)
HINT_MODES = ("none", "imu", "imu_tilt")
# Frames whose two planar solutions differ by less than this cannot meaningfully flip.
FLIP_MIN_SEPARATION_RAD = math.radians(2.0)

# The acceptance figures at the default settings (median |height error| % per band).
ACCEPT_DETECTION = 0.99
ACCEPT_MEDIAN_HEIGHT_PCT = (0.6, 1.2, 2.5, 4.5)
ACCEPT_FLIP_RATE = 0.01


@dataclass(frozen=True)
class BenchSettings:
    frames_per_band: int = 400
    seed: int = 0
    solvers: tuple[PoseSolver, ...] = SOLVERS
    refinements: tuple[CornerRefinement, ...] = REFINEMENTS
    tilt_std_rad: float = math.radians(4.0)  # roll and pitch of a drone moving in slices
    tilt_max_rad: float = 0.2094  # control:euler_angle_max default (12 deg)
    hint_noise_rad: float = math.radians(0.5)  # navdata roll/pitch error
    margin_px: float = 4.0  # "fully visible": every corner this far inside the frame
    h264: bool = True  # through the simulator's encoder and the station's decoder
    marker_free_frames: int = 1000
    bands_m: tuple[tuple[float, float], ...] = BANDS_M
    photos: bool = False  # also the real photos, clean and degraded (autoland.bench.vision_photos)


@dataclass(frozen=True)
class TruePose:
    height_m: float
    ground_from_body: np.ndarray
    position_g_m: np.ndarray
    roll_rad: float
    pitch_rad: float
    up_body: np.ndarray  # z_G in B (what the hint and the flips are about)
    mirror_up_body: np.ndarray  # the same for the planar mirror of the true pose


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, float(a @ b))))


def _true_pose(camera: CameraModel, r_gb: np.ndarray, position: np.ndarray, roll: float, pitch: float) -> TruePose:
    r_gc = r_gb @ camera.body_from_camera
    centre = position + r_gb @ camera.camera_offset_body_m
    r_cg = r_gc.T
    t = -r_cg @ centre
    rvec = cv2.Rodrigues(r_cg)[0].reshape(3)
    mirror = ground_pose(cv2.Rodrigues(_mirrored(rvec, t))[0], t, camera)
    return TruePose(
        float(position[2]), r_gb, position, roll, pitch, r_gb[2, :].copy(), mirror.ground_from_body[2, :].copy()
    )


def _fully_visible(renderer, r_gb, position, margin_px: float) -> bool:
    corners = marker_object_points(renderer.marker.size_m)
    r_gc, centre = renderer.camera_pose(r_gb, position)
    in_camera = (corners - centre) @ r_gc
    if np.any(in_camera[:, 2] <= 0.05):
        return False
    px = renderer.project_g(corners, r_gb, position)
    w, h = renderer.camera.width_px, renderer.camera.height_px
    return bool(
        np.all(px >= margin_px) and np.all(px[:, 0] <= w - 1 - margin_px) and np.all(px[:, 1] <= h - 1 - margin_px)
    )


def sample_poses(renderer, band_m: tuple[float, float], count: int, settings: BenchSettings, rng) -> list[TruePose]:
    """Random poses in the band with the marker fully in view."""
    camera = renderer.camera
    poses: list[TruePose] = []
    attempts = 0
    while len(poses) < count:
        attempts += 1
        if attempts > 2000 * count:
            raise RuntimeError(f"cannot place a fully visible marker in band {band_m}")
        height = rng.uniform(*band_m)
        roll, pitch = np.clip(rng.normal(0.0, settings.tilt_std_rad, 2), -settings.tilt_max_rad, settings.tilt_max_rad)
        yaw = rng.uniform(-math.pi, math.pi)
        # Lateral offsets up to the half field of view at that height.
        x, y = rng.uniform(-0.5, 0.5, 2) * height
        r_gb = ground_from_body(float(roll), float(pitch), yaw)
        position = np.array([x, y, height])
        if _fully_visible(renderer, r_gb, position, settings.margin_px):
            poses.append(_true_pose(camera, r_gb, position, float(roll), float(pitch)))
    return poses


def _through_h264(frames: list[np.ndarray], fps: float) -> tuple[list[np.ndarray], list[float]]:
    """Encode as the simulator streams (gop 15) and decode as the station does; decode times."""
    height, width = frames[0].shape
    encoder, decoder = H264Encoder(width, height, fps=int(round(fps)), gop=15), H264Decoder()
    decoded, times = [], []
    for frame in frames:
        for payload, _ in encoder.encode(frame):
            start = time.perf_counter()
            out = decoder.decode(payload)
            times.append(time.perf_counter() - start)
            decoded.extend(out)
    if len(decoded) != len(frames):
        raise RuntimeError(f"H.264 round trip returned {len(decoded)} of {len(frames)} frames")
    return decoded, times


@dataclass
class _Cell:
    """Results of one (band, refinement, solver, hint) combination."""

    visible: int = 0
    detected: int = 0
    lateral_pct: list = field(default_factory=list)
    height_pct: list = field(default_factory=list)  # signed
    flipped: int = 0
    ambiguous: int = 0  # detected frames whose true pose and mirror differ by > FLIP_MIN_SEPARATION_RAD
    flips_avoided: int = 0
    other_nearer: int = 0
    pose_s: list = field(default_factory=list)

    def summary(self) -> dict:
        lateral = np.asarray(self.lateral_pct)
        height = np.asarray(self.height_pct)
        absolute = np.abs(height)

        def stat(values, fn):
            return float(fn(values)) if values.size else None

        return {
            "visible": self.visible,
            "detected": self.detected,
            "detection_rate": self.detected / self.visible if self.visible else None,
            "lateral_median_pct": stat(lateral, np.median),
            "lateral_p95_pct": stat(lateral, lambda v: np.percentile(v, 95)),
            "height_median_pct": stat(absolute, np.median),
            "height_p95_pct": stat(absolute, lambda v: np.percentile(v, 95)),
            "height_bias_pct": stat(height, np.mean),
            "flipped": self.flipped,
            "flip_rate": self.flipped / self.detected if self.detected else None,
            "ambiguous_frames": self.ambiguous,
            "other_nearer_rate": self.other_nearer / self.detected if self.detected else None,
            "flips_avoided": self.flips_avoided,
            "pose_ms_median": stat(np.asarray(self.pose_s) * 1e3, np.median),
        }


def _score(cell: _Cell, truth: TruePose, position: np.ndarray, chosen, other) -> None:
    error = position - truth.position_g_m
    cell.lateral_pct.append(100.0 * math.hypot(error[0], error[1]) / truth.height_m)
    cell.height_pct.append(100.0 * error[2] / truth.height_m)
    # Flipped: of the two planar solutions, the one whose tilt is farther from the truth was
    # taken, in frames where the two are distinguishable at all.
    # "Flipped" needs the truth clearly on the other's side: nearer it by more than half their
    # separation. When the truth lies between the two, neither is right and the miss is tilt noise
    # (counted apart as `other_nearer`).
    chosen_up, other_up = chosen.pose.ground_from_body[2, :], other.pose.ground_from_body[2, :]
    separation = _angle(chosen_up, other_up)
    if separation > FLIP_MIN_SEPARATION_RAD:
        cell.ambiguous += 1
        margin = _angle(chosen_up, truth.up_body) - _angle(other_up, truth.up_body)
        cell.other_nearer += int(margin > 0)
        cell.flipped += int(margin > separation / 2)


def run_vision_bench(config: AutolandConfig, settings: BenchSettings = BenchSettings(), progress=None) -> dict:
    """The whole benchmark; returns a JSON-ready dict (see `markdown_report`)."""
    camera = CameraModel.from_params(config.camera)
    renderer = FloorRenderer(camera, config.marker, config.sim.render)
    rng = np.random.default_rng(settings.seed)
    noise_rng = np.random.default_rng(settings.seed + 1)
    hint_rng = np.random.default_rng(settings.seed + 2)
    detectors = {
        r: MarkerDetector(config.marker, dataclasses.replace(config.vision, corner_refinement=r))
        for r in settings.refinements
    }
    estimators = {
        s: PoseEstimator(camera, config.marker, dataclasses.replace(config.vision, pose_solver=s))
        for s in settings.solvers
    }
    # none: the solver's own choice and tilt; imu: the navdata hint picks the solution (position
    # from the solver's rotation, eqs. 13-16); imu_tilt: the same choice, position from the
    # navdata tilt and the solver's yaw (vision.position_tilt: imu).
    hints = HINT_MODES
    tilt_estimators = {
        s: PoseEstimator(camera, config.marker, dataclasses.replace(config.vision, pose_solver=s, position_tilt="imu"))
        for s in settings.solvers
    }
    bands = []
    decode_s: list[float] = []
    render_s: list[float] = []
    detect_s: dict[str, list[float]] = {r: [] for r in settings.refinements}
    pose_s: dict[str, list[float]] = {s: [] for s in settings.solvers}
    for band in settings.bands_m:
        poses = sample_poses(renderer, band, settings.frames_per_band, settings, rng)
        frames = []
        for pose in poses:
            start = time.perf_counter()
            frames.append(renderer.render(pose.ground_from_body, pose.position_g_m, noise_rng))
            render_s.append(time.perf_counter() - start)
        if settings.h264:
            frames, times = _through_h264(frames, config.sim.camera_fps)
            decode_s.extend(times)
        cells = {(r, s, h): _Cell() for r in settings.refinements for s in settings.solvers for h in hints}
        for pose, frame in zip(poses, frames, strict=True):
            hint = (pose.roll_rad + hint_rng.normal(0.0, settings.hint_noise_rad),
                    pose.pitch_rad + hint_rng.normal(0.0, settings.hint_noise_rad))
            for refinement, detector in detectors.items():
                start = time.perf_counter()
                found = detector.detect(frame)
                detect_s[refinement].append(time.perf_counter() - start)
                for solver, estimator in estimators.items():
                    for hint_name in hints:
                        cell = cells[(refinement, solver, hint_name)]
                        cell.visible += 1
                        if not found:
                            continue
                        start = time.perf_counter()
                        try:
                            candidates = estimator.candidates(found[0].corners_px)
                            chosen, flip = estimator.choose(candidates, None if hint_name == "none" else hint)
                            final = (
                                tilt_estimators[solver].final_pose(chosen, hint)
                                if hint_name == "imu_tilt"
                                else chosen.pose
                            )
                        except PoseError:
                            continue
                        elapsed = time.perf_counter() - start
                        cell.pose_s.append(elapsed)
                        pose_s[solver].append(elapsed)
                        cell.detected += 1
                        cell.flips_avoided += int(flip)
                        other = candidates[1] if chosen is candidates[0] else candidates[0]
                        _score(cell, pose, final.position_g_m, chosen, other)
        bands.append(
            {
                "band_m": list(band),
                "results": [
                    {"refinement": r, "solver": s, "hint": h, **cells[(r, s, h)].summary()} for (r, s, h) in cells
                ],
            }
        )
        if progress:
            progress(f"band {band[0]:.1f}-{band[1]:.1f} m: {len(poses)} frames")
    marker_free = _marker_free(config, renderer, settings, rng, noise_rng) if settings.marker_free_frames else None
    ms = lambda values: float(np.median(values) * 1e3) if values else None  # noqa: E731
    result = {
        "settings": {
            **dataclasses.asdict(settings),
            "render_detail": config.sim.render.detail,
            "frame_px": [camera.width_px, camera.height_px],
            "opencv": cv2.__version__,
            "default_solver": config.vision.pose_solver,
            "default_refinement": config.vision.corner_refinement,
        },
        "timing_ms": {
            "render_median": ms(render_s),
            "decode_median": ms(decode_s),
            "detect_median": {r: ms(v) for r, v in detect_s.items()},
            "pose_median": {s: ms(v) for s, v in pose_s.items()},
        },
        "bands": bands,
        "marker_free": marker_free,
    }
    result["acceptance"] = acceptance(result, config)
    if settings.photos:
        if progress is not None:
            progress("real photos, clean and degraded")
        result["photos"] = run_photo_bench(config)
    return result


def _marker_free(config: AutolandConfig, renderer, settings: BenchSettings, rng, noise_rng) -> dict:
    """Frames of the floor alone: the drone far from the marker, any height, tilt and yaw."""
    detector = MarkerDetector(config.marker, config.vision)
    frames: list[np.ndarray] = []
    while len(frames) < settings.marker_free_frames:
        height = rng.uniform(0.2, 2.0)
        roll, pitch = np.clip(rng.normal(0.0, settings.tilt_std_rad, 2), -settings.tilt_max_rad, settings.tilt_max_rad)
        r_gb = ground_from_body(float(roll), float(pitch), rng.uniform(-math.pi, math.pi))
        distance, bearing = rng.uniform(3.0, 20.0), rng.uniform(-math.pi, math.pi)
        position = np.array([distance * math.cos(bearing), distance * math.sin(bearing), height])
        frames.append(renderer.render(r_gb, position, noise_rng))
    if settings.h264:
        frames, _ = _through_h264(frames, config.sim.camera_fps)
    configured = sum(len(detector.detect(f)) > 0 for f in frames)
    any_id = sum(len(detector.detect_all(f)) > 0 for f in frames)
    return {"frames": len(frames), "frames_with_configured_id": configured, "frames_with_any_id": any_id}


def _row(result: dict, band_index: int, refinement: str, solver: str, hint: str) -> dict | None:
    for row in result["bands"][band_index]["results"]:
        if (row["refinement"], row["solver"], row["hint"]) == (refinement, solver, hint):
            return row
    return None


def acceptance(result: dict, config: AutolandConfig) -> dict:
    """The acceptance figures at the default settings, each with pass/fail."""
    solver, refinement, mode = config.vision.pose_solver, config.vision.corner_refinement, default_hint_mode(config)
    checks = []
    for i, band in enumerate(result["bands"]):
        row = _row(result, i, refinement, solver, mode)
        if row is None:
            continue
        lo, hi = band["band_m"]
        limit = ACCEPT_MEDIAN_HEIGHT_PCT[i] if i < len(ACCEPT_MEDIAN_HEIGHT_PCT) else None
        checks.append(
            {
                "what": f"{lo}-{hi} m detection rate",
                "value": row["detection_rate"],
                "limit": f">= {ACCEPT_DETECTION}",
                "pass": row["detection_rate"] is not None and row["detection_rate"] >= ACCEPT_DETECTION,
            }
        )
        if limit is not None:
            value = row["height_median_pct"]
            checks.append({"what": f"{lo}-{hi} m median height error %", "value": value, "limit": f"<= {limit}",
                           "pass": value is not None and value <= limit})
        checks.append({"what": f"{lo}-{hi} m flip rate", "value": row["flip_rate"], "limit": f"<= {ACCEPT_FLIP_RATE}",
                       "pass": row["flip_rate"] is not None and row["flip_rate"] <= ACCEPT_FLIP_RATE})
    free = result.get("marker_free")
    if free:
        checks.append(
            {
                "what": f"detections in {free['frames']} marker-free frames",
                "value": free["frames_with_configured_id"],
                "limit": "== 0",
                "pass": free["frames_with_configured_id"] == 0,
            }
        )
    return {
        "solver": solver,
        "refinement": refinement,
        "hint": mode,
        "checks": checks,
        "pass": all(c["pass"] for c in checks),
    }


def default_hint_mode(config: AutolandConfig) -> str:
    if not config.vision.use_attitude_hint:
        return "none"
    return "imu_tilt" if config.vision.position_tilt == "imu" else "imu"


def _fmt(value, digits: int = 2, pct: bool = False) -> str:
    if value is None:
        return "–"
    if pct:
        return f"{100.0 * value:.1f}"
    return f"{value:.{digits}f}"


def markdown_report(result: dict) -> str:
    s = result["settings"]
    lines = [
        "## Vision benchmark",
        "",
        f"{s['frames_per_band']} fully visible frames per band, seed {s['seed']}, render detail `{s['render_detail']}` "
        f"({'320x240 sensor upscaled to ' if s['render_detail'] == 'sensor' else ''}"
        f"{s['frame_px'][0]}x{s['frame_px'][1]}), "
        f"{'through H.264, ' if s['h264'] else ''}tilt std {math.degrees(s['tilt_std_rad']):.1f} deg, "
        f"hint noise {math.degrees(s['hint_noise_rad']):.1f} deg, OpenCV {s['opencv']}.",
        "Errors are % of the true height; lateral = horizontal distance; bias = mean signed height error; "
        "flipped = the other planar solution was nearer the true tilt by more than half the two solutions' separation "
        "(among frames where they differ by > 2 deg; `other nearer` counts any margin). Hint: `none` the "
        "solver's choice; `imu` navdata roll/pitch pick the solution (position from "
        "its rotation, the paper's eqs. 13-16); `imu_tilt` the same pick, position from the navdata tilt and "
        "the solver's yaw.",
        "",
        "### Acceptance (default settings: "
        f"`{result['acceptance']['solver']}`, `{result['acceptance']['refinement']}`, hint "
        f"`{result['acceptance']['hint']}`)",
        "",
        "| check | value | limit | |",
        "|---|---|---|---|",
    ]
    for c in result["acceptance"]["checks"]:
        value = c["value"]
        shown = "–" if value is None else (f"{value:.4f}" if isinstance(value, float) else str(value))
        lines.append(f"| {c['what']} | {shown} | {c['limit']} | {'pass' if c['pass'] else '**FAIL**'} |")
    for band in result["bands"]:
        lo, hi = band["band_m"]
        lines += [
            "",
            f"### {lo:.1f}–{hi:.1f} m",
            "",
            "| solver | refinement | hint | detected % | lateral median % | lateral p95 % | height median % | "
            "height p95 % | height bias % | flipped % | other nearer % | flips avoided | pose ms |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in sorted(
            band["results"],
            key=lambda r: (
                r["solver"],
                REFINEMENTS.index(r["refinement"]) if r["refinement"] in REFINEMENTS else 9,
                r["hint"],
            ),
        ):
            lines.append(
                f"| {row['solver']} | {row['refinement']} | {row['hint']} | {_fmt(row['detection_rate'], pct=True)} | "
                f"{_fmt(row['lateral_median_pct'])} | {_fmt(row['lateral_p95_pct'])} | "
                f"{_fmt(row['height_median_pct'])} | "
                f"{_fmt(row['height_p95_pct'])} | {_fmt(row['height_bias_pct'])} | "
                f"{_fmt(row['flip_rate'], pct=True)} | "
                f"{_fmt(row['other_nearer_rate'], pct=True)} | {row['flips_avoided']} | "
                f"{_fmt(row['pose_ms_median'], 3)} |"
            )
    t = result["timing_ms"]
    lines += ["", "### Per-frame time (median ms, this machine)", "", "| stage | ms |", "|---|---|",
              f"| render (simulator) | {_fmt(t['render_median'])} |", f"| H.264 decode | {_fmt(t['decode_median'])} |"]
    lines += [f"| detect, refinement `{r}` | {_fmt(v)} |" for r, v in t["detect_median"].items()]
    lines += [f"| pose, `{s_}` (both solutions + choice) | {_fmt(v, 3)} |" for s_, v in t["pose_median"].items()]
    free = result.get("marker_free")
    if free:
        lines += [
            "",
            f"Marker-free frames: {free['frames']}, with the configured id detected: "
            f"{free['frames_with_configured_id']}, "
            f"with any id of the dictionary: {free['frames_with_any_id']}.",
        ]
    if result.get("photos"):
        lines += ["", "### Real photos", "", photo_markdown(result["photos"]).rstrip("\n")]
    return "\n".join(lines) + "\n"


def sweep(config: AutolandConfig, key: str, values: list, settings: BenchSettings, progress=None) -> dict:
    """One vision parameter varied at the default solver and refinement (how defaults were chosen)."""
    rows = []
    for value in values:
        varied = dataclasses.replace(config, vision=dataclasses.replace(config.vision, **{key: value}))
        trimmed = dataclasses.replace(
            settings,
            solvers=(varied.vision.pose_solver,),
            refinements=(varied.vision.corner_refinement,),
            marker_free_frames=settings.marker_free_frames,
        )
        result = run_vision_bench(varied, trimmed, progress)
        rows.append(
            {
                "value": value,
                "bands": [
                    _row(
                        result, i, varied.vision.corner_refinement, varied.vision.pose_solver, default_hint_mode(varied)
                    )
                    for i in range(len(result["bands"]))
                ],
                "marker_free": result["marker_free"],
                "detect_ms": result["timing_ms"]["detect_median"],
                "photos": result.get("photos"),
            }
        )
    return {"key": key, "rows": rows, "bands_m": [list(b) for b in settings.bands_m]}


def sweep_markdown(result: dict) -> str:
    bands = result["bands_m"]
    header = " | ".join(f"{lo}-{hi} m det % / h med % / lat p95 %" for lo, hi in bands)
    lines = [f"### `vision.{result['key']}`", "", f"| value | {header} | marker-free hits | detect ms |",
             "|---|" + "---|" * len(bands) + "---|---|"]
    for row in result["rows"]:
        cells = " | ".join(
            f"{_fmt(b['detection_rate'], pct=True)} / {_fmt(b['height_median_pct'])} / {_fmt(b['lateral_p95_pct'])}"
            for b in row["bands"]
        )
        free = row["marker_free"]["frames_with_configured_id"] if row["marker_free"] else "–"
        detect = next(iter(row["detect_ms"].values()))
        lines.append(f"| {row['value']} | {cells} | {free} | {_fmt(detect)} |")
    photo_rows = [row for row in result["rows"] if row.get("photos")]
    if photo_rows:
        lines += ["", "Real photos: markers found per degradation, autoland / OpenCV default; ChArUco tilt median deg, "
                  "wrong planar solutions.", ""]
        for row in photo_rows:
            photos = row["photos"]
            by = {(r["degradation"], r["detector"]): r["found"] for r in photos["rows"]}
            found = ", ".join(f"{d} {by[(d, 'autoland')]}/{by[(d, 'opencv')]}" for d, det in by if det == "opencv")
            charuco = photos["charuco"]["autoland"]
            lines.append(
                f"- {row['value']}: {found}; ChArUco {_fmt(charuco['tilt_median_deg'])} deg, "
                f"{charuco['wrong_solutions']}/{charuco['markers']} wrong"
            )
    return "\n".join(lines) + "\n"


def rendered_fix_source(config: AutolandConfig, seed: int, h264: bool = True):
    """A fix source for autoland.bench.flight_script.fly: each frame rendered at the truth
    of its capture time, streamed through H.264, processed by the vision pipeline with the latest
    navdata roll/pitch as the hint (as the station does)."""
    camera = CameraModel.from_params(config.camera)
    renderer = FloorRenderer(camera, config.marker, config.sim.render)
    pipeline = VisionPipeline(config, camera)
    rng = np.random.default_rng(seed + 200)
    codec = None
    if h264:
        codec = (
            H264Encoder(camera.width_px, camera.height_px, fps=int(round(config.sim.camera_fps)), gop=15),
            H264Decoder(),
        )

    def source(truth, nav):
        frame = renderer.render(truth.ground_from_body, truth.position_g_m, rng)
        if codec is not None:
            decoded = [g for payload, _ in codec[0].encode(frame) for g in codec[1].decode(payload)]
            if not decoded:
                return None
            frame = decoded[-1]
        hint = (nav.roll_rad, nav.pitch_rad) if nav is not None else None
        return pipeline.process(frame, truth.t_s, hint)

    return source
