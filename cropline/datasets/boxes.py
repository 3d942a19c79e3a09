"""Labelled boxes of one image, in pixels, and the box-format conversions between label formats.

Frame and units everywhere: image pixels, origin at the top-left *corner* of the top-left pixel, ``u`` right,
``v`` down (the frame of :class:`cropline.detect.base.Detections`). A box covering exactly the pixel columns
``0..9`` has ``u1 = 0`` and ``u2 = 10``. YOLO's normalised ``(cx, cy, w, h)`` and LabelImg's VOC corners are
both read into this frame, so conversion between them is exact up to the text rounding of each format.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImageBoxes:
    """The ground-truth boxes of one image.

    Attributes:
        xyxy_px: shape ``(N, 4)`` float64, ``(u1, v1, u2, v2)`` corners in image pixels (see module docstring).
        class_id: shape ``(N,)`` int64, index into the dataset's class names.
        image_wh_px: ``(width, height)`` of the image the boxes belong to, pixels, after EXIF orientation.
    """

    xyxy_px: np.ndarray
    class_id: np.ndarray
    image_wh_px: tuple[int, int]

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy_px, dtype=np.float64)
        xyxy = xyxy.reshape(-1, 4) if xyxy.size else np.zeros((0, 4))
        cls = np.asarray(self.class_id, dtype=np.int64).reshape(-1)
        if cls.shape != (len(xyxy),):
            raise ValueError(f"ImageBoxes: xyxy_px has {len(xyxy)} rows but class_id has shape {cls.shape}")
        width, height = (int(v) for v in self.image_wh_px)
        if width <= 0 or height <= 0:
            raise ValueError(f"ImageBoxes: image_wh_px must be positive, got {self.image_wh_px}")
        object.__setattr__(self, "xyxy_px", xyxy)
        object.__setattr__(self, "class_id", cls)
        object.__setattr__(self, "image_wh_px", (width, height))

    @classmethod
    def empty(cls, image_wh_px: tuple[int, int]) -> ImageBoxes:
        return cls(np.zeros((0, 4)), np.zeros(0, dtype=np.int64), image_wh_px)

    def __len__(self) -> int:
        return len(self.xyxy_px)

    def __getitem__(self, index) -> ImageBoxes:
        """Select boxes by a boolean mask or an index array; returns a new :class:`ImageBoxes`."""
        index = np.asarray(index)
        if index.dtype != bool:
            index = np.atleast_1d(index).astype(np.int64)
        return ImageBoxes(self.xyxy_px[index], self.class_id[index], self.image_wh_px)

    @property
    def wh_px(self) -> np.ndarray:
        """Box widths and heights, shape ``(N, 2)``, pixels."""
        return self.xyxy_px[:, 2:] - self.xyxy_px[:, :2]

    @property
    def area_px2(self) -> np.ndarray:
        wh = self.wh_px
        return wh[:, 0] * wh[:, 1]


def xyxy_px_to_xywhn(xyxy_px: np.ndarray, image_wh_px: tuple[int, int]) -> np.ndarray:
    """Corners in pixels ``(N, 4)`` → YOLO's normalised centre and size ``(N, 4)`` in ``[0, 1]`` of the image."""
    xyxy = np.asarray(xyxy_px, dtype=np.float64).reshape(-1, 4)
    width, height = image_wh_px
    scale = np.array([width, height, width, height], dtype=np.float64)
    centre = (xyxy[:, :2] + xyxy[:, 2:]) / 2
    size = xyxy[:, 2:] - xyxy[:, :2]
    return np.column_stack((centre, size)) / scale


def xywhn_to_xyxy_px(xywhn: np.ndarray, image_wh_px: tuple[int, int]) -> np.ndarray:
    """YOLO's normalised ``(cx, cy, w, h)`` ``(N, 4)`` → corners in pixels ``(N, 4)``."""
    xywh = np.asarray(xywhn, dtype=np.float64).reshape(-1, 4)
    width, height = image_wh_px
    scale = np.array([width, height, width, height], dtype=np.float64)
    xywh = xywh * scale
    half = xywh[:, 2:] / 2
    return np.column_stack((xywh[:, :2] - half, xywh[:, :2] + half))


def iou_xyxy(a_px: np.ndarray, b_px: np.ndarray) -> np.ndarray:
    """Pairwise intersection over union of boxes ``a (N, 4)`` and ``b (M, 4)``; shape ``(N, M)`` in ``[0, 1]``."""
    inter = intersection_area_xyxy(a_px, b_px)
    area_a = _area(a_px)[:, None]
    area_b = _area(b_px)[None, :]
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def ios_xyxy(a_px: np.ndarray, b_px: np.ndarray) -> np.ndarray:
    """Pairwise intersection over the *smaller* box's area, ``(N, M)`` in ``[0, 1]``.

    1.0 when one box lies inside the other: the measure that finds a clipped copy of a box inside the whole box.
    """
    inter = intersection_area_xyxy(a_px, b_px)
    smaller = np.minimum(_area(a_px)[:, None], _area(b_px)[None, :])
    return np.where(smaller > 0, inter / np.where(smaller > 0, smaller, 1.0), 0.0)


def intersection_area_xyxy(a_px: np.ndarray, b_px: np.ndarray) -> np.ndarray:
    """Pairwise intersection areas of ``a (N, 4)`` and ``b (M, 4)``, shape ``(N, M)``, pixels²."""
    a = np.asarray(a_px, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b_px, dtype=np.float64).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(hi - lo, 0.0, None)
    return wh[..., 0] * wh[..., 1]


def _area(xyxy_px: np.ndarray) -> np.ndarray:
    xyxy = np.asarray(xyxy_px, dtype=np.float64).reshape(-1, 4)
    return np.clip(xyxy[:, 2] - xyxy[:, 0], 0, None) * np.clip(xyxy[:, 3] - xyxy[:, 1], 0, None)
