"""A forward-looking tractor camera's view of a maize field, rendered through the project's camera model.

Why through the camera model: the ground truth of everything downstream (plant pixels, row lines, lateral offsets)
must agree with :mod:`cropline.geometry` by construction, so the image is made by the same maps the pipeline
inverts. Each output pixel's ray is intersected with the ground once (:meth:`CameraModel.pixel_to_ground`; constant
for a fixed mount), moved into the field for the tractor pose and the field-frame ground texture is sampled there
(:mod:`cropline.synth.ground`). Plants are small 3-D meshes (:mod:`cropline.synth.plants`) projected through the
camera model and painted far to near (:mod:`cropline.synth.paint`).

Pose: the tractor origin (see :mod:`cropline.geometry.frames`) stands at ``x_field = lateral_mm`` (right of the
centre row), ``y_field = forward_mm`` (along the rows), heading ``heading_deg`` (positive clockwise, to the right
of the row direction).

Curved rows (``FieldSpec.row_shape``, :mod:`cropline.synth.curves`): the plants, their meshes and the ground
texture are laid out with straight rows and sheared once, ``x_world = x_row + c(y)``; poses, boxes and
``plants.csv`` are then in the (curved) world frame.

Image convention: pixel ``(i, j)`` covers ``u`` in ``[j, j + 1)``, ``v`` in ``[i, i + 1)``; its centre is
``(j + 0.5, i + 0.5)``, as in :mod:`cropline.geometry.frames`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.synth.curves import RowShape
from cropline.synth.ground import FarRows, GroundView
from cropline.synth.lighting import (
    CloudLayer,
    LightingSpec,
    MotionBlur,
    NoiseBank,
    add_sensor_noise,
    tractor_shadow_mask,
    vignette_gain,
)
from cropline.synth.paint import PlantPainter
from cropline.synth.plants import (
    KIND_MAIZE,
    PlantLayout,
    PlantMeshes,
    build_meshes,
    growth_stage,
    layout_field,
    row_positions_mm,
)
from cropline.synth.texture import TextureSpec, build_ground_texture

# Random streams derived from the field seed (numpy SeedSequence entropy: [seed, stream]).
_STREAM_TEXTURE, _STREAM_LAYOUT, _STREAM_MESHES, _STREAM_CLOUDS, _STREAM_NOISE = 1, 2, 3, 4, 100
# Far-field vegetation: the distant rows as a green band (a grazing view sees the plants overlap); the band's
# across-row Gaussian sigma is this × the stage's longest leaf. It fades in over the last 20 % of the plant range.
_FAR_CANOPY_SIGMA = 0.5
_FAR_FADE_START = 0.8
_FAR_VEG_RGB = (92, 122, 84)
# With n_rows=None, rows cover the view's widest ground point within the plant range plus this margin (room for
# lateral motion and heading).
_AUTO_ROW_MARGIN_MM = 1500.0


@dataclass(frozen=True)
class FieldSpec:
    """A maize field: row layout, crop stage, weeds, look. Lengths in mm.

    Attributes:
        row_spacing_mm, plant_spacing_mm: the paper's 600 mm rows and 300 mm plants.
        n_rows: planted rows; the centre row (``x_field = 0``) is row 0, the others at multiples of the spacing.
            ``None``: as many as the camera sees within ``plant_range_mm`` (the field fills the view).
        stage: maize growth stage, ``"V1"`` … ``"V6"``.
        missing_rate: probability that a seed position has no plant.
        weeds_per_m2: weed density over the planted area (kept ``weed_row_clearance_mm`` from the rows).
        jitter_along_mm, jitter_across_mm: Gaussian scatter of the plants about their nominal seed positions.
        size_jitter: log-normal sigma of the plant-to-plant size factor.
        y_start_mm, length_mm: the planted stretch along the rows, ``[y_start_mm, y_start_mm + length_mm]``.
        plant_range_mm: plants farther than this from the camera (ground distance) are not drawn; beyond it the
            rows continue as a green tint on the ground (they would be a few pixels wide).
        texture, lighting: the ground's and the light's look.
        row_shape: the rows' curve (:class:`~cropline.synth.curves.RowShape`; default straight).
        plant_height_mm: stretch every maize plant vertically so that the median maize height is this (mm);
            0 lays them flat on the soil (leaves as drawn, seen from above); ``None`` keeps the stage's shape.
        gaps_mm: stretches of a row without plants, each ``(row_index, y_from_mm, y_to_mm)`` in the field frame
            (an emergence gap, a blocked seeder): the seed positions there are ``missing``. The tractor's origin
            is at ``y = 0`` at the drive's start (``ground_truth.csv``'s ``distance_mm``).
        seed: everything random about the field (layout, shapes, textures, clouds) follows from it.
    """

    row_spacing_mm: float = 600.0
    plant_spacing_mm: float = 300.0
    n_rows: int | None = None
    stage: str = "V4"
    missing_rate: float = 0.1
    weeds_per_m2: float = 1.0
    weed_row_clearance_mm: float = 60.0
    jitter_along_mm: float = 30.0
    jitter_across_mm: float = 12.0
    size_jitter: float = 0.15
    y_start_mm: float = -3000.0
    length_mm: float = 40_000.0
    plant_range_mm: float = 15_000.0
    texture: TextureSpec = field(default_factory=TextureSpec)
    lighting: LightingSpec = field(default_factory=LightingSpec)
    seed: int = 0
    row_shape: RowShape = field(default_factory=RowShape)
    plant_height_mm: float | None = None
    gaps_mm: tuple[tuple[int, float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.row_spacing_mm <= 0 or self.plant_spacing_mm <= 0:
            raise ValueError(f"row_spacing_mm and plant_spacing_mm must be positive, got {self.row_spacing_mm}, "
                             f"{self.plant_spacing_mm}")
        if self.n_rows is not None and self.n_rows < 1:
            raise ValueError(f"n_rows must be >= 1, got {self.n_rows}")
        if not 0.0 <= self.missing_rate < 1.0:
            raise ValueError(f"missing_rate must be in [0, 1), got {self.missing_rate}")
        if self.weeds_per_m2 < 0:
            raise ValueError(f"weeds_per_m2 must be >= 0, got {self.weeds_per_m2}")
        if self.length_mm <= 0 or self.plant_range_mm <= 0:
            raise ValueError(f"length_mm and plant_range_mm must be positive, got {self.length_mm}, "
                             f"{self.plant_range_mm}")
        growth_stage(self.stage)
        if self.plant_height_mm is not None and not (0.0 <= self.plant_height_mm <= 2000.0):
            raise ValueError(f"plant_height_mm must be in [0, 2000], got {self.plant_height_mm}")
        if int(self.seed) < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        gaps = tuple((int(r), float(a), float(b)) for r, a, b in self.gaps_mm)
        for gap in gaps:
            if not (math.isfinite(gap[1]) and math.isfinite(gap[2]) and gap[1] < gap[2]):
                raise ValueError(f"a gap needs finite y_from_mm < y_to_mm, got {gap}")
        object.__setattr__(self, "gaps_mm", gaps)

    def rng(self, stream: int) -> np.random.Generator:
        """An independent random generator for one part of the scene (texture, layout, …)."""
        return np.random.default_rng([int(self.seed), int(stream)])


@dataclass(frozen=True)
class VisiblePlants:
    """Plants drawn in one frame (weeds included), one entry each; all in the same order.

    Attributes:
        plant_id: shape ``(n,)`` int64, index into the scene's :class:`PlantLayout`.
        kind: shape ``(n,)`` int8, :data:`cropline.synth.plants.KIND_MAIZE` or ``KIND_WEED``.
        xy_field_mm: shape ``(n, 2)`` float64, ground point in the field frame, mm.
        xy_tractor_mm: shape ``(n, 2)`` float64, ground point in the tractor frame, mm.
        contact_uv_px: shape ``(n, 2)`` float64, the camera model's pixel of the ground point (may lie outside
            the image when only leaves reach into it).
        xyxy_px: shape ``(n, 4)`` float64, box ``(u1, v1, u2, v2)`` of the drawn plant, clipped to the image.
        height_mm: shape ``(n,)`` float64, the plant's height above the soil.
    """

    plant_id: np.ndarray
    kind: np.ndarray
    xy_field_mm: np.ndarray
    xy_tractor_mm: np.ndarray
    contact_uv_px: np.ndarray
    xyxy_px: np.ndarray
    height_mm: np.ndarray

    def __len__(self) -> int:
        return len(self.plant_id)

    def contact_in_image(self, width_px: int, height_px: int) -> np.ndarray:
        """Shape ``(n,)`` bool: the ground point itself is inside the image."""
        u, v = self.contact_uv_px[:, 0], self.contact_uv_px[:, 1]
        return (u >= 0) & (u < width_px) & (v >= 0) & (v < height_px)

    def __getitem__(self, index) -> VisiblePlants:
        return VisiblePlants(*(getattr(self, f)[index] for f in (
            "plant_id", "kind", "xy_field_mm", "xy_tractor_mm", "contact_uv_px", "xyxy_px", "height_mm")))


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered view: ``image_bgr`` ``(H, W, 3)`` uint8, the plants in it, and the tractor pose it shows."""

    image_bgr: np.ndarray
    plants: VisiblePlants
    lateral_mm: float
    forward_mm: float
    heading_deg: float

    def n_maize_visible(self) -> int:
        """Maize plants whose ground point is inside the image (the ground truth's ``n_plants_visible``)."""
        h, w = self.image_bgr.shape[:2]
        inside = self.plants.contact_in_image(w, h)
        return int(np.count_nonzero(inside & (self.plants.kind == KIND_MAIZE)))


class FieldScene:
    """A field seen through one mounted camera; :meth:`render` draws it for any tractor pose.

    Construction generates the field (texture, plants) and precomputes everything that depends only on the mount
    (per-pixel ground points, mip weights, haze, vignetting, the tractor's shadow): one to a few seconds for the
    defaults, mostly the ground texture.

    Args:
        spec: the field.
        camera_model: the mounted camera (the image size is its intrinsics' size).
        layout, meshes: replace the generated plants (e.g. a few known plants for a test); ``meshes`` defaults to
            :func:`~cropline.synth.plants.build_meshes` of ``layout``.

    Attributes:
        n_rows: the planted rows (``spec.n_rows``, or the automatic count).
        layout, meshes: the plants.
    """

    def __init__(self, spec: FieldSpec, camera_model: CameraModel, *, layout: PlantLayout | None = None,
                 meshes: PlantMeshes | None = None) -> None:
        self.spec = spec
        self.camera = camera_model
        light = spec.lighting
        texture = build_ground_texture(spec.texture, spec.row_spacing_mm, spec.rng(_STREAM_TEXTURE),
                                       light.sun_azimuth_deg)
        stage = growth_stage(spec.stage)
        self.n_rows = spec.n_rows if spec.n_rows is not None else _auto_rows(spec, camera_model)
        rows_x = row_positions_mm(self.n_rows, spec.row_spacing_mm)
        far = FarRows(start_mm=_FAR_FADE_START * spec.plant_range_mm, end_mm=spec.plant_range_mm,
                      row_spacing_mm=spec.row_spacing_mm, canopy_sigma_mm=_FAR_CANOPY_SIGMA * stage.longest_leaf_mm,
                      x_limits_mm=_far_limits(spec, rows_x),
                      colour_bgr=tuple(float(c) for c in _FAR_VEG_RGB[::-1]))
        self.ground = GroundView(camera_model, texture, light, far)
        if layout is None:
            layout = layout_field(
                n_rows=self.n_rows, row_spacing_mm=spec.row_spacing_mm, plant_spacing_mm=spec.plant_spacing_mm,
                y_range_mm=(spec.y_start_mm, spec.y_start_mm + spec.length_mm), stage=spec.stage,
                missing_rate=spec.missing_rate, jitter_along_mm=spec.jitter_along_mm,
                jitter_across_mm=spec.jitter_across_mm, size_jitter=spec.size_jitter,
                weeds_per_m2=spec.weeds_per_m2, weed_row_clearance_mm=spec.weed_row_clearance_mm,
                rng=spec.rng(_STREAM_LAYOUT))
        if spec.gaps_mm:
            layout = _with_gaps(layout, spec.gaps_mm)
        meshes = meshes if meshes is not None else build_meshes(layout, spec.rng(_STREAM_MESHES))
        if spec.plant_height_mm is not None:
            meshes = _stretch_maize(layout, meshes, spec.plant_height_mm)
        self.row_shape = spec.row_shape
        if not spec.row_shape.is_straight:
            layout, meshes = _shear_plants(layout, meshes, spec.row_shape)
        self.layout = layout
        self.meshes = meshes
        self.painter = PlantPainter(camera_model, layout, self.meshes, spec.plant_range_mm)
        self.clouds = CloudLayer.generate(light.cloud_size_mm, spec.rng(_STREAM_CLOUDS)) \
            if light.cloud_shadow > 0 else None
        self._sun_field = light.sun_direction_field()
        self._colour_gains = light.colour_gains_bgr()
        self._blur_cache: dict[float, MotionBlur] = {}
        self._noise: NoiseBank | None = None  # drawn on first use
        w, h = camera_model.intrinsics.size
        gain = vignette_gain(w, h, light.vignetting)
        if light.tractor_shadow > 0:  # the sun as seen at heading 0; the shadow moves with the tractor
            gain = gain * (1.0 - light.tractor_shadow * tractor_shadow_mask(camera_model, self._sun_field))
        self._gain = gain.astype(np.float32)

    @property
    def size_px(self) -> tuple[int, int]:
        """``(width, height)`` of the rendered images."""
        return self.camera.intrinsics.size

    def render(self, lateral_mm: float, forward_mm: float, heading_deg: float, *, motion_blur_mm: float = 0.0,
               noise_dn: float = 0.0, noise_seed: int = 0) -> RenderedFrame:
        """Draw the view for a tractor pose.

        Args:
            lateral_mm, forward_mm, heading_deg: the tractor origin's pose in the field (see the module docstring).
            motion_blur_mm: ground travel during the exposure (speed × exposure time); 0 for a sharp frame.
            noise_dn: sensor noise sigma at mid grey, in 8-bit counts; the noise pattern follows from the field seed
                and ``noise_seed`` (give each frame of a video its own).

        Returns:
            the image and the plants in it (ground truth for detection).
        """
        light = self.spec.lighting
        pose = (float(lateral_mm), float(forward_mm), float(heading_deg))
        xf, yf = self.ground.field_coordinates(*pose)
        ground = self.ground.render(xf if self.row_shape.is_straight else xf - self.row_shape.c(yf), yf)
        projected = self.painter.visible(*pose)
        if light.plant_shadow > 0:
            self.painter.cast_shadows(ground, projected, pose, self._sun_field, light.plant_shadow,
                                      light.shadow_blur_px)
        img = np.clip(ground, 0, 255).astype(np.uint8)
        self.painter.draw(img, projected)

        gain = self._gain
        if self.clouds is not None:
            gain = gain * (1.0 - light.cloud_shadow * self.clouds.sample(xf, yf))
        out = self._motion_blur(motion_blur_mm).apply(img) if motion_blur_mm > 0 else img.astype(np.float32)
        out *= gain[..., None] * self._colour_gains
        if noise_dn > 0:
            h, w = out.shape[:2]
            if self._noise is None:
                self._noise = NoiseBank.generate(w, h, self.spec.rng(_STREAM_NOISE))
            frame_rng = np.random.default_rng([int(self.spec.seed), _STREAM_NOISE, int(noise_seed)])
            out = add_sensor_noise(out, noise_dn, self._noise.draw(h, w, frame_rng))
        image = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        ids = projected.plant_id
        plants = VisiblePlants(
            plant_id=ids, kind=self.layout.kind[ids], xy_field_mm=self.layout.xy_field_mm[ids],
            xy_tractor_mm=projected.xy_tractor_mm, contact_uv_px=self.camera.ground_to_pixel(projected.xy_tractor_mm),
            xyxy_px=projected.xyxy_px, height_mm=self.meshes.height_mm[ids])
        return RenderedFrame(image, plants, *pose)

    def _motion_blur(self, travel_mm: float) -> MotionBlur:
        key = round(float(travel_mm), 3)
        if key not in self._blur_cache:
            self._blur_cache[key] = MotionBlur.for_travel(self.camera, self.ground.ground_xy_tractor_mm, key)
        return self._blur_cache[key]


def _with_gaps(layout: PlantLayout, gaps_mm: tuple[tuple[int, float, float], ...]) -> PlantLayout:
    """The layout with the maize of each gap's row and stretch marked ``missing`` (:attr:`FieldSpec.gaps_mm`)."""
    y = layout.xy_field_mm[:, 1]
    gone = np.zeros(len(y), bool)
    for row, y_from, y_to in gaps_mm:
        gone |= (layout.row_index == row) & (y >= y_from) & (y <= y_to)
    return replace(layout, missing=layout.missing | (gone & (layout.kind == KIND_MAIZE)))


def _stretch_maize(layout: PlantLayout, meshes: PlantMeshes, height_mm: float) -> PlantMeshes:
    """Scale the maize parts' heights (``z``) so the median maize plant is ``height_mm`` tall (weeds unchanged)."""
    maize = (layout.kind == KIND_MAIZE) & ~layout.missing & (meshes.height_mm > 0)
    if not np.any(maize):
        return meshes
    factor = height_mm / float(np.median(meshes.height_mm[maize]))
    part_maize = maize[meshes.part_plant]
    outline, midrib = meshes.outline_field_mm.copy(), meshes.midrib_field_mm.copy()
    for arr in (outline, midrib):
        z = arr[part_maize, :, 2]
        arr[part_maize, :, 2] = np.maximum(z * factor, 0.5)  # flat plants stay just above the soil
    height = meshes.height_mm.copy()
    height[maize] = 0.0
    np.maximum.at(height, meshes.part_plant[part_maize], outline[part_maize, :, 2].max(axis=1))
    return replace(meshes, outline_field_mm=outline, midrib_field_mm=midrib, height_mm=height)


def _shear_plants(layout: PlantLayout, meshes: PlantMeshes, shape: RowShape) -> tuple[PlantLayout, PlantMeshes]:
    """Move every plant, and every vertex of its meshes, by ``c(y)`` along ``x`` (straight rows → curved rows)."""
    xy = layout.xy_field_mm.copy()
    xy[:, 0] += shape.c(xy[:, 1])
    outline = meshes.outline_field_mm.copy()
    outline[..., 0] += shape.c(outline[..., 1])
    midrib = meshes.midrib_field_mm.copy()
    midrib[..., 0] += shape.c(midrib[..., 1])
    return replace(layout, xy_field_mm=xy), replace(meshes, outline_field_mm=outline, midrib_field_mm=midrib)


def _far_limits(spec: FieldSpec, rows_x: np.ndarray) -> tuple[float, float]:
    """``x_field`` span of the distant rows: the planted strip, or unbounded when the rows are automatic (the crop
    goes on beyond the drawn plants, as far as the camera sees)."""
    if spec.n_rows is None:
        return (-math.inf, math.inf)
    return (float(rows_x[0] - spec.row_spacing_mm / 2), float(rows_x[-1] + spec.row_spacing_mm / 2))


def _auto_rows(spec: FieldSpec, model: CameraModel) -> int:
    """Rows needed so that the planted strip covers the view out to the plant range (odd, centred)."""
    w, h = model.intrinsics.size
    u = np.linspace(0, w, 33)
    v = np.linspace(0, h, 97)
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    g = model.pixel_to_ground(uv)
    foot = model.mount.position_tractor_mm
    d = np.hypot(g[:, 0] - foot[0], g[:, 1] - foot[1])
    ok = np.isfinite(d) & (d <= spec.plant_range_mm)
    half = float(np.abs(g[ok, 0]).max()) if np.any(ok) else 0.0
    # Heading turns the view over the field: allow for up to ~10 degrees of it over the plant range.
    half += _AUTO_ROW_MARGIN_MM + spec.plant_range_mm * math.sin(math.radians(10.0))
    side = int(math.ceil(half / spec.row_spacing_mm))
    return 2 * side + 1


def scene_for_drive(spec: FieldSpec, camera_model: CameraModel, y_end_mm: float) -> FieldScene:
    """A scene whose planted stretch covers a drive that ends at ``y_end_mm`` plus the view ahead of it."""
    need_end_mm = y_end_mm + spec.plant_range_mm
    if spec.y_start_mm + spec.length_mm < need_end_mm:
        spec = replace(spec, length_mm=need_end_mm - spec.y_start_mm)
    return FieldScene(spec, camera_model)
