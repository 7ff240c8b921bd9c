"""The bottom camera: a textured floor with the landing marker, seen through the drone's pose.

Geometry comes from the shared `CameraModel` (intrinsics, distortion, mounting), so the renderer
and the pose estimator cannot disagree about the camera. How a frame is made, fast:

- Once: every rendered pixel's distorted position is undistorted to a normalised camera ray
  (x/z, y/z). The distortion is fixed, so this grid is too.
- Per frame: the floor (plane z_G = 0) seen from a camera pose is a homography of those rays,
  so one `perspectiveTransform` gives every pixel's texture coordinate and one `remap` samples a
  periodic floor texture; a second, over the marker's bounding box only, samples the marker
  sheet (premultiplied gray + alpha). Both textures are mip-mapped and the level follows the
  pixel footprint, so a high or far view does not alias.
- Then the camera (docs/vision.md, "A camera like the drone's"): motion blur along the streak
  the marker draws during `exposure_s` from the drone's own velocity and angular rates; optics
  blur plus defocus (a fixed-focus lens: sigma grows with |1/distance - 1/focus distance|);
  vignetting; in low light (`light_level` < 1) the sensor's shot noise at the dimmer signal, made
  up by auto gain up to `auto_gain_max` (read noise amplified too), through the `gamma` curve;
  sensor noise, 8 bits, and for `detail: sensor` the x2 upscale of the 320-pixel-wide sensor into
  the 640x360 stream. H.264 at `video_bitrate_kbps` is the video path's (the server's encoder).

Texture convention: texel (col, row) of level l covers G points x in [x0 + col s, x0 + (col+1) s),
y in (y0 - (row+1) s, y0 - row s] with s = texel size of that level; its centre, the coordinate
`remap` samples at an integer, is half a texel in. Mip levels halve by area averaging, which keeps
texel edges aligned across levels.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from autoland.sim.params import RenderParams
from autoland.vision.camera import CameraModel
from autoland.vision.params import MarkerParams

_MIN_CAMERA_HEIGHT_M = 0.01  # a landed camera still sits above the floor
_MIN_RAY_DESCENT = 0.05  # rays flatter than ~3 deg below the horizon take the careful path
_MAX_REMAP_COORD = 30000.0  # remap stores coordinates as 16-bit fixed point
_MARKER_TEXELS_PER_CELL = 16
_MARKER_LEVELS = 6
_MARKER_TRANSPARENT_TEXELS = 48
_NOISE_BUFFER_FRAMES = 4
_MIN_STREAK_PX = 0.5  # a shorter motion streak is left out (well below the optics' blur)
_MAX_STREAK_PX = 48.0  # longer ones are cut to this (a quarter of the sensor's height)


def line_kernel(du_px: float, dv_px: float) -> np.ndarray:
    """A normalised filter2D kernel: a box of the streak (du, dv) centred on the kernel, anti-aliased.

    Points along the segment are splatted bilinearly, so a streak of L pixels widens a sharp
    edge to L pixels (a ramp) whatever its direction or fraction of a pixel.
    """
    length = math.hypot(du_px, dv_px)
    half = int(math.ceil(max(abs(du_px), abs(dv_px)) / 2.0)) + 1
    shape = (2 * half + 1, 2 * half + 1)
    t = np.linspace(-0.5, 0.5, max(2, int(math.ceil(length * 8.0)) + 1))
    x, y = half + t * du_px, half + t * dv_px
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    side = shape[1]
    index = np.concatenate([y0 * side + x0, y0 * side + x0 + 1, (y0 + 1) * side + x0, (y0 + 1) * side + x0 + 1])
    weight = np.concatenate([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    kernel = np.bincount(index, weight, minlength=shape[0] * shape[1]).reshape(shape)
    return (kernel / kernel.sum()).astype(np.float32)


def _texel_transform(texel_m: float, x0_m: float, y0_m: float) -> np.ndarray:
    """G floor point (x, y, 1) -> texture (col, row, 1) of a texture whose top-left corner is (x0, y0)."""
    return np.array(
        [
            [1.0 / texel_m, 0.0, -x0_m / texel_m - 0.5],
            [0.0, -1.0 / texel_m, y0_m / texel_m - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


def _pyramid(image: np.ndarray, levels: int) -> list[np.ndarray]:
    out = [image]
    for _ in range(levels - 1):
        h, w = out[-1].shape[:2]
        if h < 2 or w < 2:
            break
        out.append(cv2.resize(out[-1], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    return out


@functools.lru_cache(maxsize=4)
def _floor_pyramid(tile_px: int, texel_m: float, mean: float, contrast: float, seed: int) -> tuple[np.ndarray, ...]:
    """Mip levels of two tile periods in each direction, so views centred in it stay inside."""
    tile = floor_texture(tile_px, texel_m, mean, contrast, seed)
    half = tile_px // 2
    padded = cv2.copyMakeBorder(tile, half, half, half, half, cv2.BORDER_WRAP)
    levels = _pyramid(padded, 8)
    for level in levels:
        level.setflags(write=False)
    return tuple(levels)


@functools.lru_cache(maxsize=4)
def floor_texture(tile_px: int, texel_m: float, mean: float, contrast: float, seed: int) -> np.ndarray:
    """A periodic, low-contrast, blotchy floor (float32, tile_px square), the same for a seed.

    Filtered noise in the Fourier domain, so the tile wraps seamlessly. The spectrum falls off
    smoothly and is cut above ~1/(4 texels): blobs and speckle without straight edges or
    corners, which is what keeps it from ever forming a marker-like quadrilateral.
    """
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((tile_px, tile_px))
    f = np.fft.fftfreq(tile_px)  # cycles per texel
    radius = np.hypot(f[:, None], f[None, :])
    f_low = texel_m / 1.0  # features up to ~1 m
    f_cut = 0.25
    amplitude = (radius + f_low) ** -0.8 * np.exp(-((radius / f_cut) ** 2))
    amplitude[0, 0] = 0.0
    field = np.real(np.fft.ifft2(np.fft.fft2(noise) * amplitude))
    field *= contrast / max(float(field.std()), 1e-12)
    texture = np.clip(mean + field, 0.0, 255.0).astype(np.float32)
    texture.setflags(write=False)
    return texture


@functools.lru_cache(maxsize=8)
def marker_image(dictionary: str, marker_id: int, side_px: int) -> np.ndarray:
    """The marker's black square with its code, uint8, 255 white / 0 black (no quiet zone)."""
    aruco_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    image = cv2.aruco.generateImageMarker(aruco_dict, marker_id, side_px, borderBits=1)
    image.setflags(write=False)
    return image


def marker_corners_g(marker: MarkerParams) -> np.ndarray:
    """The marker's corners in G (4, 3), in OpenCV's ArUco order: top-left, top-right, bottom-right, bottom-left."""
    h = marker.size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


class FloorRenderer:
    """Bottom-camera frames of the floor and the landing marker (whose centre is G's origin)."""

    def __init__(self, camera: CameraModel, marker: MarkerParams, params: RenderParams):
        self.camera = camera
        self.marker = marker
        self.params = params
        scale = 0.5 if params.detail == "sensor" else 1.0
        self.render_size_px = (max(1, round(camera.width_px * scale)), max(1, round(camera.height_px * scale)))
        rw, rh = self.render_size_px
        sx, sy = camera.width_px / rw, camera.height_px / rh
        self._scale = (sx, sy)
        # Rendered pixel centres in stream pixels (as cv2.resize maps them when upscaling).
        us = (np.arange(rw) + 0.5) * sx - 0.5
        vs = (np.arange(rh) + 0.5) * sy - 0.5
        grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 1, 2)
        # The default 5 iterations leave visible error in the corners: iterate to convergence.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
        rays = cv2.undistortPoints(grid, camera.camera_matrix, camera.distortion, criteria=criteria)
        self._rays = rays.reshape(rh, rw, 2).astype(np.float32)
        border = np.concatenate(
            [self._rays[0, :], self._rays[-1, :], self._rays[:, 0], self._rays[:, -1]]
        ).astype(np.float64)
        self._border_rays = np.column_stack([border, np.ones(len(border))])  # (n, 3)
        self._center_ray = np.array([0.0, 0.0, 1.0])
        fx = camera.camera_matrix[0, 0] / sx
        self._rendered_fx_px = fx

        # Floor: periodic tile and its mip levels.
        self._floor_levels = _floor_pyramid(
            params.floor_tile_px, params.floor_texel_m, params.floor_mean, params.floor_contrast, params.floor_seed
        )
        self._floor_period_m = params.floor_tile_px * params.floor_texel_m
        self._floor_pad_m = params.floor_tile_px // 2 * params.floor_texel_m

        # Marker sheet: black square with its code on white paper, premultiplied (gray * alpha, alpha),
        # padded with transparent texels to a multiple of 2^levels so every level halves exactly.
        aruco_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
        cells = aruco_dict.markerSize + 2
        side_px = cells * _MARKER_TEXELS_PER_CELL
        texel = marker.size_m / side_px
        border_px = round(params.marker_border_m / texel)
        sheet_px = side_px + 2 * border_px
        block = 2 ** (_MARKER_LEVELS - 1)
        # Transparent margin wide enough that the drawn bounding box stays inside the texture.
        total_px = -(-(sheet_px + 2 * _MARKER_TRANSPARENT_TEXELS) // block) * block
        pad = (total_px - sheet_px) // 2
        gray = np.zeros((total_px, total_px), np.float32)
        alpha = np.zeros((total_px, total_px), np.float32)
        code = marker_image(marker.dictionary, marker.id, side_px).astype(np.float32) / 255.0
        levels = params.marker_black + code * (params.marker_white - params.marker_black)
        s0 = pad + border_px
        gray[pad : pad + sheet_px, pad : pad + sheet_px] = params.marker_white
        gray[s0 : s0 + side_px, s0 : s0 + side_px] = levels
        alpha[pad : pad + sheet_px, pad : pad + sheet_px] = 1.0
        # The marker square is centred in the texture only if the padding split evenly; place the
        # texture's top-left corner so that the square is exactly [-size/2, size/2]^2 in G.
        self._marker_texel_m = texel
        self._marker_x0_m = -marker.size_m / 2.0 - s0 * texel
        self._marker_y0_m = marker.size_m / 2.0 + s0 * texel
        # Two single-channel textures: remap is twice as fast on them as on one two-channel.
        self._marker_levels = list(
            zip(_pyramid(gray * alpha, _MARKER_LEVELS), _pyramid(alpha, _MARKER_LEVELS), strict=True)
        )
        half_sheet = marker.size_m / 2.0 + border_px * texel
        self.sheet_half_size_m = half_sheet
        margin = half_sheet + 2 * texel
        self._sheet_corners_g = np.array(
            [[-margin, margin, 0.0], [margin, margin, 0.0], [margin, -margin, 0.0], [-margin, -margin, 0.0]]
        )

        # Vignetting gain and a buffer of sensor noise (a random window of it per frame).
        r2 = (self._rays[..., 0] ** 2 + self._rays[..., 1] ** 2).astype(np.float32)
        self._gain = (1.0 - params.vignetting * r2 / max(float(r2.max()), 1e-12)).astype(np.float32)
        n = rw * rh
        noise_rng = np.random.default_rng(params.floor_seed + 1)
        self._unit_noise = noise_rng.standard_normal(n * _NOISE_BUFFER_FRAMES, dtype=np.float32)
        self._noise = self._unit_noise * np.float32(params.noise_std)

    # -- geometry ---------------------------------------------------------------------------------

    def camera_pose(self, ground_from_body: np.ndarray, body_position_g_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_GC, camera centre in G) for a body pose, from the camera's mounting."""
        r_gb = np.asarray(ground_from_body, dtype=np.float64)
        r_gc = r_gb @ self.camera.body_from_camera
        centre = np.asarray(body_position_g_m, dtype=np.float64) + r_gb @ self.camera.camera_offset_body_m
        return r_gc, centre

    def project_g(
        self, points_g: np.ndarray, ground_from_body: np.ndarray, body_position_g_m: np.ndarray
    ) -> np.ndarray:
        """Stream pixels (N, 2) of points in G: the reference the renderer is tested against."""
        r_gc, centre = self.camera_pose(ground_from_body, body_position_g_m)
        points_c = (np.asarray(points_g, dtype=np.float64) - centre) @ r_gc  # R_CG (p - c), row-wise
        return self.camera.project(points_c)

    @staticmethod
    def _floor_homography(r_gc: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """Normalised camera ray (x/z, y/z, 1) -> floor point (x_G, y_G, 1), up to scale."""
        cx, cy, cz = centre
        r0, r1, r2 = r_gc
        return np.array([cx * r2 - cz * r0, cy * r2 - cz * r1, r2])

    # -- rendering --------------------------------------------------------------------------------

    def render(
        self,
        ground_from_body: np.ndarray,
        body_position_g_m: np.ndarray,
        rng: np.random.Generator | None = None,
        velocity_g_m_s: np.ndarray | None = None,
        angular_rate_body_rad_s: np.ndarray | None = None,
    ) -> np.ndarray:
        """The stream frame (height_px, width_px) uint8 for a body pose at the exposure's middle.

        `rng=None`: no sensor noise. `velocity_g_m_s` (body origin, in G) and
        `angular_rate_body_rad_s` (in B) during the exposure give the motion blur; None: still.
        """
        frame = self._render(
            ground_from_body, body_position_g_m, rng, velocity_g_m_s, angular_rate_body_rad_s, floor_alone=True
        )
        assert frame is not None  # floor_alone: always a frame
        return frame

    def render_with_marker(
        self,
        ground_from_body: np.ndarray,
        body_position_g_m: np.ndarray,
        rng: np.random.Generator | None = None,
        velocity_g_m_s: np.ndarray | None = None,
        angular_rate_body_rad_s: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """`render`'s frame, or None when not one texel of the marker sheet reaches it (the frame would
        show the floor alone, never marker-like: tests/test_sim_render.py), without making its pixels.

        The random draws are the same either way, so every later frame is too.
        """
        return self._render(
            ground_from_body, body_position_g_m, rng, velocity_g_m_s, angular_rate_body_rad_s, floor_alone=False
        )

    def _render(
        self,
        ground_from_body: np.ndarray,
        body_position_g_m: np.ndarray,
        rng: np.random.Generator | None,
        velocity_g_m_s: np.ndarray | None,
        angular_rate_body_rad_s: np.ndarray | None,
        *,
        floor_alone: bool,
    ) -> np.ndarray | None:
        """The frame; None instead of one of the floor alone unless `floor_alone`."""
        r_gc, centre = self.camera_pose(ground_from_body, body_position_g_m)
        centre = centre.copy()
        centre[2] = max(centre[2], _MIN_CAMERA_HEIGHT_M)
        rw, rh = self.render_size_px
        n = rw * rh
        p = self.params
        # The frame's random draws, first and always in this order: low light's shot noise, sensor noise.
        shot_start = noise_start = None
        if rng is not None and p.light_level < 1.0:
            shot_start = int(rng.integers(0, self._unit_noise.size - n + 1))
        if rng is not None and p.noise_std > 0:
            noise_start = int(rng.integers(0, self._noise.size - n + 1))
        sheet = self._marker_layer(r_gc, centre)
        if sheet is None and not floor_alone:
            return None
        image = self._render_floor(r_gc, centre)
        if sheet is not None:
            (x0, y0, x1, y1), premultiplied, alpha = sheet
            region = image[y0:y1, x0:x1]
            region *= 1.0 - alpha
            region += premultiplied
        streak = self.motion_streak_px(ground_from_body, body_position_g_m, velocity_g_m_s, angular_rate_body_rad_s)
        if math.hypot(*streak) >= _MIN_STREAK_PX:
            image = cv2.filter2D(image, -1, line_kernel(*streak), borderType=cv2.BORDER_REFLECT)
        sigma = math.hypot(p.blur_sigma_px, self.defocus_sigma_px(r_gc, centre))
        if sigma > 0:
            # +-3 sigma (OpenCV's own choice for float images is +-4): the same to 0.3 %, a quarter fewer taps.
            taps = 2 * max(1, math.ceil(3.0 * sigma)) + 1
            image = cv2.GaussianBlur(image, (taps, taps), sigma)
        image *= self._gain
        gain = 1.0
        if p.light_level < 1.0:
            image, gain = self._low_light(image, shot_start)
        if noise_start is not None:
            noise = self._noise[noise_start : noise_start + n].reshape(rh, rw)
            image += noise if gain == 1.0 else noise * np.float32(gain)
        np.clip(image, 0.0, 255.0, out=image)
        frame: np.ndarray = image.astype(np.uint8)
        if (rw, rh) != (self.camera.width_px, self.camera.height_px):
            frame = cv2.resize(frame, (self.camera.width_px, self.camera.height_px), interpolation=cv2.INTER_LINEAR)
        return frame

    # -- the camera ---------------------------------------------------------------------------------

    def defocus_sigma_px(self, r_gc: np.ndarray, centre: np.ndarray) -> float:
        """Defocus blur (rendered pixels) at the floor distance along the optical axis."""
        p = self.params
        if p.defocus_sigma_px_per_diopter <= 0:
            return 0.0
        distance = centre[2] / max(-float(r_gc[2, 2]), 1e-6)
        return p.defocus_sigma_px_per_diopter * abs(1.0 / distance - 1.0 / p.defocus_focus_distance_m)

    def motion_streak_px(
        self,
        ground_from_body: np.ndarray,
        body_position_g_m: np.ndarray,
        velocity_g_m_s: np.ndarray | None,
        angular_rate_body_rad_s: np.ndarray | None,
    ) -> tuple[float, float]:
        """(du, dv) in rendered pixels: how far the marker's centre moves in the image during the exposure.

        The pose is moved by -/+ half the exposure (R_GB exp([w]x t), p + v t) and the marker centre
        (or, when it is not in front of the camera, the floor point on the optical axis) projected
        at both ends. One straight streak for the whole frame: exact for the marker under pure
        translation, a first-order approximation under rotation.
        """
        exposure = self.params.exposure_s
        if exposure <= 0 or (velocity_g_m_s is None and angular_rate_body_rad_s is None):
            return (0.0, 0.0)
        r_gb = np.asarray(ground_from_body, dtype=np.float64)
        position = np.asarray(body_position_g_m, dtype=np.float64)
        velocity = np.zeros(3) if velocity_g_m_s is None else np.asarray(velocity_g_m_s, dtype=np.float64)
        rates = np.zeros(3)
        if angular_rate_body_rad_s is not None:
            rates = np.asarray(angular_rate_body_rad_s, dtype=np.float64)
        r_gc, centre = self.camera_pose(r_gb, position)
        target = np.zeros(3)
        if float(((target - centre) @ r_gc)[2]) <= 0.05:
            axis = r_gc[:, 2]
            if axis[2] >= -1e-3:
                return (0.0, 0.0)
            target = centre + axis * (centre[2] / -axis[2])
        ends = []
        for t in (-0.5 * exposure, 0.5 * exposure):
            turn, _ = cv2.Rodrigues(rates * t)
            ends.append(self.project_g(target[None, :], r_gb @ turn, position + velocity * t)[0])
        sx, sy = self._scale
        du, dv = float((ends[1][0] - ends[0][0]) / sx), float((ends[1][1] - ends[0][1]) / sy)
        length = math.hypot(du, dv)
        if not math.isfinite(length):
            return (0.0, 0.0)
        if length > _MAX_STREAK_PX:  # a tumbling or crashing drone: a long smear, not a huge kernel
            du, dv = du * _MAX_STREAK_PX / length, dv * _MAX_STREAK_PX / length
        return (du, dv)

    def _low_light(self, image: np.ndarray, shot_start: int | None) -> tuple[np.ndarray, float]:
        """Fewer photons: shot noise (from `shot_start` in the unit noise; None: none) at the dimmer signal,
        auto gain (capped), gamma; (image, gain)."""
        p = self.params
        gain = min(1.0 / p.light_level, p.auto_gain_max)
        linear = np.power(np.clip(image, 0.0, 255.0) * np.float32(1.0 / 255.0), np.float32(p.gamma))
        electrons = linear * np.float32(p.full_well_electrons * p.light_level)
        if shot_start is not None:
            rh, rw = image.shape
            window = self._unit_noise[shot_start : shot_start + rw * rh].reshape(rh, rw)
            electrons += np.sqrt(electrons) * window
        linear = np.clip(electrons * np.float32(gain / p.full_well_electrons), 0.0, 1.0)
        return np.power(linear, np.float32(1.0 / p.gamma)) * np.float32(255.0), gain

    def _level(self, distance_m: float, texel_m: float, count: int) -> int:
        footprint = distance_m / self._rendered_fx_px
        if footprint <= texel_m:
            return 0
        return int(min(count - 1, max(0, round(math.log2(footprint / texel_m)))))

    def _render_floor(self, r_gc: np.ndarray, centre: np.ndarray) -> np.ndarray:
        rw, rh = self.render_size_px
        h_floor = self._floor_homography(r_gc, centre)
        d_z = self._border_rays @ r_gc[2]  # z_G component of the border rays
        centre_dz = float(r_gc[2, 2])
        distance = centre[2] / max(-centre_dz, 1e-6)
        level = self._level(distance, self.params.floor_texel_m, len(self._floor_levels))
        texture = self._floor_levels[level]
        texel = self.params.floor_texel_m * 2**level
        # Keep texture coordinates small (16-bit remap) and the view inside the texture (remap's
        # fast path): the camera lies in its central period, at least half a period from an edge.
        period = self._floor_period_m
        x0 = math.floor(centre[0] / period) * period - self._floor_pad_m
        y0 = (math.floor(centre[1] / period) + 1) * period + self._floor_pad_m
        h = _texel_transform(texel, x0, y0) @ h_floor
        farthest = centre[2] / max(-float(d_z.max()), 1e-9)
        if d_z.max() < -_MIN_RAY_DESCENT and farthest / texel < _MAX_REMAP_COORD / 2:
            maps = cv2.perspectiveTransform(self._rays, h)
            return cv2.remap(texture, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        # Steep tilt: some rays miss the floor or hit it very far away. Those see a uniform haze.
        rays = np.concatenate([self._rays.reshape(-1, 2), np.ones((rw * rh, 1), np.float32)], axis=1)
        hom = rays @ h.T.astype(np.float32)
        dz = rays @ r_gc[2].astype(np.float32)
        ok = dz < -1e-3
        w = np.where(ok, hom[:, 2], 1.0)
        maps = (hom[:, :2] / w[:, None]).astype(np.float32)
        ok &= np.all(np.abs(maps) < _MAX_REMAP_COORD, axis=1)
        maps[~ok] = 0.0
        out = cv2.remap(texture, maps.reshape(rh, rw, 2), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        out.reshape(-1)[~ok] = self.params.floor_mean
        return out

    def _marker_layer(
        self, r_gc: np.ndarray, centre: np.ndarray
    ) -> tuple[tuple[int, int, int, int], np.ndarray, np.ndarray] | None:
        """The marker sheet over its bounding box (x0, y0, x1, y1): (box, premultiplied gray, alpha) to
        composite onto the floor; None when not one of its texels reaches the frame."""
        corners_c = (self._sheet_corners_g - centre) @ r_gc
        if np.any(corners_c[:, 2] <= 1e-3):
            box = (0, 0, self.render_size_px[0], self.render_size_px[1])  # sheet partly behind: all
        else:
            sx, sy = self._scale
            px = self.camera.project(corners_c)
            u = (px[:, 0] + 0.5) / sx - 0.5
            v = (px[:, 1] + 0.5) / sy - 0.5
            rw, rh = self.render_size_px
            margin = 2 + 0.01 * max(u.max() - u.min(), v.max() - v.min())  # edges bulge (distortion)
            box = (
                max(0, int(math.floor(u.min() - margin))),
                max(0, int(math.floor(v.min() - margin))),
                min(rw, int(math.ceil(u.max() + margin)) + 1),
                min(rh, int(math.ceil(v.max() + margin)) + 1),
            )
        x0, y0, x1, y1 = box
        if x1 <= x0 or y1 <= y0:
            return None
        distance = float(np.linalg.norm(centre))
        level = self._level(distance, self._marker_texel_m, len(self._marker_levels))
        texel = self._marker_texel_m * 2**level
        h = _texel_transform(texel, self._marker_x0_m, self._marker_y0_m) @ self._floor_homography(r_gc, centre)
        rays = np.ascontiguousarray(self._rays[y0:y1, x0:x1])
        maps = cv2.perspectiveTransform(rays, h)
        if not np.all(np.abs(maps) < _MAX_REMAP_COORD):
            maps = np.clip(np.nan_to_num(maps, nan=-10.0), -_MAX_REMAP_COORD, _MAX_REMAP_COORD)
        premultiplied, alpha = (
            cv2.remap(texture, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for texture in self._marker_levels[level]
        )
        # Weights and texels are >= 0 and premultiplied gray is 0 wherever alpha is: alpha 0 throughout
        # composites nothing.
        if not alpha.any():
            return None
        return box, premultiplied, alpha
