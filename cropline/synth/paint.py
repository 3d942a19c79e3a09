"""Projecting the plants' 3-D parts into one camera and painting them, far to near, with their cast shadows.

Why a level of detail: a default view holds a thousand or more plants, most of them a few pixels tall near the
horizon. Parts large in the image are filled polygons drawn one by one in depth order (painter's algorithm,
anti-aliased, with a midrib line); parts smaller than a few pixels are drawn as one-pixel anti-aliased lines along
their centre line, batched by colour class — one OpenCV call per class instead of one per part. (OpenCV fills a
*list* of polygons with the even-odd rule, so overlapping leaves cannot share a fill call.)

Projection is the camera model's (:meth:`CameraModel.tractor_to_pixel`): rotation and translation of
``mount.camera_from_tractor``, then :meth:`CameraIntrinsics.distort_normalized`. It is written out per coordinate
here because a ``(N, 3) @ (3, 3)`` matrix product goes through multithreaded BLAS, which was measured 30–100× slower
than plain arithmetic on these shared 2-core machines; a test checks the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cropline.geometry.camera import PIXEL_CENTRE_OFFSET, CameraModel
from cropline.geometry.frames import tractor_from_field_xy
from cropline.synth.lighting import shadow_offset_field
from cropline.synth.plants import KIND_MAIZE, LEAF_POINTS, PlantLayout, PlantMeshes

# Fixed-point fraction bits for OpenCV drawing (1/16 px vertex precision).
SHIFT_BITS = 4
# Parts drawn with a lighter midrib when their image length exceeds this (px).
_MIDRIB_MIN_PX = 22.0
# Level of detail: a part shorter than _LOD_SPAN_PX and narrower than _LOD_WIDTH_PX in the image is drawn as a
# line along its centre line, batched by colour class (_LOD_COLOUR_BINS classes per plant kind).
_LOD_SPAN_PX = 10.0
_LOD_WIDTH_PX = 1.5
_LOD_COLOUR_BINS = 6
# Points at least this far in front of the camera's image plane project (mm); nearer ones count as behind.
_MIN_DEPTH_MM = 1.0


@dataclass(frozen=True)
class ProjectedPlants:
    """The plants of one pose that reach into the image, with their parts in pixels.

    Attributes:
        plant_id: shape ``(n,)`` int64, layout indices.
        xy_tractor_mm: shape ``(n, 2)``, their ground points in the tractor frame.
        xyxy_px: shape ``(n, 4)``, box of all their projected parts, clipped to the image.
        fill_parts: shape ``(f,)`` mesh part indices drawn as polygons, far to near.
        fill_uv_px: shape ``(f, 2K, 2)`` their outlines in pixels.
        line_parts: shape ``(l,)`` mesh part indices drawn as centre lines.
        line_uv_px: shape ``(l, K, 2)`` their centre lines in pixels.
    """

    plant_id: np.ndarray
    xy_tractor_mm: np.ndarray
    xyxy_px: np.ndarray
    fill_parts: np.ndarray
    fill_uv_px: np.ndarray
    line_parts: np.ndarray
    line_uv_px: np.ndarray


class PlantPainter:
    """Projects and draws one layout's meshes through one camera."""

    def __init__(self, model: CameraModel, layout: PlantLayout, meshes: PlantMeshes, plant_range_mm: float) -> None:
        self.model = model
        self.layout = layout
        self.meshes = meshes
        self.plant_range_mm = float(plant_range_mm)
        w, h = model.intrinsics.size
        self.size_px = (w, h)
        t = model.mount.camera_from_tractor
        self._rot = t[:3, :3].copy()
        self._trans = t[:3, 3].copy()
        self._foot = model.mount.position_tractor_mm[:2].copy()
        counts = np.bincount(meshes.part_plant, minlength=len(layout))
        self._part_count = counts
        self._part_start = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
        outline = meshes.outline_field_mm
        self._part_length_mm = np.ptp(outline, axis=1).max(axis=1) if len(outline) else np.zeros(0)
        k = LEAF_POINTS
        self._part_width_mm = (np.linalg.norm(outline[:, :k] - outline[:, 2 * k - 1: k - 1: -1], axis=-1).max(axis=1)
                               if len(outline) else np.zeros(0))
        self._bins, self._bin_colours = _colour_classes(meshes, layout)
        self._r2_max = model.intrinsics.projectable_radius() ** 2

    def project(self, xyz_tractor_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tractor-frame points ``(..., 3)`` → pixels ``(..., 2)`` (NaN behind the camera) and depth ``(...)`` mm.

        Equal to :meth:`CameraModel.tractor_to_pixel` (the same rotation, translation and distortion model).
        """
        p = np.asarray(xyz_tractor_mm, dtype=np.float64)
        shape = p.shape[:-1]
        x, y, z = (p[..., i].reshape(-1) for i in range(3))
        r, t = self._rot, self._trans
        cx = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + t[0]
        cy = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + t[1]
        cz = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + t[2]
        front = cz > _MIN_DEPTH_MM
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.where(front, cx / cz, np.nan)
            yn = np.where(front, cy / cz, np.nan)
        # far outside the view a real lens model folds back (its radial polynomial turns over): such points
        # would paint leaves across the middle of the image, so they count as not visible
        outside = xn * xn + yn * yn > self._r2_max
        xn, yn = np.where(outside, np.nan, xn), np.where(outside, np.nan, yn)
        uv = self.model.intrinsics.distort_normalized(np.column_stack((xn, yn))) + PIXEL_CENTRE_OFFSET
        return uv.reshape(*shape, 2), cz.reshape(shape)

    def _to_tractor(self, xyz_field_mm: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
        flat = xyz_field_mm.reshape(-1, 3)
        xy = tractor_from_field_xy(flat[:, :2], *pose)
        return np.column_stack((xy, flat[:, 2])).reshape(xyz_field_mm.shape)

    def visible(self, lateral_mm: float, forward_mm: float, heading_deg: float) -> ProjectedPlants:
        """Plants within range whose projected parts meet the image, and those parts in pixels."""
        layout, meshes = self.layout, self.meshes
        pose = (float(lateral_mm), float(forward_mm), float(heading_deg))
        w, h = self.size_px
        xy_t = tractor_from_field_xy(layout.xy_field_mm, *pose)
        near = np.hypot(xy_t[:, 0] - self._foot[0], xy_t[:, 1] - self._foot[1]) <= self.plant_range_mm
        cand = np.flatnonzero(near & ~layout.missing & (self._part_count > 0))
        # Cull on the plant's centre with a margin of its projected size; remember its depth for the detail level.
        centre = np.column_stack((xy_t[cand], 0.5 * meshes.height_mm[cand]))
        uv_c, depth_c = self.project(centre)
        size_px = (meshes.reach_mm[cand] + meshes.height_mm[cand]) * self.model.intrinsics.fx \
            / np.maximum(depth_c, _MIN_DEPTH_MM)
        ok = np.isfinite(uv_c[:, 0]) & (uv_c[:, 0] > -size_px) & (uv_c[:, 0] < w + size_px) \
            & (uv_c[:, 1] > -size_px) & (uv_c[:, 1] < h + size_px)
        cand, depth_c = cand[ok], depth_c[ok]
        counts = self._part_count[cand]
        part_idx = _ranges(self._part_start[cand], counts)
        part_depth = np.repeat(depth_c, counts)
        scale = self.model.intrinsics.fx / np.maximum(part_depth, _MIN_DEPTH_MM)
        small = (self._part_length_mm[part_idx] * scale < _LOD_SPAN_PX) \
            & (self._part_width_mm[part_idx] * scale < _LOD_WIDTH_PX)

        fill_idx = part_idx[~small]
        fill_uv, fill_depth = self.project(self._to_tractor(meshes.outline_field_mm[fill_idx], pose))
        line_idx = part_idx[small]
        line_uv, _ = self.project(self._to_tractor(meshes.midrib_field_mm[line_idx], pose))

        # Per-part extents in pixels, then per plant (a plant's parts are contiguous in part_idx).
        lo = np.full((len(part_idx), 2), np.nan)
        hi = np.full((len(part_idx), 2), np.nan)
        for sel, uv in ((~small, fill_uv), (small, line_uv)):
            if len(uv):
                lo[sel], hi[sel] = uv.min(axis=1), uv.max(axis=1)  # NaN for parts partly behind the camera
        if len(cand):
            starts = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
            lo_p = np.fmin.reduceat(lo, starts, axis=0)
            hi_p = np.fmax.reduceat(hi, starts, axis=0)
        else:
            lo_p = hi_p = np.zeros((0, 2))
        seen = np.all(np.isfinite(lo_p), axis=1) & (hi_p[:, 0] > 0) & (lo_p[:, 0] < w) & (hi_p[:, 1] > 0) \
            & (lo_p[:, 1] < h)
        box = np.column_stack((np.clip(lo_p[:, 0], 0, w), np.clip(lo_p[:, 1], 0, h),
                               np.clip(hi_p[:, 0], 0, w), np.clip(hi_p[:, 1], 0, h)))[seen]
        ids = cand[seen]

        fill_ok = np.flatnonzero(np.all(np.isfinite(fill_uv), axis=(1, 2))) if len(fill_uv) else np.zeros(0, int)
        order = fill_ok[np.argsort(-fill_depth[fill_ok].mean(axis=1), kind="stable")] if len(fill_ok) else fill_ok
        line_ok = np.all(np.isfinite(line_uv), axis=(1, 2)) if len(line_uv) else np.zeros(0, bool)
        return ProjectedPlants(ids.astype(np.int64), xy_t[ids], box, fill_idx[order], fill_uv[order],
                               line_idx[line_ok], line_uv[line_ok])

    def cast_shadows(self, ground_bgr: np.ndarray, projected: ProjectedPlants, pose: tuple[float, float, float],
                     sun_direction_field: np.ndarray, strength: float, blur_px: float) -> None:
        """Darken ``ground_bgr`` (float32 ``(H, W, 3)``, in place) under the drawn parts' sun shadows."""
        w, h = self.size_px
        mask = np.zeros((h, w), np.uint8)
        for parts, source, kind in ((projected.fill_parts, self.meshes.outline_field_mm, "fill"),
                                    (projected.line_parts, self.meshes.midrib_field_mm, "line")):
            if not len(parts):
                continue
            pts = source[parts]
            ground_f = shadow_offset_field(pts, sun_direction_field)
            ground_t = tractor_from_field_xy(ground_f.reshape(-1, 2), *pose)
            uv, _ = self.project(np.column_stack((ground_t, np.zeros(len(ground_t)))).reshape(*pts.shape[:-1], 3))
            ok = np.all(np.isfinite(uv), axis=(1, 2))
            fixed = np.round((uv[ok] - 0.5) * (1 << SHIFT_BITS)).astype(np.int32)
            if kind == "fill":
                for poly in fixed:
                    cv2.fillPoly(mask, [poly], 255, cv2.LINE_8, SHIFT_BITS)
            elif len(fixed):
                cv2.polylines(mask, list(fixed), False, 255, 1, cv2.LINE_AA, SHIFT_BITS)
        soft = cv2.GaussianBlur(mask, (0, 0), blur_px).astype(np.float32)
        ground_bgr *= (1.0 - strength / 255.0 * soft)[..., None]

    def draw(self, img: np.ndarray, projected: ProjectedPlants) -> None:
        """Paint the parts onto ``img`` (BGR uint8, in place): small ones batched first, then large far to near."""
        if len(projected.line_parts):
            fixed = np.round((projected.line_uv_px - 0.5) * (1 << SHIFT_BITS)).astype(np.int32)
            bins = self._bins[projected.line_parts]
            for b in np.unique(bins):
                sel = np.flatnonzero(bins == b)
                cv2.polylines(img, list(fixed[sel]), False, self._bin_colours[b], 1, cv2.LINE_AA, SHIFT_BITS)
        if not len(projected.fill_parts):
            return
        k = LEAF_POINTS
        fixed = np.round((projected.fill_uv_px - 0.5) * (1 << SHIFT_BITS)).astype(np.int32)
        colours = self.meshes.colour_bgr[projected.fill_parts].astype(np.float64)
        span = np.ptp(projected.fill_uv_px, axis=1).max(axis=1)
        for poly, colour, extent in zip(fixed, colours.tolist(), span.tolist(), strict=True):
            cv2.fillPoly(img, [poly], colour, cv2.LINE_AA, SHIFT_BITS)
            if extent > _MIDRIB_MIN_PX:
                mid = (poly[:k - 1] + poly[2 * k - 1: k: -1]) // 2
                cv2.polylines(img, [mid], False, [min(v * 1.18 + 8, 255.0) for v in colour], 1, cv2.LINE_AA,
                              SHIFT_BITS)


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(s, s + c)`` for each start and count, without a Python loop."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(starts - np.concatenate(([0], np.cumsum(counts)[:-1])), counts)
    return np.arange(total, dtype=np.int64) + offsets


def _colour_classes(meshes: PlantMeshes, layout: PlantLayout) -> tuple[np.ndarray, list[tuple[float, ...]]]:
    """Colour class of every part (by plant kind and brightness quantile) and each class's mean colour (BGR)."""
    m = len(meshes.part_plant)
    bins = np.zeros(m, dtype=np.int64)
    colours: list[tuple[float, ...]] = []
    if m == 0:
        return bins, colours
    lum = meshes.colour_bgr.astype(np.float64).sum(axis=1)
    kind = layout.kind[meshes.part_plant]
    for ki, kv in enumerate((KIND_MAIZE, 1 - KIND_MAIZE)):
        sel = np.flatnonzero(kind == kv)
        if not len(sel):
            continue
        edges = np.quantile(lum[sel], np.linspace(0, 1, _LOD_COLOUR_BINS + 1)[1:-1])
        local = np.searchsorted(edges, lum[sel])
        bins[sel] = ki * _LOD_COLOUR_BINS + local
    for b in range(2 * _LOD_COLOUR_BINS):
        sel = bins == b
        colours.append(tuple(float(c) for c in meshes.colour_bgr[sel].mean(axis=0)) if np.any(sel) else (0.0,) * 3)
    return bins, colours
