"""A procedural, periodic ground texture in FIELD coordinates: straw-covered no-till soil with row strips.

Why the field frame: the texture must stay glued to the ground while the tractor moves, so it is built once as an
image over the field plane (``x_field`` across the rows, ``y_field`` along them) and every frame samples it through
the camera model. The tile repeats in both directions; its width is a whole number of row spacings so the
row-aligned structure (the planter's cleaned strip of darker, exposed soil along each seed row, straw between the
rows) lines up with the plant rows of :mod:`cropline.synth.field`.

Sampling far away needs pre-filtered copies (a mip pyramid), chosen per output pixel by how much ground the pixel
covers, otherwise straw would alias into noise near the horizon. :class:`GroundTexture` holds the pyramid;
:meth:`GroundTexture.sample_level` reads one level at field coordinates.

Texture image convention: row ``i`` / column ``j`` of level ``l`` covers ``y_field`` in
``[i, i + 1) * texel_y_mm[l]`` and ``x_field`` in ``[j, j + 1) * texel_x_mm[l]`` (modulo the tile), BGR ``uint8``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# Tile sides in texels are rounded to a multiple of this, so that coarse noise octaves upsample by whole factors
# and the tile stays exactly periodic.
_TILE_MULTIPLE_PX = 64


@dataclass(frozen=True)
class TextureSpec:
    """How the ground looks. Lengths in mm on the ground; colours ``(R, G, B)`` in 0–255 (converted to BGR inside).

    Attributes:
        texel_mm: base texel size; about the ground footprint of a pixel at the bottom of a 640×480 D435 view
            (~3.5 mm across), so the near field is sharp without wasting memory.
        tile_length_mm: period of the tile along the rows; long enough that a 20 m drive does not show obvious
            repeats. The tile width is ``tile_rows`` row spacings.
        tile_rows: tile width in row spacings.
        soil_rgb, soil_dark_rgb: dry and moist soil.
        straw_rgb: fresh straw; older strands are greyer and darker (``straw_age``).
        straw_cover: target fraction of the inter-row area covered by straw, 0–1.
        straw_patchiness: how much the straw gathers in drifts with bare soil between, 0 (even) … 1.
        strip_straw_factor: straw density inside the cleaned seed-row strip relative to between rows.
        strip_width_mm: width of the cleaned, darker strip centred on each seed row.
        straw_length_mm: (min, max) strand length.
        clods_per_m2: soil clods (small shaded lumps), more of them in the strips.
        pebbles_per_m2: small light stones.
    """

    texel_mm: float = 2.0
    tile_length_mm: float = 9600.0
    tile_rows: int = 8
    soil_rgb: tuple[int, int, int] = (140, 130, 120)
    soil_dark_rgb: tuple[int, int, int] = (84, 76, 70)
    straw_rgb: tuple[int, int, int] = (226, 220, 204)
    straw_age: float = 0.5
    straw_cover: float = 0.75
    straw_patchiness: float = 0.6
    strip_straw_factor: float = 0.35
    strip_width_mm: float = 170.0
    straw_length_mm: tuple[float, float] = (40.0, 220.0)
    straw_width_mm: float = 4.0
    clods_per_m2: float = 45.0
    pebbles_per_m2: float = 25.0

    def __post_init__(self) -> None:
        if self.texel_mm <= 0 or self.tile_length_mm <= 0 or self.tile_rows < 1:
            raise ValueError("texel_mm and tile_length_mm must be positive and tile_rows >= 1, got "
                             f"{self.texel_mm}, {self.tile_length_mm}, {self.tile_rows}")
        if not 0.0 <= self.straw_cover <= 1.0:
            raise ValueError(f"straw_cover must be in [0, 1], got {self.straw_cover}")


@dataclass(frozen=True)
class GroundTexture:
    """A periodic field-frame texture and its mip pyramid.

    Attributes:
        levels: BGR ``uint8`` images, ``levels[0]`` full resolution, each next one half the size (rounded up).
        tile_mm: ``(width, length)`` of the tile on the ground: period in ``x_field`` and ``y_field``, mm.
        texel_x_mm, texel_y_mm: per-level texel size across / along the rows, mm (tuples, one per level).
    """

    levels: tuple[np.ndarray, ...]
    tile_mm: tuple[float, float]
    texel_x_mm: tuple[float, ...]
    texel_y_mm: tuple[float, ...]

    @property
    def n_levels(self) -> int:
        return len(self.levels)

    def level_for_footprint(self, footprint_mm: np.ndarray) -> np.ndarray:
        """Fractional mip level whose texel matches a pixel's ground footprint (mm), clipped to the pyramid."""
        base = min(self.texel_x_mm[0], self.texel_y_mm[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            lod = np.log2(np.maximum(footprint_mm, 1e-6) / base)
        return np.clip(np.nan_to_num(lod, nan=self.n_levels - 1.0), 0.0, self.n_levels - 1.0)

    def wrap(self, x_field_mm: np.ndarray, y_field_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Field coordinates (float64, mm) → position inside the tile (float32, mm), for :meth:`sample_level`.

        Done once per frame in float64 (a field is tens of metres long; float32 would lose the texel).
        """
        width_mm, length_mm = self.tile_mm
        x = x_field_mm - np.floor(x_field_mm * (1.0 / width_mm)) * width_mm
        y = y_field_mm - np.floor(y_field_mm * (1.0 / length_mm)) * length_mm
        return x.astype(np.float32), y.astype(np.float32)

    def sample_level(self, level: int, x_tile_mm: np.ndarray, y_tile_mm: np.ndarray) -> np.ndarray:
        """Bilinear samples of level ``level`` at tile positions from :meth:`wrap` (equal shapes, float32 mm) →
        BGR ``uint8`` ``(*shape, 3)``; the tile wraps around at its edges."""
        map_x = x_tile_mm * np.float32(1.0 / self.texel_x_mm[level]) - np.float32(0.5)
        map_y = y_tile_mm * np.float32(1.0 / self.texel_y_mm[level]) - np.float32(0.5)
        return cv2.remap(self.levels[level], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def _bgr(rgb: tuple[int, int, int]) -> np.ndarray:
    return np.array(rgb[::-1], dtype=np.float32)


def periodic_noise(shape: tuple[int, int], cell_px: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth value noise in ``[0, 1]`` that tiles exactly: shape ``(h, w)`` float32, feature size ``cell_px``.

    ``h`` and ``w`` must be multiples of ``cell_px``: a coarse random grid is upsampled by a whole factor from a
    wrap-padded copy, so the left/right and top/bottom edges match.
    """
    h, w = shape
    cell_px = max(1, int(cell_px))
    if h % cell_px or w % cell_px:
        raise ValueError(f"noise shape {shape} is not a multiple of the cell size {cell_px}")
    coarse = rng.random((h // cell_px, w // cell_px)).astype(np.float32)
    if cell_px == 1:
        return coarse
    pad = 2
    padded = np.pad(coarse, pad, mode="wrap")
    up = cv2.resize(padded, (padded.shape[1] * cell_px, padded.shape[0] * cell_px), interpolation=cv2.INTER_CUBIC)
    return np.clip(up[pad * cell_px: pad * cell_px + h, pad * cell_px: pad * cell_px + w], 0.0, 1.0)


def _fbm(shape: tuple[int, int], cells_px: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Sum of noise octaves (fractal noise), zero-mean, roughly unit-range, shape ``(h, w)`` float32."""
    out = np.zeros(shape, np.float32)
    total = 0.0
    for cell in cells_px:
        amp = math.sqrt(cell)
        out += amp * (periodic_noise(shape, cell, rng) - 0.5)
        total += amp
    return out / total * 2.0


def _wrapped_copies(points_px: np.ndarray, reach_px: float, size_px: tuple[int, int]) -> np.ndarray:
    """Shapes near a tile edge, copied across it so that the drawn tile stays periodic.

    ``points_px``: shape ``(n, k, 2)`` (x, y) texel coordinates of ``n`` shapes; returns ``(m, k, 2)``, ``m >= n``.
    """
    w, h = size_px
    anchor = points_px[:, 0, :]
    out = [points_px]
    for dx in (-w, 0, w):
        for dy in (-h, 0, h):
            if dx == 0 and dy == 0:
                continue
            moved = anchor + (dx, dy)
            near = ((moved[:, 0] > -reach_px) & (moved[:, 0] < w + reach_px)
                    & (moved[:, 1] > -reach_px) & (moved[:, 1] < h + reach_px))
            if np.any(near):
                out.append(points_px[near] + np.array([dx, dy], dtype=points_px.dtype))
    return np.concatenate(out, axis=0)


def _strip_profile(width_px: int, texel_x_mm: float, row_spacing_mm: float, strip_width_mm: float) -> np.ndarray:
    """Cleaned-strip weight per texel column, 1 on a seed row line, 0 between rows; shape ``(width_px,)``."""
    x_mm = (np.arange(width_px) + 0.5) * texel_x_mm
    d = np.abs((x_mm + row_spacing_mm / 2) % row_spacing_mm - row_spacing_mm / 2)  # distance to nearest row
    half = strip_width_mm / 2
    t = np.clip((d - 0.6 * half) / (0.8 * half), 0.0, 1.0)
    return (1.0 - t * t * (3 - 2 * t)).astype(np.float32)


def _draw_straw(img: np.ndarray, rng: np.random.Generator, spec: TextureSpec, texel_mm: float,
                density: np.ndarray, n_strands: int, shade: float, sun_dir_px: np.ndarray) -> None:
    """Draw ``n_strands`` straw strands (bent 3-point polylines) with a thin shadow, in place, wrapped at edges.

    ``density``: ``(h, w)`` relative straw density in ``[0, 1]`` (fewer strands in the cleaned strips and in bare
    patches); strand centres are rejection-sampled from it.
    """
    h, w = img.shape[:2]
    if n_strands <= 0:  # a bare field (straw_cover 0): nothing to draw, and no empty arrays to reduce below
        return
    cand = int(n_strands / max(float(density.mean()), 1e-3) * 1.1) + 16
    x = rng.random(cand) * w
    y = rng.random(cand) * h
    keep = rng.random(cand) < density[np.minimum(y.astype(int), h - 1), np.minimum(x.astype(int), w - 1)]
    x, y = x[keep][:n_strands], y[keep][:n_strands]
    n = len(x)
    if n == 0:
        return
    lo, hi = spec.straw_length_mm
    length_px = np.exp(rng.uniform(math.log(lo), math.log(hi), n)) / texel_mm
    # Straw lies mostly along the direction of the previous harvest (the rows), with a wide spread.
    angle = rng.normal(math.pi / 2, 0.9, n)
    bend = rng.normal(0.0, 0.12, n) * length_px
    d = np.column_stack((np.cos(angle), np.sin(angle)))
    perp = np.column_stack((-d[:, 1], d[:, 0]))
    centre = np.column_stack((x, y))
    p0 = centre - d * length_px[:, None] / 2
    p2 = centre + d * length_px[:, None] / 2
    p1 = centre + perp * bend[:, None]
    pts = np.stack((p0, p1, p2), axis=1)
    pts = _wrapped_copies(pts, float(hi / texel_mm), (w, h))
    n_all = len(pts)
    base = _bgr(spec.straw_rgb)
    grey = np.float32([150, 150, 148])
    age = rng.random(n_all) * spec.straw_age
    bright = rng.uniform(0.78, 1.08, n_all) * shade
    colours = ((1 - age)[:, None] * base + age[:, None] * grey) * bright[:, None]
    thick = np.clip(np.round(rng.normal(spec.straw_width_mm / texel_mm, 0.35, n_all)), 1, 3).astype(int)
    fixed = np.round(pts * 16).astype(np.int32)  # 4 fractional bits
    shadow = np.round((pts + sun_dir_px) * 16).astype(np.int32)
    n_bins = 6
    col_bin = np.clip(((bright - bright.min()) / max(np.ptp(bright), 1e-6) * n_bins).astype(int), 0, n_bins - 1)
    for t in np.unique(thick):
        sel_t = thick == t
        shadow_colour = tuple(float(c) for c in _bgr(spec.soil_dark_rgb) * 0.7)
        cv2.polylines(img, list(shadow[sel_t]), False, shadow_colour, int(t), cv2.LINE_AA, 4)
        for b in range(n_bins):
            sel = sel_t & (col_bin == b)
            if np.any(sel):
                colour = tuple(float(c) for c in np.clip(colours[sel].mean(axis=0), 0, 255))
                cv2.polylines(img, list(fixed[sel]), False, colour, int(t), cv2.LINE_AA, 4)


def _draw_blobs(img: np.ndarray, rng: np.random.Generator, count: int, size_px: tuple[float, float],
                colour_fn, sun_dir_px: np.ndarray, accept_col: np.ndarray | None = None) -> None:
    """Shaded lumps (clods, pebbles): a shadow ellipse away from the sun, the body, a highlight toward it."""
    h, w = img.shape[:2]
    if count <= 0:
        return
    x = rng.random(count * 2) * w
    if accept_col is not None:
        x = x[rng.random(len(x)) < accept_col[np.minimum(x.astype(int), w - 1)]]
    x = x[:count]
    n = len(x)
    y = rng.random(n) * h
    a = np.exp(rng.uniform(math.log(size_px[0]), math.log(size_px[1]), n))
    b = a * rng.uniform(0.5, 0.95, n)
    ang = rng.uniform(0, 180, n)
    pts = _wrapped_copies(np.column_stack((x, y))[:, None, :], float(size_px[1] * 2), (w, h))[:, 0, :]
    reps = len(pts) // max(n, 1) + 1
    a, b, ang = (np.tile(v, reps)[: len(pts)] for v in (a, b, ang))
    body = colour_fn(len(pts))
    for (cx, cy), ai, bi, angi, col in zip(pts, a, b, ang, body, strict=True):
        axes = (max(int(round(ai * 16)), 8), max(int(round(bi * 16)), 8))
        c = (int(round(cx * 16)), int(round(cy * 16)))
        sh = (int(round((cx + sun_dir_px[0] * ai * 0.5) * 16)), int(round((cy + sun_dir_px[1] * ai * 0.5) * 16)))
        hi = (int(round((cx - sun_dir_px[0] * ai * 0.3) * 16)), int(round((cy - sun_dir_px[1] * ai * 0.3) * 16)))
        cv2.ellipse(img, sh, axes, float(angi), 0, 360, tuple(float(v) * 0.55 for v in col), -1, cv2.LINE_AA, 4)
        cv2.ellipse(img, c, axes, float(angi), 0, 360, tuple(float(v) for v in col), -1, cv2.LINE_AA, 4)
        small = (max(axes[0] // 2, 8), max(axes[1] // 2, 8))
        cv2.ellipse(img, hi, small, float(angi), 0, 360, tuple(min(float(v) * 1.2, 255.0) for v in col), -1,
                    cv2.LINE_AA, 4)


def _blur_wrapped(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of a periodic image (OpenCV's filters have no wrap-around border)."""
    pad = 2 * int(math.ceil(2 * sigma_px)) + 1
    padded = np.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
    return cv2.GaussianBlur(padded, (0, 0), sigma_px)[pad:-pad, pad:-pad]


def build_ground_texture(spec: TextureSpec, row_spacing_mm: float, rng: np.random.Generator,
                         sun_azimuth_deg: float = 200.0) -> GroundTexture:
    """Generate the tile and its pyramid. Deterministic for the state of ``rng``.

    ``sun_azimuth_deg`` (field frame, clockwise from ``+y_field``) orients the small shadows of straw and clods, so
    they agree with the plants' cast shadows.
    """
    width_mm = spec.tile_rows * row_spacing_mm
    w = max(_TILE_MULTIPLE_PX, int(round(width_mm / spec.texel_mm / _TILE_MULTIPLE_PX)) * _TILE_MULTIPLE_PX)
    h = max(_TILE_MULTIPLE_PX, int(round(spec.tile_length_mm / spec.texel_mm / _TILE_MULTIPLE_PX)) * _TILE_MULTIPLE_PX)
    tx, ty = width_mm / w, spec.tile_length_mm / h
    texel = 0.5 * (tx + ty)
    az = math.radians(sun_azimuth_deg)
    # Shadows fall away from the sun: in texel coordinates (x right = +x_field, y down = +y_field).
    sun_dir_px = -np.array([math.sin(az), math.cos(az)]) * 1.2

    strip = _strip_profile(w, tx, row_spacing_mm, spec.strip_width_mm)
    # Soil: several octaves of noise between dry and moist colour; the strips are moister and darker.
    cells = tuple(c for c in (2, 8, 32) if h % c == 0 and w % c == 0)
    moist = _fbm((h, w), cells, rng) * 0.5 + 0.5 * (periodic_noise((h, w), _TILE_MULTIPLE_PX, rng) - 0.5)
    m = np.clip(0.45 + 0.35 * moist + 0.3 * strip[None, :], 0.0, 1.0)
    grain = 1.0 + 0.18 * (periodic_noise((h, w), 1, rng) - 0.5)
    dry, wet = _bgr(spec.soil_rgb), _bgr(spec.soil_dark_rgb)
    img = np.empty((h, w, 3), np.uint8)
    for c in range(3):  # per channel keeps the temporaries 2-D and float32
        img[..., c] = cv2.convertScaleAbs((dry[c] + (wet[c] - dry[c]) * m) * grain)

    area_m2 = width_mm * spec.tile_length_mm / 1e6
    # Clods: darker lumps, favouring the cleaned strips where the planter's row cleaner threw them.
    soil_dark = _bgr(spec.soil_dark_rgb)
    soil_lit = _bgr(spec.soil_rgb)

    def clod_colour(n: int) -> np.ndarray:
        t = rng.random(n)[:, None]
        return (t * soil_dark + (1 - t) * soil_lit) * rng.uniform(0.85, 1.1, n)[:, None]

    _draw_blobs(img, rng, int(spec.clods_per_m2 * area_m2), (6 / texel, 28 / texel), clod_colour, sun_dir_px,
                accept_col=0.35 + 0.65 * strip)
    # Straw: a lower, older, greyer layer and an upper, fresher one; far fewer strands in the cleaned strips.
    lo, hi = spec.straw_length_mm
    mean_len = (hi - lo) / math.log(hi / lo)
    strand_area_mm2 = mean_len * spec.straw_width_mm * 1.6
    # Straw lies in drifts: a low-frequency patchiness times the row pattern.
    patch_cells = next((c for c in (_TILE_MULTIPLE_PX, 32, 16) if h % c == 0 and w % c == 0), 1)
    patches = np.clip(0.25 + spec.straw_patchiness * 2.0 * (periodic_noise((h, w), patch_cells, rng) - 0.5)
                      + (1 - spec.straw_patchiness) * 0.75, 0.0, 1.0)
    density = (1.0 - (1.0 - spec.strip_straw_factor) * strip)[None, :] * patches
    n_total = int(-math.log(max(1.0 - spec.straw_cover, 1e-3)) * area_m2 * 1e6 / strand_area_mm2
                  * float(density.mean()))
    _draw_straw(img, rng, spec, texel, density, n_total // 2, 0.82, sun_dir_px)
    _draw_straw(img, rng, spec, texel, density, n_total - n_total // 2, 1.0, sun_dir_px)

    def pebble_colour(n: int) -> np.ndarray:
        return np.float32([168, 170, 172]) * rng.uniform(0.8, 1.1, n)[:, None]

    _draw_blobs(img, rng, int(spec.pebbles_per_m2 * area_m2), (2 / texel, 6 / texel), pebble_colour, sun_dir_px)

    levels = [_blur_wrapped(img, 0.6)]
    txs, tys = [tx], [ty]
    while min(levels[-1].shape[:2]) > 4:
        prev = levels[-1]
        nh, nw = (prev.shape[0] + 1) // 2, (prev.shape[1] + 1) // 2
        levels.append(cv2.resize(_blur_wrapped(prev, 1.0), (nw, nh), interpolation=cv2.INTER_AREA))
        txs.append(width_mm / nw)
        tys.append(spec.tile_length_mm / nh)
    return GroundTexture(tuple(levels), (width_mm, spec.tile_length_mm), tuple(txs), tuple(tys))
