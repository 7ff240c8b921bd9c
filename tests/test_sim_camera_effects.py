"""The renderer's camera effects, each measured: motion blur, defocus, low light, H.264 bitrate."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autoland.ardrone.h264 import H264Decoder, H264Encoder
from autoland.frames import ground_from_body
from autoland.params import load_config
from autoland.sim.render import FloorRenderer, line_kernel
from autoland.vision.camera import CameraModel

CONFIG = load_config()
CAMERA = CameraModel.from_params(CONFIG.camera)
LEVEL = ground_from_body(0.0, 0.0, 0.0)


def _renderer(**changes) -> FloorRenderer:
    return FloorRenderer(CAMERA, CONFIG.marker, dataclasses.replace(CONFIG.sim.render, **changes))


def _edge_width_10_90(profile: np.ndarray) -> float:
    """Width in samples of a rising edge between 10 % and 90 % of its swing (linear interpolation)."""
    lo, hi = float(profile.min()), float(profile.max())
    levels = [lo + f * (hi - lo) for f in (0.1, 0.9)]
    crossings = []
    for level in levels:
        i = int(np.argmax(profile >= level))
        a, b = profile[i - 1], profile[i]
        crossings.append(i - 1 + (level - a) / (b - a))
    return crossings[1] - crossings[0]


@pytest.mark.parametrize("streak", [(3.0, 0.0), (6.5, 0.0), (0.0, 10.0), (-4.0, 0.0)])
def test_the_motion_kernel_widens_a_sharp_edge_by_the_streak(streak):
    import cv2

    du, dv = streak
    step = np.zeros((64, 64), np.float32)
    if du:
        step[:, 32:] = 1.0
    else:
        step[32:, :] = 1.0
    blurred = cv2.filter2D(step, -1, line_kernel(du, dv), borderType=cv2.BORDER_REFLECT)
    profile = blurred[32, :] if du else blurred[:, 32]
    length = math.hypot(du, dv)
    # A box of L pixels turns a step into an L-pixel ramp: 10-90 % over 0.8 L (plus the splat's sub-pixel tent).
    assert _edge_width_10_90(profile) == pytest.approx(0.8 * length, abs=0.4)
    assert float(line_kernel(du, dv).sum()) == pytest.approx(1.0, abs=1e-6)


def test_the_streak_is_the_image_motion_of_the_marker_during_the_exposure():
    renderer = _renderer(exposure_s=0.01)
    position = np.array([0.0, 0.0, 1.0])
    fx_rendered = CAMERA.camera_matrix[0, 0] / renderer._scale[0]
    # 1 m/s sideways at 1 m: the marker moves fx * v * T / h pixels (opposite to the drone).
    du, dv = renderer.motion_streak_px(LEVEL, position, np.array([1.0, 0.0, 0.0]), None)
    assert math.hypot(du, dv) == pytest.approx(fx_rendered * 1.0 * 0.01 / 1.0, rel=0.03)
    # 2 rad/s of pitch rate: the view turns by 0.02 rad, ~fx * 0.02 pixels.
    du, dv = renderer.motion_streak_px(LEVEL, position, None, np.array([0.0, 2.0, 0.0]))
    assert math.hypot(du, dv) == pytest.approx(fx_rendered * 0.02, rel=0.03)
    # Still, or no exposure: no streak.
    assert renderer.motion_streak_px(LEVEL, position, None, None) == (0.0, 0.0)
    assert _renderer(exposure_s=0.0).motion_streak_px(LEVEL, position, np.array([1.0, 0, 0]), None) == (0.0, 0.0)


def test_motion_blur_in_a_render_widens_the_marker_edge():
    renderer = _renderer(exposure_s=0.02, blur_sigma_px=0.0, defocus_sigma_px_per_diopter=0.0)
    position = np.array([0.0, 0.0, 0.8])
    # The drone's x_B (nose) is image-up (-v); moving along y_G with yaw 0 moves the image along u.
    velocity = np.array([0.0, 0.6, 0.0])
    du, dv = renderer.motion_streak_px(LEVEL, position, velocity, None)
    assert abs(du) > 5.0 and abs(dv) < 0.1 * abs(du)
    still = renderer.render(LEVEL, position).astype(np.float64)
    moving = renderer.render(LEVEL, position, velocity_g_m_s=velocity).astype(np.float64)
    # The marker's left outer edge (paper white -> black square), on the middle row, in stream pixels.
    row = CAMERA.height_px // 2
    corners = renderer.project_g(np.array([[-CONFIG.marker.size_m / 2, 0.0, 0.0]]), LEVEL, position)[0]
    u0 = int(round(corners[0]))
    window = slice(u0 - 20, u0 + 20)
    # Expected: the still edge smeared by a box of the streak (stream pixels: twice the rendered ones).
    box = line_kernel(2.0 * du, 0.0)
    predicted = np.convolve(still[row], box[box.shape[0] // 2][::-1], mode="same")
    widths = [_edge_width_10_90(-profile[window]) for profile in (still[row], moving[row], predicted)]
    assert widths[1] > widths[0] + 0.6 * abs(du)
    assert widths[1] == pytest.approx(widths[2], abs=1.0)


def test_defocus_grows_away_from_the_focus_distance():
    renderer = _renderer(defocus_sigma_px_per_diopter=0.4, defocus_focus_distance_m=1.0)
    sigmas = {}
    for height in (0.3, 1.0, 2.0):
        r_gc, centre = renderer.camera_pose(LEVEL, np.array([0.0, 0.0, height]))
        camera_height = float(centre[2])
        sigmas[height] = renderer.defocus_sigma_px(r_gc, centre)
        assert sigmas[height] == pytest.approx(0.4 * abs(1.0 / camera_height - 1.0), rel=1e-6)
    assert sigmas[0.3] > sigmas[2.0] > sigmas[1.0]
    # In the picture: a sharper edge without defocus than with it, close to the floor.
    sharp = _renderer(defocus_sigma_px_per_diopter=0.0).render(LEVEL, np.array([0.0, 0.0, 0.3]))
    soft = renderer.render(LEVEL, np.array([0.0, 0.0, 0.3]))
    gradient = [float(np.abs(np.diff(image.astype(np.float64), axis=1)).max()) for image in (sharp, soft)]
    assert gradient[1] < 0.8 * gradient[0]


def test_low_light_keeps_the_brightness_by_gain_adds_noise_and_darkens_beyond_the_gain():
    position = np.array([5.0, 5.0, 1.0])  # floor only
    images = {}
    for light in (1.0, 0.25, 0.05):
        renderer = _renderer(light_level=light, auto_gain_max=8.0, vignetting=0.0)
        noisy = renderer.render(LEVEL, position, np.random.default_rng(3)).astype(np.float64)
        clean = renderer.render(LEVEL, position).astype(np.float64)
        images[light] = (noisy, clean)
    mean = {k: float(v[1].mean()) for k, v in images.items()}
    noise = {k: float((v[0] - v[1]).std()) for k, v in images.items()}
    assert mean[0.25] == pytest.approx(mean[1.0], rel=0.03)  # auto gain x4 makes up for it
    # 1/20 of the light and at most x8 of gain: 0.4 of the linear signal, through the 2.2 gamma.
    assert mean[0.05] == pytest.approx(mean[1.0] * 0.4 ** (1 / 2.2), rel=0.05)
    assert noise[0.25] > 2.0 * noise[1.0]
    assert noise[0.05] > noise[0.25]


def test_h264_at_a_bitrate_spends_about_it_and_more_bits_give_a_closer_picture():
    renderer = _renderer()
    rng = np.random.default_rng(0)
    frames = [
        renderer.render(ground_from_body(0.02, 0.01, 0.3 + 0.01 * i), np.array([0.01 * i, 0.0, 1.0 - 0.005 * i]), rng)
        for i in range(45)
    ]
    results = {}
    for kbps in (300, 1500):
        encoder = H264Encoder(CAMERA.width_px, CAMERA.height_px, fps=30, gop=15, bitrate_kbps=kbps)
        decoder = H264Decoder()
        size, decoded = 0, []
        for frame in frames:
            for payload, _ in encoder.encode(frame):
                size += len(payload)
                decoded.extend(decoder.decode(payload))
        spent_kbps = size * 8 / (len(frames) / 30) / 1000
        error = float(np.mean([np.abs(d.astype(np.float64) - f).mean() for d, f in zip(decoded, frames, strict=True)]))
        results[kbps] = (spent_kbps, error)
    assert results[300][0] == pytest.approx(300, rel=0.35)
    assert results[1500][0] == pytest.approx(1500, rel=0.35)
    assert results[1500][1] < results[300][1]
    with pytest.raises(ValueError):
        H264Encoder(64, 64, bitrate_kbps=-1)
