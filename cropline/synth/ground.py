"""The ground as one mounted camera sees it: the field texture sampled per pixel, haze, sky, distant rows.

Why precomputed: for a fixed mount every pixel's viewing ray, and so its ground point in the TRACTOR frame, its
distance and its ground footprint, never change. Only the move into the field frame (two multiply-adds per pixel
for the pose) and the texture lookups are done per frame. The footprint picks the mip level (trilinear blend of two
levels) so that distant straw does not alias.

Pixel ``(i, j)`` is sampled at its centre ``(u, v) = (j + 0.5, i + 0.5)`` (see :mod:`cropline.geometry.frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.synth.lighting import LightingSpec
from cropline.synth.texture import GroundTexture

# Ground pixels farther than this are pure haze (no texture sampling), mm.
MAX_GROUND_RANGE_MM = 2_000_000.0
# The sky's colour goes from the haze colour at the horizon to the sky colour this many degrees above it.
_SKY_GRADIENT_DEG = 20.0
# Terms of the Fourier series of the periodic far-row profile (the profile is smooth; 8 is plenty).
_FAR_FOURIER_TERMS = 8
# Terms whose largest coefficient is below this are dropped (invisible at 8 bits).
_FAR_FOURIER_MIN = 2e-3


@dataclass(frozen=True)
class FarRows:
    """How distant rows look where single plants are no longer drawn.

    Attributes:
        start_mm, end_mm: the tint fades in between these ground distances from the camera (the plant range).
        row_spacing_mm: period of the rows across the field.
        canopy_sigma_mm: Gaussian half-width of a row's green band across the row.
        x_limits_mm: ``(x_min, x_max)`` of the planted strip in ``x_field``.
        colour_bgr: the bands' colour.
    """

    start_mm: float
    end_mm: float
    row_spacing_mm: float
    canopy_sigma_mm: float
    x_limits_mm: tuple[float, float]
    colour_bgr: tuple[float, float, float]


@dataclass(frozen=True)
class _MipBand:
    """Image rows ``[r0, r1)`` that read mip ``level``, with each pixel's blend weight, shape ``(r1 - r0, W)``."""

    level: int
    r0: int
    r1: int
    weight: np.ndarray


class GroundView:
    """Renders the bare field (soil, straw, far rows, haze, sky) for a tractor pose.

    Attributes (constant for the mount, all shape ``(H, W)`` unless noted):
        ground_xy_tractor_mm: ``(H, W, 2)`` float64, each pixel's ground point; 0 where ``is_ground`` is false.
        is_ground: bool, the ray meets the ground within :data:`MAX_GROUND_RANGE_MM`.
        distance_mm: float64, ground distance of that point from the camera's foot point (inf off the ground).
    """

    def __init__(self, model: CameraModel, texture: GroundTexture, lighting: LightingSpec, far_rows: FarRows) -> None:
        self.texture = texture
        self.far_rows = far_rows
        w, h = model.intrinsics.size
        self.size_px = (w, h)
        uv = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5), axis=-1).reshape(-1, 2)
        ground = model.pixel_to_ground(uv).reshape(h, w, 2)
        foot = model.mount.position_tractor_mm
        dist = np.hypot(ground[..., 0] - foot[0], ground[..., 1] - foot[1])
        is_ground = np.isfinite(dist) & (dist < MAX_GROUND_RANGE_MM)
        # Ground footprint of a pixel from its neighbours' ground points (central differences).
        with np.errstate(invalid="ignore"):
            grad_u, grad_v = np.gradient(ground, axis=1), np.gradient(ground, axis=0)
            du, dv = np.linalg.norm(grad_u, axis=-1), np.linalg.norm(grad_v, axis=-1)
            # How far a one-pixel step moves across the rows (x), whichever image direction it takes: the blur
            # the distant row pattern needs (rows run diagonally through the image's sides).
            across = np.maximum(np.abs(grad_u[..., 0]), np.abs(grad_v[..., 0]))
        ground[~is_ground] = 0.0
        dist[~is_ground] = np.inf
        self.ground_xy_tractor_mm = ground
        self._gx = np.ascontiguousarray(ground[..., 0])
        self._gy = np.ascontiguousarray(ground[..., 1])
        self.is_ground = is_ground
        self.distance_mm = dist
        self._across_mm = np.where(np.isfinite(across), across, np.inf)
        # Geometric mean of the two footprints: sharper than the larger one (which blurs the straw across the view),
        # with little aliasing along the view where the footprint is stretched.
        footprint = np.where(is_ground & np.isfinite(du) & np.isfinite(dv), np.sqrt(du * dv), np.inf)
        lod = texture.level_for_footprint(footprint)
        bands = []
        for level in range(texture.n_levels):
            wgt = np.clip(1.0 - np.abs(lod - level), 0.0, 1.0) * is_ground
            rows = np.flatnonzero(wgt.max(axis=1) > 0)
            if len(rows):
                r0, r1 = int(rows[0]), int(rows[-1]) + 1
                bands.append(_MipBand(level, r0, r1, wgt[r0:r1].astype(np.float32)))
        self._bands = tuple(bands)

        # Haze over distance and the sky above the horizon: out = ground * keep + haze_term.
        ray_mm = np.sqrt(dist ** 2 + foot[2] ** 2)
        a = np.where(is_ground, 1.0 - np.exp(-ray_mm / lighting.visibility_mm), 1.0).astype(np.float32)
        haze = np.float32(lighting.haze_rgb[::-1])
        sky = np.float32(lighting.sky_rgb[::-1])
        colour = np.broadcast_to(haze, (h, w, 3)).copy()
        sky_px = ~is_ground.reshape(-1)
        if np.any(sky_px):
            rays = model.rays_tractor(uv[sky_px])
            t = np.clip(np.degrees(np.arcsin(np.clip(rays[:, 2], 0.0, 1.0))) / _SKY_GRADIENT_DEG, 0.0, 1.0)
            colour.reshape(-1, 3)[sky_px] = haze * (1 - t[:, None]) + sky * t[:, None]
        self._keep = (1.0 - a)[..., None]
        self._haze_term = (a[..., None] * colour).astype(np.float32)

        t = np.clip((dist - far_rows.start_mm) / max(far_rows.end_mm - far_rows.start_mm, 1e-6), 0.0, 1.0)
        fade = np.where(is_ground, t * t * (3 - 2 * t), 0.0).reshape(-1)
        self._far_idx = np.flatnonzero(fade > 0)
        self._far_fade = fade[self._far_idx].astype(np.float32)
        # Fourier coefficients of each far pixel's blurred row profile (constant for the mount), shape (n_terms, N).
        sigma_eff = np.sqrt(far_rows.canopy_sigma_mm ** 2 + (0.5 * self._across_mm.reshape(-1)[self._far_idx]) ** 2)
        n = np.arange(1, _FAR_FOURIER_TERMS + 1)[:, None]
        coef = 2 * np.exp(-2 * (math.pi * n * sigma_eff[None, :] / far_rows.row_spacing_mm) ** 2)
        needed = np.flatnonzero(coef.max(axis=1, initial=0.0) > _FAR_FOURIER_MIN)
        self._far_coef = coef[: needed[-1] + 1 if len(needed) else 1].astype(np.float32)

    def field_coordinates(self, lateral_mm: float, forward_mm: float,
                          heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
        """Each pixel's ground point in the field frame, ``(x_field, y_field)``, two ``(H, W)`` float64 arrays, mm.

        The same map as :func:`cropline.geometry.frames.field_from_tractor_xy`, written per coordinate plane so that
        it runs on the whole image without temporaries.
        """
        psi = math.radians(heading_deg)
        c, s = math.cos(psi), math.sin(psi)
        return lateral_mm + self._gx * c + self._gy * s, forward_mm - self._gx * s + self._gy * c

    def render(self, x_field_mm: np.ndarray, y_field_mm: np.ndarray) -> np.ndarray:
        """The ground image for the pixels' field coordinates: BGR float32 ``(H, W, 3)``, 0–255 scale."""
        w, h = self.size_px
        acc = np.zeros((h, w, 3), np.float32)
        xt, yt = self.texture.wrap(x_field_mm, y_field_mm)
        for band in self._bands:
            sample = self.texture.sample_level(band.level, xt[band.r0:band.r1], yt[band.r0:band.r1])
            acc[band.r0:band.r1] += band.weight[..., None] * sample
        self._tint_far_rows(acc, x_field_mm)
        return acc * self._keep + self._haze_term

    def _tint_far_rows(self, acc: np.ndarray, x_field_mm: np.ndarray) -> None:
        """Blend distant ground toward the rows' green, each pixel's profile pre-filtered by its footprint.

        The across-row profile is a periodic train of Gaussians (sigma ``canopy_sigma_mm``); a pixel ``f`` mm wide
        sees it blurred to sigma ``sqrt(sigma^2 + (f/2)^2)``. Written as its Fourier series, which converges in a few
        terms for every blur: ``cover(d) = a * (1 + 2 sum_n exp(-2 pi^2 n^2 s^2 / P^2) cos(2 pi n d / P))``.
        """
        if len(self._far_idx) == 0:
            return
        far = self.far_rows
        x = x_field_mm.reshape(-1)[self._far_idx]
        period = far.row_spacing_mm
        mean = min(far.canopy_sigma_mm * math.sqrt(2 * math.pi) / period, 1.0)
        c1 = np.cos((2 * math.pi / period) * x).astype(np.float32)
        series = 1.0 + self._far_coef[0] * c1
        c_prev, c_cur = np.ones_like(c1), c1
        for coef in self._far_coef[1:]:  # cos(n t) by the Chebyshev recurrence: one cos() per pixel in all
            c_prev, c_cur = c_cur, 2 * c1 * c_cur - c_prev
            series += coef * c_cur
        inside = (x > far.x_limits_mm[0]) & (x < far.x_limits_mm[1])
        wgt = (np.clip(mean * series, 0.0, 1.0) * self._far_fade * inside).astype(np.float32)[:, None]
        flat = acc.reshape(-1, 3)
        flat[self._far_idx] = flat[self._far_idx] * (1 - wgt) + np.float32(far.colour_bgr) * wgt
