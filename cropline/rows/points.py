"""Plant points: detections → one point per plant, in the image and on the ground (tractor frame).

The paper takes the box centre (its Eq. 5–6). In a pitched forward view a seedling's box centre lies *above* the
point where the plant meets the soil, so projecting it onto the *ground* puts the plant too far ahead and, off the
centre column, too far out. Three anchors, each projected onto the plane at the height where that point really is:

* ``"bottom"`` — the box's bottom-centre, on the ground (``Z = 0``): right for an upright plant whose lowest leaf
  tip is near its stem; a drooping leaf pulls it sideways.
* ``"center"`` — the box centre, on the plane ``Z = point_height_mm`` (about half the plant's height).
* ``"mask"`` — the thickest part of the vegetation mask inside the box (the distance transform's ridge), where a
  seedling's leaves join the whorl: the least sensitive to how the leaves happen to fall. Needs the detector's
  mask (the classical detector has one); on ``Z = point_height_mm``.

Measured on rendered V4 maize (four fields × four poses, classical detector, one frame each, no filter): offset
RMS 18 mm for ``bottom``, 16 mm for ``center``, 12 mm for ``mask``; with the renderer's exact plant boxes,
``bottom`` gives 4 mm — the detector's boxes, not the geometry, set the accuracy.
For a top-down (drone) view all coincide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from cropline.detect.base import Detections
from cropline.detect.workspace import work_buffer
from cropline.geometry.camera import CameraModel

Anchor = Literal["center", "bottom", "mask"]
ANCHORS: tuple[str, ...] = ("mask", "bottom", "center")
#: Height above the ground of a V4 seedling's box centre / leaf whorl, mm (rendered and real seedlings: 40-80 mm);
#: used until the plants' own height has been measured (``point_height_mm=None`` in the pipeline).
DEFAULT_POINT_HEIGHT_MM = 60.0
#: Where each anchor sits, as a fraction of the measured plant height: the box centre at half the height; the mask's
#: thickest point (the whorl, where the leaves leave the stem) lower, as the leaves arch up and out (0.35 measured
#: best on rendered V2 and V4 maize: 30 of 83 mm and 60 of 171 mm).
POINT_HEIGHT_FRACTION = {"center": 0.5, "mask": 0.35, "bottom": 0.0}


@dataclass(frozen=True)
class PlantPoints:
    """One point per detected plant.

    Attributes:
        uv_px: shape ``(N, 2)``, image pixels of the chosen anchor.
        xy_tractor_mm: shape ``(N, 2)``, the anchor on the ground in the tractor frame; NaN-free (points whose ray
            misses the ground are dropped).
        weight: shape ``(N,)``, detection confidence in ``[0, 1]``, used to weight fits.
        det_index: shape ``(N,)``, index of the detection each point came from.
    """

    uv_px: np.ndarray
    xy_tractor_mm: np.ndarray
    weight: np.ndarray
    det_index: np.ndarray

    def __len__(self) -> int:
        return len(self.uv_px)

    def subset(self, mask: np.ndarray) -> PlantPoints:
        return PlantPoints(self.uv_px[mask], self.xy_tractor_mm[mask], self.weight[mask], self.det_index[mask])


def mask_points_uv(mask: np.ndarray, xyxy_px: np.ndarray, *, ridge_fraction: float = 0.7,
                   mask_scale_uv: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """The thickest part of the mask in each box, shape ``(N, 2)``: weighted centroid of the distance transform
    above ``ridge_fraction`` of its maximum. Boxes without mask pixels fall back to their centre.

    ``mask_scale_uv``: the mask's pixels per image pixel (across, down) when it is a resized copy (the classical
    detector's ``work_scale``): the boxes are scaled onto it and the points back, so the distance transform and
    the gathers run on its pixels only. (A pixel ``[i, i + 1)`` maps to ``[i·s, (i + 1)·s)``, as an area resize.)

    The box is ``[int(u1), ceil(u2)]`` × ``[int(v1), ceil(v2)]`` (one pixel past the detector's exclusive corner,
    clipped to the image). One distance transform for the image; then the small boxes all at once, with no
    Python loop over them (a frame has hundreds): every box row is a contiguous slice of the flattened
    transform, so the pixels of all boxes are one gather, each box's maximum a ``maximum.reduceat`` over its
    rows, and the ridge sums one ``bincount`` each over the pixels at or above their box's threshold; the few
    large boxes (over :data:`_MASK_POINTS_CROP_PX` pixels, most of the pixels) each by three OpenCV passes over
    its crop (maximum, threshold, moments), cheaper than gathering them. Overlapping boxes each see all their
    pixels, as a per-box crop does. Same points as cropping box by box, up to float rounding (float64 sums
    instead of float32 ones: below 1e-4 px).
    """
    boxes = np.asarray(xyxy_px, dtype=np.float64).reshape(-1, 4)
    su, sv = (float(v) for v in mask_scale_uv)
    if (su, sv) != (1.0, 1.0):
        scale = np.array([su, sv, su, sv])
        return mask_points_uv(mask, boxes * scale, ridge_fraction=ridge_fraction) / scale[:2]
    out = np.column_stack(((boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2))  # the fallback
    if len(boxes) == 0:
        return out
    src = np.ascontiguousarray(mask, dtype=np.uint8)
    dist = cv2.distanceTransform(src, cv2.DIST_L2, 3, dst=work_buffer("distance", src.shape, np.float32))
    h, w = dist.shape
    a = np.maximum(boxes[:, 0].astype(np.int64), 0)
    b = np.maximum(boxes[:, 1].astype(np.int64), 0)
    bw = np.maximum(np.minimum(np.ceil(boxes[:, 2]).astype(np.int64) + 1, w) - a, 0)
    bh = np.maximum(np.minimum(np.ceil(boxes[:, 3]).astype(np.int64) + 1, h) - b, 0)
    bh[bw == 0] = 0
    area = bw * bh
    # a large box costs more in the gather than in OpenCV's own passes over its crop; a small one the other way
    big = area > _MASK_POINTS_CROP_PX
    for i in np.flatnonzero(big):
        uv = _ridge_centroid_crop(dist[b[i]:b[i] + bh[i], a[i]:a[i] + bw[i]], ridge_fraction)
        if uv is not None:
            out[i] = (a[i] + uv[0] + 0.5, b[i] + uv[1] + 0.5)
    small = np.flatnonzero(~big)
    if len(small) == 0:
        return out
    # boxes in chunks of at most _MASK_POINTS_CHUNK_PX pixels together (memory), usually one chunk
    cum = np.cumsum(area[small])
    chunk = cum // _MASK_POINTS_CHUNK_PX
    for c in np.unique(chunk):
        sel = small[chunk == c]
        ok, uv = _ridge_centroids(dist, a[sel], b[sel], bw[sel], bh[sel], ridge_fraction)
        out[sel[ok]] = uv[ok]
    return out


#: Box pixels gathered at once by :func:`mask_points_uv` (a 640×480 frame with hundreds of boxes has ~0.3 M).
_MASK_POINTS_CHUNK_PX = 1 << 22
#: Boxes larger than this (pixels) are measured on their own crop (:func:`_ridge_centroid_crop`): a rendered
#: 640×480 frame has ~250 boxes, of which the ~7 above this hold 60 % of the box pixels; a box costs OpenCV about
#: as much as the gather of ~500 pixels.
_MASK_POINTS_CROP_PX = 1024


def _ridge_centroid_crop(crop: np.ndarray, ridge_fraction: float) -> tuple[float, float] | None:
    """The ridge centroid of one box's crop of the distance transform (float32), relative to the crop's corner;
    ``None`` without a mask pixel. The same threshold as :func:`_ridge_centroids` (``ridge_fraction`` × the
    maximum, rounded to float32, pixels at or above it); sums in float64 by ``cv2.moments`` (another order than
    ``bincount``'s: the same point up to ~1e-12 px)."""
    peak = cv2.minMaxLoc(crop)[1]
    if not peak > 0:
        return None
    threshold = np.float32(ridge_fraction * float(np.float32(peak)))
    # THRESH_TOZERO keeps the pixels strictly above its threshold: the float32 just below ours keeps those at it
    _, ridge = cv2.threshold(crop, float(np.nextafter(threshold, np.float32(-np.inf))), 0.0, cv2.THRESH_TOZERO)
    m = cv2.moments(ridge)
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def _ridge_centroids(dist: np.ndarray, a: np.ndarray, b: np.ndarray, bw: np.ndarray, bh: np.ndarray,
                     ridge_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """For boxes ``[a, a + bw) × [b, b + bh)`` (clipped; ``bh = 0`` for empty ones) of the distance transform:
    ``(has a positive maximum, ridge centroid + 0.5)`` per box, see :func:`mask_points_uv`."""
    n_boxes = len(a)
    h, w = dist.shape
    uv = np.zeros((n_boxes, 2))
    rows = np.flatnonzero(bh)  # boxes with pixels
    if len(rows) == 0:
        return np.zeros(n_boxes, bool), uv
    index = np.int32 if h * w < 2**31 else np.int64
    # one (box, row) pair per box row: a contiguous slice of the flattened transform
    pair_box = np.repeat(np.arange(n_boxes), bh)
    first_pair = np.cumsum(bh) - bh
    pair_row = b[pair_box] + (np.arange(len(pair_box)) - first_pair[pair_box])
    pair_len = bw[pair_box]
    first_px = np.cumsum(pair_len) - pair_len
    flat = np.repeat((pair_row * w + a[pair_box] - first_px).astype(index), pair_len)
    flat += np.arange(len(flat), dtype=index)
    values = dist.reshape(-1)[flat]
    peak = np.zeros(n_boxes, np.float32)
    peak[rows] = np.maximum.reduceat(np.maximum.reduceat(values, first_px), first_pair[rows])
    # compared in float32, as a float32 crop against a Python float is
    threshold = (ridge_fraction * peak.astype(np.float64)).astype(np.float32)
    ridge = np.flatnonzero(values >= np.repeat(threshold[pair_box], pair_len))
    box = pair_box[np.searchsorted(first_px, ridge, side="right") - 1]  # the ridge pixels' boxes
    weight = values[ridge].astype(np.float64)
    v, u = np.divmod(flat[ridge], w)
    total = np.bincount(box, weights=weight, minlength=n_boxes)
    su = np.bincount(box, weights=(u - a[box]) * weight, minlength=n_boxes)
    sv = np.bincount(box, weights=(v - b[box]) * weight, minlength=n_boxes)
    ok = peak > 0
    uv[ok, 0] = a[ok] + su[ok] / total[ok] + 0.5
    uv[ok, 1] = b[ok] + sv[ok] / total[ok] + 0.5
    return ok, uv


def anchor_points_uv(detections: Detections, anchor: Anchor, mask: np.ndarray | None = None,
                     mask_scale_uv: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """Image points of the chosen anchor, shape ``(N, 2)``; ``"mask"`` without a mask falls back to ``"bottom"``.
    ``mask_scale_uv``: see :func:`mask_points_uv`."""
    if anchor == "center":
        return detections.centers_uv_px
    if anchor == "bottom" or (anchor == "mask" and mask is None):
        return detections.bottom_centers_uv_px
    if anchor == "mask":
        return mask_points_uv(mask, detections.xyxy_px, mask_scale_uv=mask_scale_uv)
    raise ValueError(f"anchor must be one of {', '.join(ANCHORS)}, got {anchor!r}")


def anchor_height_mm(anchor: Anchor, point_height_mm: float, has_mask: bool) -> float:
    """The height of the plane an anchor is projected onto (0 for box bottoms on the ground)."""
    return 0.0 if anchor == "bottom" or (anchor == "mask" and not has_mask) else point_height_mm


def estimate_plant_height_mm(detections: Detections, model: CameraModel, *, max_range_mm: float = 8_000.0,
                             min_boxes: int = 5) -> float | None:
    """Median height of the detected plants above the ground (mm), from their boxes; ``None`` with too few.

    An upright plant's box runs from its ground contact (bottom edge, ``Z = 0``) to its top. The bottom-centre
    gives the ground point; the top-centre pixel's ray passes above it at the plant's height. Boxes cut by the
    image border or farther than ``max_range_mm`` (too few pixels) are skipped. This lets the plant point's height
    follow the crop's growth stage instead of a fixed guess.
    """
    if len(detections) < min_boxes:
        return None
    h, w = model.intrinsics.height_px, model.intrinsics.width_px
    box = detections.xyxy_px
    inside = (box[:, 1] > 1) & (box[:, 3] < h - 1) & (box[:, 0] > 1) & (box[:, 2] < w - 1)
    if inside.sum() < min_boxes:
        return None
    bottom = detections.bottom_centers_uv_px[inside]
    top = np.column_stack((bottom[:, 0], box[inside, 1]))
    ground = model.pixel_to_ground(bottom)
    ok = np.isfinite(ground[:, 0]) & ((ground[:, 1] - model.mount.forward_mm) <= max_range_mm)
    if ok.sum() < min_boxes:
        return None
    rays = model.rays_tractor(top[ok])
    centre = model.mount.position_tractor_mm
    d_xy = rays[:, :2]
    # where the top ray passes over the ground point (closest horizontal approach)
    s = ((ground[ok] - centre[:2]) * d_xy).sum(axis=1) / np.maximum((d_xy * d_xy).sum(axis=1), 1e-12)
    z = centre[2] + s * rays[:, 2]
    z = z[(s > 0) & np.isfinite(z) & (z > 0)]
    return float(np.median(z)) if len(z) >= min_boxes else None


def plant_points(detections: Detections, model: CameraModel, *, anchor: Anchor = "bottom",
                 mask: np.ndarray | None = None, point_height_mm: float = DEFAULT_POINT_HEIGHT_MM,
                 max_range_mm: float = 12_000.0, mask_scale_uv: tuple[float, float] = (1.0, 1.0)) -> PlantPoints:
    """Project detections onto the tractor frame, dropping points beyond ``max_range_mm`` ahead of the camera.

    Far points carry little lateral information (a pixel covers decimetres there) but can dominate a fit.
    ``mask`` (bool ``(H, W)``) is the detector's vegetation mask, used by ``anchor="mask"``; ``mask_scale_uv``
    its pixels per image pixel when it is at a working resolution (:func:`mask_points_uv`).
    """
    uv = anchor_points_uv(detections, anchor, mask, mask_scale_uv)
    z = anchor_height_mm(anchor, point_height_mm, mask is not None)
    xy = model.pixel_to_plane(uv, z) if len(uv) else np.zeros((0, 2))
    ok = np.isfinite(xy[:, 0]) & ((xy[:, 1] - model.mount.forward_mm) <= max_range_mm)
    idx = np.flatnonzero(ok)
    return PlantPoints(uv[ok], xy[ok], detections.confidence[ok], idx)
