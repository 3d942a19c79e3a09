"""YOLO pre- and post-processing as plain numpy functions, shared by every inference backend.

The torch model, ONNX Runtime, OpenCV DNN and TensorRT all take the same letterboxed input and produce the same
``(N, 5 + nc)`` decoded tensor (see :mod:`cropline.models.head`), so these functions are the one place where an
image becomes a network input and a network output becomes :class:`~cropline.detect.base.Detections`:

    letterbox → to_input_array → (any backend) → postprocess (decode + class-aware NMS + undo letterbox)

Frames: ``uv_px`` image pixels of the original image; ``*_input_px`` pixels of the letterboxed network input.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from cropline.detect.base import Detections

#: Grey that YOLOv5 pads with; the network was trained on it, so padding with anything else shifts scores.
PAD_VALUE = 114

NmsBackend = Literal["opencv", "torch"]


@dataclass(frozen=True)
class Letterbox:
    """A resized and padded image plus the transform back to the original.

    Attributes:
        image: ``(H_in, W_in, 3)`` uint8, same channel order as the input.
        scale: input pixels per original pixel (the same on both axes).
        pad_input_px: ``(2,)`` float64, ``(left, top)`` padding in input pixels.
        original_hw: ``(H, W)`` of the original image.
    """

    image: np.ndarray
    scale: float
    pad_input_px: np.ndarray
    original_hw: tuple[int, int]

    def to_original_xyxy(self, xyxy_input_px: np.ndarray) -> np.ndarray:
        """Map ``(N, 4)`` boxes from input pixels back to original pixels, clipped to the image."""
        pad = np.tile(self.pad_input_px, 2)
        xyxy = (np.asarray(xyxy_input_px, dtype=np.float64).reshape(-1, 4) - pad) / self.scale
        h, w = self.original_hw
        xyxy[:, [0, 2]] = xyxy[:, [0, 2]].clip(0, w)
        xyxy[:, [1, 3]] = xyxy[:, [1, 3]].clip(0, h)
        return xyxy


def letterbox(image: np.ndarray, new_hw: tuple[int, int] | int = 640, *, scale_up: bool = True,
              pad_value: int = PAD_VALUE) -> Letterbox:
    """Resize ``image`` (keeping its aspect ratio) to fit ``new_hw`` and pad the rest, centred.

    The output always has exactly ``new_hw`` (static shape, as the exported engines need). ``scale_up=False``
    never enlarges a small image (only pads it).
    """
    if isinstance(new_hw, int):
        new_hw = (new_hw, new_hw)
    h, w = image.shape[:2]
    scale = min(new_hw[0] / h, new_hw[1] / w)
    if not scale_up:
        scale = min(scale, 1.0)
    new_w, new_h = round(w * scale), round(h * scale)
    if (new_w, new_h) != (w, h):
        interp = cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA
        image = cv2.resize(image, (new_w, new_h), interpolation=interp)
    dw, dh = (new_hw[1] - new_w) / 2, (new_hw[0] - new_h) / 2
    top, left = round(dh - 0.1), round(dw - 0.1)
    bottom, right = new_hw[0] - new_h - top, new_hw[1] - new_w - left
    padded = cv2.copyMakeBorder(image, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(pad_value,) * 3)
    return Letterbox(padded, scale, np.array([left, top], dtype=np.float64), (h, w))


def to_input_array(letterboxed_bgr: np.ndarray) -> np.ndarray:
    """BGR uint8 ``(H, W, 3)`` → the network input: ``(1, 3, H, W)`` float32 RGB in ``[0, 1]``, contiguous."""
    rgb = letterboxed_bgr[:, :, ::-1].transpose(2, 0, 1)
    return np.ascontiguousarray(rgb, dtype=np.float32)[None] / 255.0


def cxcywh_to_xyxy(cxcywh: np.ndarray) -> np.ndarray:
    """``(N, 4)`` centre/size → corners, same units."""
    cxcywh = np.asarray(cxcywh, dtype=np.float64).reshape(-1, 4)
    half = cxcywh[:, 2:4] / 2
    return np.concatenate((cxcywh[:, :2] - half, cxcywh[:, :2] + half), axis=1)


def xyxy_to_cxcywh(xyxy: np.ndarray) -> np.ndarray:
    """``(N, 4)`` corners → centre/size, same units."""
    xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    return np.concatenate(((xyxy[:, :2] + xyxy[:, 2:]) / 2, xyxy[:, 2:] - xyxy[:, :2]), axis=1)


def decode_candidates(prediction: np.ndarray, conf_threshold: float, *, multi_label: bool = False,
                      classes: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn one image's ``(N, 5 + nc)`` head output into scored candidate boxes.

    Score = objectness × class probability. ``multi_label`` keeps every class above the threshold (a box can be
    a candidate for several classes, as in YOLOv5's mAP evaluation); otherwise only the best class.

    Returns ``(xyxy_input_px (M, 4) float64, score (M,) float64, class_id (M,) int64)``.
    """
    pred = np.asarray(prediction, dtype=np.float64)
    if pred.ndim != 2 or pred.shape[1] < 6:
        raise ValueError(f"decode_candidates: expected (N, 5 + nc) with nc >= 1, got shape {pred.shape}")
    pred = pred[pred[:, 4] > conf_threshold]
    scores = pred[:, 5:] * pred[:, 4:5]
    if multi_label:
        rows, cls = np.nonzero(scores > conf_threshold)
        score = scores[rows, cls]
    else:
        rows = np.arange(len(pred))
        cls = scores.argmax(axis=1) if len(pred) else np.zeros(0, dtype=np.int64)
        score = scores[rows, cls]
        keep = score > conf_threshold
        rows, cls, score = rows[keep], cls[keep], score[keep]
    if classes is not None:
        keep = np.isin(cls, classes)
        rows, cls, score = rows[keep], cls[keep], score[keep]
    return cxcywh_to_xyxy(pred[rows, :4]), score.astype(np.float64), cls.astype(np.int64)


def box_iou(a_xyxy: np.ndarray, b_xyxy: np.ndarray) -> np.ndarray:
    """Pairwise IoU, ``(N, 4)`` × ``(M, 4)`` → ``(N, M)``; empty boxes give 0."""
    a = np.asarray(a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b_xyxy, dtype=np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def _nms_opencv(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float) -> np.ndarray:
    xywh = np.column_stack((xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]))
    keep = cv2.dnn.NMSBoxesBatched(xywh.tolist(), score.tolist(), class_id.tolist(), 0.0, iou_threshold)
    return np.asarray(keep, dtype=np.int64).reshape(-1)


def _nms_torch(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float) -> np.ndarray:
    import torch

    boxes = torch.from_numpy(xyxy)
    # Class-aware in one pass: shift each class's boxes by a multiple of the data's own extent so that boxes of
    # different classes can never overlap (the extent comes from the boxes, not a fixed 'max_wh' constant).
    span = float(boxes.max() - boxes.min()) + 1.0 if len(boxes) else 1.0
    boxes = boxes - boxes.min() + torch.from_numpy(class_id).double()[:, None] * span
    order = torch.argsort(torch.from_numpy(score), descending=True, stable=True)
    boxes = boxes[order]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    lt = torch.maximum(boxes[:, None, :2], boxes[None, :, :2])
    rb = torch.minimum(boxes[:, None, 2:], boxes[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=2)
    iou = inter / (area[:, None] + area[None, :] - inter).clamp(min=1e-12)
    suppressed = torch.zeros(len(boxes), dtype=torch.bool)
    keep = []
    for i in range(len(boxes)):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] > iou_threshold
    return order[keep].numpy().astype(np.int64)


def nms(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float, *,
        max_det: int = 300, backend: NmsBackend = "opencv") -> np.ndarray:
    """Class-aware greedy non-maximum suppression.

    A box is dropped when a higher-scoring box *of the same class* overlaps it with IoU above
    ``iou_threshold``. Returns indices of kept boxes, highest score first, at most ``max_det`` of them. Both
    backends give the same result; ``"torch"`` builds an ``N × N`` IoU matrix (fine for the few thousand
    candidates a 640 px image gives at YOLO's thresholds), ``"opencv"`` calls ``cv2.dnn.NMSBoxesBatched``.
    """
    xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    score = np.asarray(score, dtype=np.float64).reshape(-1)
    class_id = np.asarray(class_id, dtype=np.int64).reshape(-1)
    if len(xyxy) == 0:
        return np.zeros(0, dtype=np.int64)
    if backend == "opencv":
        keep = _nms_opencv(xyxy, score, class_id, iou_threshold)
    elif backend == "torch":
        keep = _nms_torch(xyxy, score, class_id, iou_threshold)
    else:
        raise ValueError(f"nms: unknown backend {backend!r}; expected 'opencv' or 'torch'")
    keep = keep[np.argsort(-score[keep], kind="stable")]
    return keep[:max_det]


@dataclass(frozen=True)
class NmsConfig:
    """Post-processing thresholds.

    Attributes:
        conf_threshold: minimum objectness × class probability (0.25 for prediction, 0.001 for mAP).
        iou_threshold: NMS IoU above which the lower-scoring same-class box is dropped (0.45; 0.6 for mAP).
        max_det: at most this many boxes per image, best first.
        multi_label: allow several classes per box (used for mAP with ``nc > 1``).
        classes: keep only these class ids (``None``: all).
        backend: ``"opencv"`` or ``"torch"``.
    """

    conf_threshold: float = 0.25
    iou_threshold: float = 0.45
    max_det: int = 300
    multi_label: bool = False
    classes: tuple[int, ...] | None = None
    backend: NmsBackend = "opencv"


def postprocess_input_px(prediction: np.ndarray, config: NmsConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode + NMS for one image; boxes stay in input pixels. Returns ``(xyxy (K, 4), score (K,), class (K,))``."""
    xyxy, score, cls = decode_candidates(prediction, config.conf_threshold, multi_label=config.multi_label,
                                         classes=config.classes)
    keep = nms(xyxy, score, cls, config.iou_threshold, max_det=config.max_det, backend=config.backend)
    return xyxy[keep], score[keep], cls[keep]


def postprocess(prediction: np.ndarray, lb: Letterbox, config: NmsConfig,
                names: tuple[str, ...] = ("maize",)) -> Detections:
    """One image's ``(N, 5 + nc)`` (or ``(1, N, 5 + nc)``) head output → :class:`Detections` in original pixels."""
    prediction = np.asarray(prediction)
    if prediction.ndim == 3:
        if prediction.shape[0] != 1:
            raise ValueError(f"postprocess: one image at a time, got a batch of {prediction.shape[0]}")
        prediction = prediction[0]
    xyxy, score, cls = postprocess_input_px(prediction, config)
    return Detections(lb.to_original_xyxy(xyxy), score, cls, names)
