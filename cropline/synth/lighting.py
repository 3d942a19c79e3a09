"""Light, atmosphere and sensor effects for the forward view: sun, cast shadows, clouds, haze, blur, noise.

Why here and not baked into the texture: shadows of the tractor and of clouds move over the ground as the tractor
drives, the camera's vignetting and noise belong to the sensor, and a detector benchmark wants to vary each of them
on its own. Everything that is constant for a camera mount is computed once (:class:`ViewEffects`); per frame
only the cloud layer is sampled and the noise drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.synth.texture import periodic_noise

# The tractor body that casts the "tractor shadow": a box in the tractor frame (mm), camera on its cab roof.
TRACTOR_BOX_X_MM = (-1100.0, 1100.0)
TRACTOR_BOX_Y_MM = (-2600.0, 500.0)
TRACTOR_BOX_Z_MM = (0.0, 2800.0)
# Cloud layer: texels per side of the periodic cloud tile, and tile size in cloud feature sizes.
_CLOUD_TILE_PX = 128
_CLOUD_TILE_FEATURES = 4


@dataclass(frozen=True)
class LightingSpec:
    """Scene lighting and atmosphere. Colours ``(R, G, B)`` 0–255; angles in degrees; lengths in mm.

    Attributes:
        brightness: global exposure gain (1 = nominal).
        colour_temperature: white balance shift, -1 (cool, blue) … +1 (warm, yellow).
        sun_azimuth_deg: direction of the sun in the field frame, clockwise from ``+y_field`` (the row
            direction); 180 puts the sun behind a tractor driving along ``+y``.
        sun_elevation_deg: sun height above the horizon; low sun, long shadows.
        plant_shadow: darkening of the soil in the plants' cast shadows, 0 (none) … 1 (black).
        shadow_blur_px: softness of the plants' shadows (Gaussian sigma, px).
        cloud_shadow: darkening under cloud shadows, 0 (clear sky) … 1.
        cloud_size_mm: typical size of a cloud shadow on the ground.
        tractor_shadow: darkening in the tractor's own shadow (where the sun puts it in view), 0 … 1.
        vignetting: brightness loss in the image corners, 0 … 1.
        sky_rgb, haze_rgb: zenith-ward sky colour and the colour of distant haze at the horizon.
        visibility_mm: haze distance scale: ground at this range is ``1 - 1/e`` haze.
    """

    brightness: float = 1.15
    colour_temperature: float = 0.0
    sun_azimuth_deg: float = 200.0
    sun_elevation_deg: float = 50.0
    plant_shadow: float = 0.45
    shadow_blur_px: float = 1.2
    cloud_shadow: float = 0.0
    cloud_size_mm: float = 12000.0
    tractor_shadow: float = 0.0
    vignetting: float = 0.12
    sky_rgb: tuple[int, int, int] = (170, 198, 228)
    haze_rgb: tuple[int, int, int] = (205, 212, 214)
    visibility_mm: float = 400_000.0

    def __post_init__(self) -> None:
        if not 0.0 < self.sun_elevation_deg <= 90.0:
            raise ValueError(f"sun_elevation_deg must be in (0, 90], got {self.sun_elevation_deg}")
        for name in ("plant_shadow", "cloud_shadow", "tractor_shadow", "vignetting"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.brightness <= 0:
            raise ValueError(f"brightness must be positive, got {self.brightness}")

    def sun_direction_field(self) -> np.ndarray:
        """Unit vector toward the sun in the field frame ``(x, y, z)``, shape ``(3,)``."""
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])

    def colour_gains_bgr(self) -> np.ndarray:
        """Per-channel gains ``(3,)`` (B, G, R) of the white balance shift times the brightness."""
        t = float(np.clip(self.colour_temperature, -1.0, 1.0))
        return self.brightness * np.array([1.0 - 0.12 * t, 1.0 + 0.01 * t, 1.0 + 0.10 * t], dtype=np.float32)


def shadow_offset_field(points_field_mm: np.ndarray, sun_direction: np.ndarray) -> np.ndarray:
    """Where points ``(..., 3)`` above the ground cast their shadow on it: ground points ``(..., 2)``, mm."""
    p = np.asarray(points_field_mm, dtype=np.float64)
    return p[..., :2] - p[..., 2:3] * (sun_direction[:2] / sun_direction[2])


def vignette_gain(width_px: int, height_px: int, strength: float) -> np.ndarray:
    """Multiplicative ``cos^4``-like falloff, shape ``(H, W)`` float32, 1 at the centre, ``1 - strength`` at corners."""
    u = (np.arange(width_px) + 0.5) / width_px * 2 - 1
    v = (np.arange(height_px) + 0.5) / height_px * 2 - 1
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2
    return (1.0 - strength * r2 ** 1.5).astype(np.float32)


def tractor_shadow_mask(model: CameraModel, sun_direction_tractor: np.ndarray, blur_px: float = 6.0) -> np.ndarray:
    """Soft mask ``(H, W)`` float32 in ``[0, 1]`` of the tractor body's shadow on the ground, for a fixed mount."""
    w, h = model.intrinsics.size
    mask = np.zeros((h, w), np.uint8)
    corners = np.array([[x, y, z] for x in TRACTOR_BOX_X_MM for y in TRACTOR_BOX_Y_MM for z in TRACTOR_BOX_Z_MM])
    ground = shadow_offset_field(corners, sun_direction_tractor)
    hull = cv2.convexHull(ground.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    # Densify the hull's edges so that lens distortion bends them as it should.
    dense = np.concatenate([np.linspace(a, b, 24, endpoint=False) for a, b in zip(hull, np.roll(hull, -1, 0),
                                                                                  strict=True)])
    uv = model.ground_to_pixel(dense)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if len(uv) >= 3:
        cv2.fillPoly(mask, [np.round((uv - 0.5) * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
    return cv2.GaussianBlur(mask.astype(np.float32) / 255.0, (0, 0), blur_px)


@dataclass(frozen=True)
class CloudLayer:
    """A periodic cloud-shadow density over the field: ``density`` ``(n, n)`` float32 in ``[0, 1]``, ``texel_mm``."""

    density: np.ndarray
    texel_mm: float

    @classmethod
    def generate(cls, cloud_size_mm: float, rng: np.random.Generator) -> CloudLayer:
        cell = _CLOUD_TILE_PX // _CLOUD_TILE_FEATURES
        noise = 0.7 * periodic_noise((_CLOUD_TILE_PX, _CLOUD_TILE_PX), cell, rng) \
            + 0.3 * periodic_noise((_CLOUD_TILE_PX, _CLOUD_TILE_PX), cell // 4, rng)
        t = np.clip((noise - 0.45) / 0.2, 0.0, 1.0)
        return cls((t * t * (3 - 2 * t)).astype(np.float32), cloud_size_mm / cell)

    def sample(self, x_field_mm: np.ndarray, y_field_mm: np.ndarray) -> np.ndarray:
        """Density at field points (any equal shapes) → float32 of the same shape."""
        n = self.density.shape[0]
        period = n * self.texel_mm
        mx = (np.mod(x_field_mm, period) / self.texel_mm - 0.5).astype(np.float32)
        my = (np.mod(y_field_mm, period) / self.texel_mm - 0.5).astype(np.float32)
        return cv2.remap(self.density, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


@dataclass(frozen=True)
class MotionBlur:
    """Blur along the ground's image motion during the exposure, for a fixed mount and travel.

    ``maps``: one ``(map_x, map_y)`` pair of float32 ``(H, W)`` per sub-exposure sample (OpenCV pixel-index
    coordinates); the blurred frame is their mean.
    """

    maps: tuple[tuple[np.ndarray, np.ndarray], ...]

    @classmethod
    def for_travel(cls, model: CameraModel, ground_xy_tractor_mm: np.ndarray, travel_mm: float,
                   max_samples: int = 16) -> MotionBlur:
        """``ground_xy_tractor_mm``: ``(H, W, 2)`` ground point of each pixel (NaN above the horizon)."""
        h, w = ground_xy_tractor_mm.shape[:2]
        g = ground_xy_tractor_mm.reshape(-1, 2)
        uv = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5), axis=-1).reshape(-1, 2)
        moved = model.ground_to_pixel(g + np.array([0.0, travel_mm]))
        flow = np.nan_to_num(moved - uv, nan=0.0)
        flow[np.linalg.norm(flow, axis=1) > max(w, h)] = 0.0
        n = int(np.clip(math.ceil(float(np.abs(flow).max(initial=0.0))) + 1, 2, max_samples))
        base_x = (uv[:, 0] - 0.5).reshape(h, w).astype(np.float32)
        base_y = (uv[:, 1] - 0.5).reshape(h, w).astype(np.float32)
        fx, fy = flow[:, 0].reshape(h, w).astype(np.float32), flow[:, 1].reshape(h, w).astype(np.float32)
        ts = np.linspace(-0.5, 0.5, n)
        return cls(tuple(((base_x + np.float32(t) * fx), (base_y + np.float32(t) * fy)) for t in ts))

    def apply(self, image: np.ndarray) -> np.ndarray:
        acc = np.zeros(image.shape, np.float32)
        for mx, my in self.maps:
            acc += cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return acc / len(self.maps)


@dataclass(frozen=True)
class NoiseBank:
    """Pre-drawn unit Gaussian noise, cut at a random offset per frame (drawing 1 M normals costs ~10 ms a frame).

    ``fields``: ``(n, H + margin, W + margin, 3)`` float32. A frame's noise is a window of one field at offsets
    drawn from the frame's own generator: independent-looking from frame to frame, and deterministic.
    """

    fields: np.ndarray

    @classmethod
    def generate(cls, width_px: int, height_px: int, rng: np.random.Generator, n: int = 2,
                 margin_px: int = 97) -> NoiseBank:
        return cls(rng.standard_normal((n, height_px + margin_px, width_px + margin_px, 3), dtype=np.float32))

    def draw(self, height_px: int, width_px: int, rng: np.random.Generator) -> np.ndarray:
        n, hh, ww, _ = self.fields.shape
        k = int(rng.integers(n))
        dy, dx = int(rng.integers(hh - height_px + 1)), int(rng.integers(ww - width_px + 1))
        window = self.fields[k, dy:dy + height_px, dx:dx + width_px]
        return window[:, ::-1] if rng.random() < 0.5 else window


def add_sensor_noise(image_f32: np.ndarray, noise_dn: float, unit_noise: np.ndarray) -> np.ndarray:
    """Read + shot noise on an 8-bit-scaled float image: sigma ``noise_dn`` at mid grey, lower in the shadows.

    ``unit_noise``: unit-variance Gaussian noise of the image's shape (e.g. from :class:`NoiseBank`).
    """
    if noise_dn <= 0:
        return image_f32
    sigma = np.sqrt(np.float32(0.3) + np.float32(0.7 / 128.0) * np.maximum(image_f32, 0.0))
    sigma *= np.float32(noise_dn)
    return image_f32 + sigma * unit_noise
