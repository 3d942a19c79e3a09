"""Boxes from per-plant point labels, by a stated rule.

Counting datasets such as maize_uav mark each seedling with one point. A detector needs boxes, so a rule has to
turn points into boxes, and every metric computed on such boxes inherits the rule. Three rules:

* ``fixed-px``: a square of ``size_px`` centred on the point. Honest, but too big for small plants and too small
  for large ones.
* ``fixed-mm``: the same with the side given on the ground, ``size_mm / gsd_mm_per_px`` pixels.
* ``exg`` (default): the plant's own extent. Vegetation is the excess-green index ``ExG = 2g − r − b`` of the
  chromatic coordinates above a threshold (Otsu's on the image, clamped to ``[exg_min, exg_max]`` because the
  soil dominates the histogram); each vegetation pixel belongs to its nearest point (a Voronoi cell, so two
  neighbouring seedlings do not merge) and must lie within ``search_radius_px`` of it; the box bounds the
  vegetation components that come within ``seed_radius_px`` of the point. A point with no vegetation nearby
  falls back to the ``fixed-px`` square, and is flagged, so that the fraction of fallbacks can be reported.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np

from cropline.datasets.boxes import ImageBoxes
from cropline.errors import ConfigError

METHODS = ("exg", "fixed-px", "fixed-mm")


@dataclass(frozen=True)
class PointBoxRule:
    """How a point becomes a box; see the module docstring for the meaning of each method.

    Attributes:
        method: ``"exg"``, ``"fixed-px"`` or ``"fixed-mm"``.
        size_px: side of the square for ``fixed-px``, and the fallback for ``exg``, pixels.
        size_mm: side of the square for ``fixed-mm``, millimetres on the ground.
        gsd_mm_per_px: ground sampling distance for ``fixed-mm``, millimetres per pixel.
        search_radius_px: ``exg``: vegetation farther than this from the point (Chebyshev distance) is ignored.
        seed_radius_px: ``exg``: a vegetation component belongs to the plant if it comes this close to the point.
        exg_threshold: ``exg``: fixed ExG threshold; ``None`` for Otsu's threshold clamped to the range below.
        exg_min, exg_max: ``exg``: clamp for Otsu's threshold (ExG units, −1 … 2).
        min_size_px: ``exg``: boxes are grown symmetrically to at least this side, pixels.
        pad_px: ``exg``: margin added on every side of the vegetation extent, pixels.
        class_id: class given to every box.
    """

    method: str = "exg"
    size_px: float = 32.0
    size_mm: float = 100.0
    gsd_mm_per_px: float | None = None
    search_radius_px: float = 32.0
    seed_radius_px: float = 4.0
    exg_threshold: float | None = None
    exg_min: float = 0.05
    exg_max: float = 0.20
    min_size_px: float = 6.0
    pad_px: float = 1.0
    class_id: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"unknown method {self.method!r}; expected one of {list(METHODS)}", field="method")
        if self.method == "fixed-mm" and not (self.gsd_mm_per_px and self.gsd_mm_per_px > 0):
            raise ConfigError("fixed-mm needs a positive ground sampling distance", field="gsd_mm_per_px",
                              hint="e.g. 3.3 mm/px for a Phantom 4 Pro at 12 m")
        for name in ("size_px", "search_radius_px", "min_size_px"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"must be positive, got {getattr(self, name)}", field=name)

    @classmethod
    def from_dict(cls, data: dict | None) -> PointBoxRule:
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown keys {unknown}; expected some of {sorted(known)}", field="points_to_boxes")
        return cls(**data)

    def describe(self) -> str:
        """One line that says how the boxes were made, for reports and dataset YAML comments."""
        if self.method == "fixed-px":
            return f"fixed {self.size_px:g} px square centred on each point"
        if self.method == "fixed-mm":
            return (f"fixed {self.size_mm:g} mm square at {self.gsd_mm_per_px:g} mm/px "
                    f"({self.size_mm / self.gsd_mm_per_px:.1f} px) centred on each point")
        threshold = f"{self.exg_threshold:g}" if self.exg_threshold is not None else (
            f"Otsu clamped to [{self.exg_min:g}, {self.exg_max:g}]")
        return (f"ExG vegetation extent (threshold {threshold}) within {self.search_radius_px:g} px and the point's "
                f"Voronoi cell, +{self.pad_px:g} px, min {self.min_size_px:g} px; fallback {self.size_px:g} px square")


@dataclass(frozen=True)
class PointBoxes:
    """Boxes made from points.

    Attributes:
        boxes: one box per input point, in the input order, clipped to the image.
        estimated: shape ``(N,)`` bool; ``True`` where the ``exg`` rule found the plant, ``False`` where a fixed
            square was used (every point for the fixed rules).
    """

    boxes: ImageBoxes
    estimated: np.ndarray


def excess_green(image_bgr: np.ndarray) -> np.ndarray:
    """``ExG = 2g − r − b`` on chromatic coordinates; ``(H, W, 3)`` uint8 BGR → ``(H, W)`` float32 in ``[−1, 2]``."""
    img = image_bgr.astype(np.float32)
    total = img.sum(axis=2) + 1e-6
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    return (2 * g - r - b) / total


def vegetation_mask(image_bgr: np.ndarray, rule: PointBoxRule) -> np.ndarray:
    """Vegetation pixels by the rule's ExG threshold, shape ``(H, W)`` bool, lightly closed to join leaf pieces."""
    exg = excess_green(image_bgr)
    if rule.exg_threshold is not None:
        threshold = rule.exg_threshold
    else:
        exg_u8 = np.clip((exg + 1.0) * 127.5, 0, 255).astype(np.uint8)  # ExG −1 … 1 → 0 … 255 for Otsu
        otsu, _ = cv2.threshold(exg_u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        threshold = float(np.clip(otsu / 127.5 - 1.0, rule.exg_min, rule.exg_max))
    mask = (exg > threshold).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    return mask.astype(bool)


def boxes_from_points(uv_px: np.ndarray, image_wh_px: tuple[int, int], rule: PointBoxRule,
                      image_bgr: np.ndarray | None = None) -> PointBoxes:
    """One box per point by ``rule``.

    Args:
        uv_px: shape ``(N, 2)`` plant points in image pixels (inside the image).
        image_wh_px: ``(width, height)`` of the image.
        rule: the box rule.
        image_bgr: shape ``(H, W, 3)`` uint8; needed by the ``exg`` rule only.
    """
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    width, height = image_wh_px
    if rule.method == "exg":
        if image_bgr is None:
            raise ValueError("the exg rule needs the image")
        xyxy, estimated = _exg_boxes(uv, image_bgr, rule)
    else:
        side = rule.size_px if rule.method == "fixed-px" else rule.size_mm / float(rule.gsd_mm_per_px)
        xyxy = np.column_stack((uv - side / 2, uv + side / 2))
        estimated = np.zeros(len(uv), dtype=bool)
    xyxy = np.clip(xyxy, 0.0, np.array([width, height, width, height], dtype=np.float64))
    cls = np.full(len(uv), rule.class_id, dtype=np.int64)
    return PointBoxes(ImageBoxes(xyxy, cls, (width, height)), estimated)


def _exg_boxes(uv: np.ndarray, image_bgr: np.ndarray, rule: PointBoxRule) -> tuple[np.ndarray, np.ndarray]:
    height, width = image_bgr.shape[:2]
    xyxy = np.column_stack((uv - rule.size_px / 2, uv + rule.size_px / 2))
    estimated = np.zeros(len(uv), dtype=bool)
    if len(uv) == 0:
        return xyxy, estimated
    veg = vegetation_mask(image_bgr, rule)
    _, components = cv2.connectedComponents(veg.astype(np.uint8), connectivity=8)
    pix = np.clip(np.floor(uv).astype(np.int64), 0, [width - 1, height - 1])
    seeds = np.full((height, width), 255, np.uint8)
    seeds[pix[:, 1], pix[:, 0]] = 0
    _, nearest = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    point_label = nearest[pix[:, 1], pix[:, 0]]
    radius = int(np.ceil(rule.search_radius_px))
    seed_r = rule.seed_radius_px
    for i, (u, v) in enumerate(pix):
        x0, x1 = max(u - radius, 0), min(u + radius + 1, width)
        y0, y1 = max(v - radius, 0), min(v + radius + 1, height)
        comp = components[y0:y1, x0:x1]
        mine = (nearest[y0:y1, x0:x1] == point_label[i]) & (comp > 0)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        near_seed = mine & ((xx - uv[i, 0]) ** 2 + (yy - uv[i, 1]) ** 2 <= seed_r ** 2)
        ids = np.unique(comp[near_seed])
        if len(ids) == 0:
            continue
        plant = mine & np.isin(comp, ids)
        ys, xs = np.nonzero(plant)
        box = np.array([xs.min() + x0, ys.min() + y0, xs.max() + x0 + 1, ys.max() + y0 + 1], dtype=np.float64)
        box[:2] = np.minimum(box[:2], uv[i]) - rule.pad_px  # the box always contains its point
        box[2:] = np.maximum(box[2:], uv[i]) + rule.pad_px
        grow = np.clip(rule.min_size_px - (box[2:] - box[:2]), 0, None) / 2
        box[:2] -= grow
        box[2:] += grow
        xyxy[i] = box
        estimated[i] = True
    return xyxy, estimated
