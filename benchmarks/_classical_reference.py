"""The classical detector and the mask anchor as they were before the issue-15 speed-up (benchmark use only).

A verbatim copy of ``cropline/detect/classical.py`` and ``cropline.rows.points.mask_points_uv`` at commit 0f0132b,
kept so that ``benchmarks/classical_speed.py`` can time old against new side by side in one run and check that
both give the same detections. Not part of the package; do not import it from ``cropline``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from cropline.detect.base import Detections
from cropline.errors import InputError

VegetationIndex = Literal["exg", "exgr", "hsv"]
ThresholdMethod = Literal["otsu", "adaptive"]

INDICES: tuple[str, ...] = ("exg", "exgr", "hsv")
THRESHOLDS: tuple[str, ...] = ("otsu", "adaptive")

#: Per-index floor under any threshold (index units): about the greenest bare soil or straw seen in CRBD and the
#: real maize video (ExG of soil 0.0 … 0.05, plants 0.1 … 0.5; ExGR of soil −0.3 … −0.1).
DEFAULT_MIN_INDEX: dict[str, float] = {"exg": 0.05, "exgr": 0.0, "hsv": 0.15}
#: Per-index span above the threshold that counts as fully confident greenness (index units).
DEFAULT_CONTRAST_SCALE: dict[str, float] = {"exg": 0.2, "exgr": 0.3, "hsv": 0.4}
#: OpenCV hue (0 … 180) band taken as green for the ``"hsv"`` index: yellow-green to cyan-green.
HSV_GREEN_HUE = (30, 90)
#: Bins of the histogram Otsu runs on.
OTSU_BINS = 256


@dataclass(frozen=True)
class PlantComponents:
    """Intermediate result of :meth:`ClassicalDetector.analyse`, kept for drawing and debugging.

    Attributes:
        mask: shape ``(H, W)`` bool, the cleaned vegetation mask.
        threshold: the index threshold used (index units; for ``"adaptive"``, the floor under the local means).
        plant_size_px: the plant length used to split long components, pixels.
        detections: the detections (pieces of split components included).
        split: shape ``(N,)`` bool, True where a detection is a piece of a longer component.
    """

    mask: np.ndarray
    threshold: float
    plant_size_px: float
    detections: Detections
    split: np.ndarray


def vegetation_index(image_bgr: np.ndarray, index: VegetationIndex = "exg", *, min_brightness: float = 30.0) -> np.ndarray:
    """Per-pixel vegetation index, float32 ``(H, W)``; see the module docstring for each index's range.

    Args:
        image_bgr: ``(H, W, 3)`` uint8 BGR image.
        index: ``"exg"``, ``"exgr"`` or ``"hsv"``.
        min_brightness: pixels with ``R + G + B`` below this (0 … 765) get index 0.
    """
    image = _check_image(image_bgr)
    if index not in INDICES:
        raise InputError(f"unknown vegetation index {index!r}; expected one of {', '.join(INDICES)}", field="index")
    bgr = image.astype(np.float32)
    total = bgr.sum(axis=2)
    dark = total < min_brightness
    if index == "hsv":
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        hue = hsv[..., 0]
        green = (hue >= HSV_GREEN_HUE[0]) & (hue <= HSV_GREEN_HUE[1]) & ~dark
        return np.where(green, hsv[..., 1].astype(np.float32) / 255.0, np.float32(0.0))
    safe_total = np.where(dark, np.float32(1.0), total)
    b, g, r = (bgr[..., i] / safe_total for i in range(3))
    exg = 2.0 * g - r - b
    value = exg if index == "exg" else exg - (1.4 * r - g)
    return np.where(dark, np.float32(0.0), value).astype(np.float32)


def otsu_threshold(values: np.ndarray, *, bins: int = OTSU_BINS) -> float:
    """Otsu's threshold of a float array (any shape): the split maximising the between-class variance.

    The histogram spans the 0.1 … 99.9 percentiles, so a few extreme pixels do not squash it.
    """
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    lo, hi = np.percentile(flat, [0.1, 99.9])
    if not hi > lo:
        return float(hi)
    counts, edges = np.histogram(flat, bins=bins, range=(lo, hi))
    centres = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(counts).astype(np.float64)
    w1 = w0[-1] - w0
    m0 = np.cumsum(counts * centres)
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    return float(edges[int(np.argmax(between)) + 1])


def vegetation_mask(
    image_bgr: np.ndarray,
    index: VegetationIndex = "exg",
    threshold: ThresholdMethod | float = "otsu",
    *,
    min_index: float | None = None,
    adaptive_window_frac: float = 0.1,
    open_px: int | None = None,
    close_px: int | None = None,
) -> np.ndarray:
    """Binary vegetation mask, bool ``(H, W)``: True where the pixel is plant.

    Args:
        image_bgr: ``(H, W, 3)`` uint8 BGR image.
        index: vegetation index, see :func:`vegetation_index`.
        threshold: ``"otsu"``, ``"adaptive"``, or a number (a fixed threshold in index units).
        min_index: floor under the threshold; ``None`` = the index's default (:data:`DEFAULT_MIN_INDEX`).
        adaptive_window_frac: for ``"adaptive"``, the window side as a fraction of ``min(H, W)``.
        open_px, close_px: morphology kernel sizes (opening removes specks, closing fills leaf gaps);
            ``None`` = relative to the image size (see :func:`default_morphology_px`); 0 or 1 = none.
    """
    return _segment(image_bgr, index, threshold, min_index, adaptive_window_frac, open_px, close_px)[0]


def default_morphology_px(image_shape: tuple[int, ...]) -> tuple[int, int]:
    """Default (open, close) kernel sizes: about 0.3 % and 0.8 % of the image's shorter side, odd.

    At 240 px that is (1, 3) — no opening, tiny closing, since CRBD seedlings are a few pixels wide; at 1080 px
    it is (3, 9).
    """
    short = min(image_shape[:2])
    return _odd(0.003 * short), _odd(0.008 * short)


@dataclass(frozen=True)
class ClassicalDetector:
    """Training-free plant detector implementing :class:`cropline.detect.base.Detector`.

    Attributes:
        index, threshold, min_index, adaptive_window_frac, open_px, close_px: see :func:`vegetation_mask`.
        min_brightness: see :func:`vegetation_index`.
        min_area_frac: components smaller than this fraction of the image area are dropped (at least
            ``min_area_px_floor`` pixels).
        max_area_frac: compact components larger than this fraction of the image area are dropped.
        split_length_ratio: components longer than this many piece lengths are split (see the module docstring).
        max_piece_aspect: a piece wider, across the component's major axis, than this many piece lengths is a
            slice through a mat rather than a piece of a row, and is dropped.
        plant_size_px: plant length for splitting, pixels; ``None`` = the area-weighted median size of the
            compact components.
        contrast_scale: greenness span for the confidence; ``None`` = the index's default.
        size_saturation: area, in multiples of the minimum area, at which the size factor reaches 1.
        min_confidence: detections below this confidence are dropped: specks of sensor noise a hair above the
            threshold (bare soil under Otsu's floor scores below 0.03; faint CRBD seedlings 0.03 … 0.1).
    """

    index: VegetationIndex = "exg"
    threshold: ThresholdMethod | float = "otsu"
    min_index: float | None = None
    adaptive_window_frac: float = 0.1
    open_px: int | None = None
    close_px: int | None = None
    min_brightness: float = 30.0
    min_area_frac: float = 2e-5
    min_area_px_floor: int = 4
    max_area_frac: float = 0.05
    split_length_ratio: float = 2.5
    max_piece_aspect: float = 3.0
    plant_size_px: float | None = None
    contrast_scale: float | None = None
    size_saturation: float = 4.0
    min_confidence: float = 0.03
    names: tuple[str, ...] = ("maize",)

    def __post_init__(self) -> None:
        if self.index not in INDICES:
            raise InputError(f"unknown vegetation index {self.index!r}; expected one of {', '.join(INDICES)}",
                             field="index")
        if isinstance(self.threshold, str) and self.threshold not in THRESHOLDS:
            raise InputError(f"unknown threshold {self.threshold!r}; expected one of {', '.join(THRESHOLDS)} or a "
                             "number", field="threshold")
        if not 0 <= self.min_area_frac < self.max_area_frac <= 1:
            raise InputError(f"need 0 <= min_area_frac < max_area_frac <= 1, got {self.min_area_frac}, "
                             f"{self.max_area_frac}", field="min_area_frac")
        if self.split_length_ratio <= 1:
            raise InputError(f"split_length_ratio must exceed 1, got {self.split_length_ratio}",
                             field="split_length_ratio")

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        return self.analyse(image_bgr).detections

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """The cleaned vegetation mask this detector works on, bool ``(H, W)``."""
        return self._mask(image_bgr)[0]

    def analyse(self, image_bgr: np.ndarray) -> PlantComponents:
        """Detections plus the mask, threshold and split flags behind them."""
        mask, thr, index_img = self._mask(image_bgr)
        h, w = mask.shape
        min_area = max(self.min_area_px_floor, self.min_area_frac * h * w)
        max_area = self.max_area_frac * h * w
        _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
        keep = np.flatnonzero(areas >= min_area) + 1  # label ids
        if len(keep) == 0:
            return PlantComponents(mask, thr, float("nan"), Detections.empty(self.names), np.zeros(0, bool))
        pixels = _pixels_by_label(labels, keep)
        axes = [_major_axis(p) for p in pixels]
        lengths = np.array([_extent_along_px(p, centre, axis) for p, (centre, axis) in zip(pixels, axes, strict=True)])
        thickness = areas[keep - 1] / lengths  # mean width of a strip of that length and area
        elongated = lengths > self.split_length_ratio * thickness
        plant_size = self.plant_size_px
        if plant_size is None:
            sizes = np.maximum(stats[keep, cv2.CC_STAT_WIDTH], stats[keep, cv2.CC_STAT_HEIGHT]).astype(np.float64)
            compact = ~elongated if (~elongated).any() else np.ones(len(keep), bool)
            # area-weighted: the size of the component a typical vegetation pixel is in, so that a crowd of
            # soil specks does not make the plants look long
            plant_size = _weighted_median(sizes[compact], areas[keep - 1][compact])
        plant_size = max(plant_size, 1.0)
        contrast = self.contrast_scale or DEFAULT_CONTRAST_SCALE[self.index]
        boxes: list[np.ndarray] = []
        conf: list[float] = []
        split: list[bool] = []
        for pts_vu, (centre, axis), length, thick in zip(pixels, axes, lengths, thickness, strict=True):
            piece_px = max(float(thick), plant_size)
            pieces = _split_along(pts_vu, centre, axis, piece_px) if length > self.split_length_ratio * piece_px \
                else [pts_vu]
            for piece in pieces:
                if len(piece) < min_area or len(piece) > max_area:
                    continue
                if len(pieces) > 1 and _extent_across_px(piece, axis) > self.max_piece_aspect * piece_px:
                    continue  # a slice across a wide mat, not a piece of a row
                v, u = piece[:, 0], piece[:, 1]
                greenness = np.clip((float(index_img[v, u].mean()) - thr) / contrast, 0.0, 1.0)
                size = min(1.0, len(piece) / (self.size_saturation * min_area))
                if greenness * size < self.min_confidence:
                    continue
                boxes.append(np.array([u.min(), v.min(), u.max() + 1, v.max() + 1], dtype=np.float64))
                conf.append(float(greenness * size))
                split.append(len(pieces) > 1)
        if not boxes:
            return PlantComponents(mask, thr, plant_size, Detections.empty(self.names), np.zeros(0, bool))
        det = Detections(np.stack(boxes), np.asarray(conf), np.zeros(len(boxes), np.int64), self.names)
        return PlantComponents(mask, thr, plant_size, det, np.asarray(split))

    def _mask(self, image_bgr: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        return _segment(image_bgr, self.index, self.threshold, self.min_index, self.adaptive_window_frac,
                        self.open_px, self.close_px, self.min_brightness)


def _segment(image_bgr: np.ndarray, index: VegetationIndex, threshold: ThresholdMethod | float,
             min_index: float | None, adaptive_window_frac: float, open_px: int | None, close_px: int | None,
             min_brightness: float = 30.0) -> tuple[np.ndarray, float, np.ndarray]:
    """Shared body of :func:`vegetation_mask` and the detector: ``(mask (H, W) bool, threshold, index (H, W))``."""
    values = vegetation_index(image_bgr, index, min_brightness=min_brightness)
    floor = DEFAULT_MIN_INDEX[index] if min_index is None else float(min_index)
    if threshold == "otsu":
        thr = max(otsu_threshold(values), floor)
        mask = values > thr
    elif threshold == "adaptive":
        window = _odd(adaptive_window_frac * min(values.shape), minimum=3)
        local = cv2.blur(values, (window, window), borderType=cv2.BORDER_REFLECT)
        thr = floor
        mask = (values > local) & (values > floor)
    elif isinstance(threshold, (int, float)) and not isinstance(threshold, bool):
        # A fixed threshold is the user's number; the floor applies only if they also set one.
        thr = float(threshold) if min_index is None else max(float(threshold), floor)
        mask = values > thr
    else:
        raise InputError(f"unknown threshold {threshold!r}; expected one of {', '.join(THRESHOLDS)} or a number",
                         field="threshold")
    auto_open, auto_close = default_morphology_px(values.shape)
    mask_u8 = mask.astype(np.uint8)
    for size, op in ((auto_open if open_px is None else open_px, cv2.MORPH_OPEN),
                     (auto_close if close_px is None else close_px, cv2.MORPH_CLOSE)):
        if size and size > 1:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(size), int(size)))
            mask_u8 = cv2.morphologyEx(mask_u8, op, kernel)
    return mask_u8.astype(bool), thr, values


def _check_image(image_bgr: np.ndarray) -> np.ndarray:
    image = np.asarray(image_bgr)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or image.shape[0] == 0 or image.shape[1] == 0:
        raise InputError(f"expected a (H, W, 3) uint8 BGR image, got shape {image.shape} dtype {image.dtype}",
                         field="image_bgr")
    return image


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, cumulative[-1] / 2)])


def _odd(value: float, minimum: int = 1) -> int:
    n = max(minimum, int(round(value)))
    return n if n % 2 else n + 1


def _pixels_by_label(labels: np.ndarray, label_ids: np.ndarray) -> list[np.ndarray]:
    """The ``(v, u)`` int pixel coordinates of each listed label, one ``(n_i, 2)`` array each, in one pass."""
    v, u = np.nonzero(labels)
    lab = labels[v, u]
    order = np.argsort(lab, kind="stable")
    lab, v, u = lab[order], v[order], u[order]
    starts = np.searchsorted(lab, label_ids, side="left")
    ends = np.searchsorted(lab, label_ids, side="right")
    vu = np.column_stack((v, u))
    return [vu[s:e] for s, e in zip(starts, ends, strict=True)]


def _major_axis(pts_vu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and unit major-axis direction ``(dv, du)`` of a pixel set (its covariance's main eigenvector)."""
    pts = pts_vu.astype(np.float64)
    centre = pts.mean(axis=0)
    if len(pts) < 2:
        return centre, np.array([1.0, 0.0])
    dv, du = pts[:, 0] - centre[0], pts[:, 1] - centre[1]
    svv, suu, svu = float(np.mean(dv * dv)), float(np.mean(du * du)), float(np.mean(dv * du))
    # main eigenvector of [[svv, svu], [svu, suu]] in closed form (no BLAS call per component)
    angle = 0.5 * np.arctan2(2 * svu, svv - suu)
    return centre, np.array([np.cos(angle), np.sin(angle)])


def _extent_along_px(pts_vu: np.ndarray, centre_vu: np.ndarray, axis_vu: np.ndarray) -> float:
    """Extent of a pixel set along the direction ``axis_vu`` through ``centre_vu``, pixels."""
    t = (pts_vu[:, 0] - centre_vu[0]) * axis_vu[0] + (pts_vu[:, 1] - centre_vu[1]) * axis_vu[1]
    return float(t.max() - t.min() + 1.0)


def _extent_across_px(piece_vu: np.ndarray, axis_vu: np.ndarray) -> float:
    """Extent of a pixel set across the direction ``axis_vu`` (unit ``(dv, du)``), pixels."""
    t = piece_vu[:, 1] * axis_vu[0] - piece_vu[:, 0] * axis_vu[1]
    return float(t.max() - t.min() + 1.0)


def _split_along(pts_vu: np.ndarray, centre_vu: np.ndarray, axis_vu: np.ndarray,
                 piece_length_px: float) -> list[np.ndarray]:
    """Cut a pixel set into consecutive slices about ``piece_length_px`` long along ``axis_vu``."""
    t = (pts_vu[:, 0] - centre_vu[0]) * axis_vu[0] + (pts_vu[:, 1] - centre_vu[1]) * axis_vu[1]
    span = t.max() - t.min() + 1.0
    n = max(1, int(round(span / piece_length_px)))
    which = np.minimum(((t - t.min()) / span * n).astype(np.int64), n - 1)
    order = np.argsort(which, kind="stable")
    bounds = np.searchsorted(which[order], np.arange(n + 1))
    return [pts_vu[order[bounds[i]:bounds[i + 1]]] for i in range(n)]


def mask_points_uv(mask: np.ndarray, xyxy_px: np.ndarray, *, ridge_fraction: float = 0.7) -> np.ndarray:
    """The thickest part of the mask in each box, shape ``(N, 2)``: weighted centroid of the distance transform
    above ``ridge_fraction`` of its maximum. Boxes without mask pixels fall back to their centre."""
    dist = cv2.distanceTransform(np.ascontiguousarray(mask, dtype=np.uint8), cv2.DIST_L2, 3)
    h, w = mask.shape
    out = np.empty((len(xyxy_px), 2))
    for i, (u1, v1, u2, v2) in enumerate(xyxy_px):
        a, b = max(int(u1), 0), max(int(v1), 0)
        c, d = min(int(np.ceil(u2)) + 1, w), min(int(np.ceil(v2)) + 1, h)
        roi = dist[b:d, a:c]
        peak = float(roi.max()) if roi.size else 0.0
        if peak <= 0:
            out[i] = ((u1 + u2) / 2, (v1 + v2) / 2)
            continue
        vv, uu = np.nonzero(roi >= ridge_fraction * peak)
        wt = roi[vv, uu]
        out[i] = (a + (uu * wt).sum() / wt.sum() + 0.5, b + (vv * wt).sum() / wt.sum() + 0.5)
    return out
