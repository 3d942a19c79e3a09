"""YOLOv5's training loss: CIoU box regression + BCE objectness (IoU-valued targets) + BCE classification.

``total = (box_gain · L_box + obj_gain · Σ_l balance_l · L_obj,l + cls_gain · L_cls) · batch_size``, the gains
scaled to the number of classes, levels and image size as YOLOv5 does (:meth:`LossConfig.scaled`). The
objectness target of a positive is its CIoU with the box (clamped at 0), so that confidence ranks localisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F

from cropline.engine.assign import assign_targets

#: Image size the YOLOv5 gains were tuned at; the objectness gain scales with (img_size / this)².
REFERENCE_IMG_SIZE = 640
#: Number of classes and levels the YOLOv5 gains were tuned for (COCO, 3 levels).
REFERENCE_NUM_CLASSES = 80
REFERENCE_NUM_LEVELS = 3


@dataclass(frozen=True)
class LossConfig:
    """Loss weights (YOLOv5 ``hyp.scratch-low``), unscaled.

    Attributes:
        box_gain, obj_gain, cls_gain: weights of the three terms at 80 classes, 3 levels, 640 px.
        level_balance: objectness weight per level P3, P4, P5 (more small-object cells → higher weight).
        anchor_threshold: box/anchor size ratio limit for assignment.
        label_smoothing: BCE class targets become ``1 − ε/2`` and ``ε/2``.
    """

    box_gain: float = 0.05
    obj_gain: float = 1.0
    cls_gain: float = 0.5
    level_balance: tuple[float, ...] = (4.0, 1.0, 0.4)
    anchor_threshold: float = 4.0
    label_smoothing: float = 0.0

    def scaled(self, num_classes: int, num_levels: int, img_size: int) -> LossConfig:
        """The gains as YOLOv5 applies them for another class count, level count and image size."""
        per_level = REFERENCE_NUM_LEVELS / num_levels
        return replace(self, box_gain=self.box_gain * per_level,
                       cls_gain=self.cls_gain * num_classes / REFERENCE_NUM_CLASSES * per_level,
                       obj_gain=self.obj_gain * (img_size / REFERENCE_IMG_SIZE) ** 2 * per_level)


def bbox_ciou(box1_cxcywh: torch.Tensor, box2_cxcywh: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU (Zheng et al. 2020) of paired ``(N, 4)`` boxes → ``(N,)``: IoU − ρ²/c² − αv."""
    (x1, y1, w1, h1), (x2, y2, w2, h2) = box1_cxcywh.unbind(-1), box2_cxcywh.unbind(-1)
    b1x1, b1x2, b1y1, b1y2 = x1 - w1 / 2, x1 + w1 / 2, y1 - h1 / 2, y1 + h1 / 2
    b2x1, b2x2, b2y1, b2y2 = x2 - w2 / 2, x2 + w2 / 2, y2 - h2 / 2, y2 + h2 / 2
    inter = (torch.minimum(b1x2, b2x2) - torch.maximum(b1x1, b2x1)).clamp(0) * \
            (torch.minimum(b1y2, b2y2) - torch.maximum(b1y1, b2y1)).clamp(0)
    union = w1 * h1 + w2 * h2 - inter + eps
    iou = inter / union
    cw = torch.maximum(b1x2, b2x2) - torch.minimum(b1x1, b2x1)
    ch = torch.maximum(b1y2, b2y2) - torch.minimum(b1y1, b2y1)
    c2 = cw**2 + ch**2 + eps
    rho2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
    v = (4 / math.pi**2) * (torch.atan(w2 / (h2 + eps)) - torch.atan(w1 / (h1 + eps))) ** 2
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (rho2 / c2 + v * alpha)


@dataclass(frozen=True)
class LossItems:
    """Detached per-term losses (already weighted), for logging."""

    box: float
    obj: float
    cls: float

    @property
    def total(self) -> float:
        return self.box + self.obj + self.cls


class YoloLoss:
    """Callable loss for a :class:`~cropline.models.yolo.YoloV5` in training mode.

    Args:
        anchors_px: ``(levels, na, 2)`` anchors in input pixels (the model's ``detect.anchors_px``).
        strides: per-level strides.
        num_classes: classes.
        config: gains, *already* :meth:`LossConfig.scaled`.
    """

    def __init__(self, anchors_px: torch.Tensor, strides: tuple[int, ...], num_classes: int,
                 config: LossConfig) -> None:
        if len(config.level_balance) != len(strides):
            raise ValueError(f"YoloLoss: {len(config.level_balance)} level balances for {len(strides)} levels")
        self.anchors_cells = [anchors_px[i] / s for i, s in enumerate(strides)]
        self.num_classes = num_classes
        self.config = config
        self.cls_pos = 1.0 - 0.5 * config.label_smoothing
        self.cls_neg = 0.5 * config.label_smoothing

    def __call__(self, predictions: list[torch.Tensor], targets: torch.Tensor) -> tuple[torch.Tensor, LossItems]:
        """``predictions``: raw ``(B, na, ny, nx, 5 + nc)`` per level; ``targets``: ``(M, 6)`` normalised."""
        device = predictions[0].device
        anchors = [a.to(device) for a in self.anchors_cells]
        assigned = assign_targets(targets.to(device), anchors, [tuple(p.shape[2:4]) for p in predictions],
                                  self.config.anchor_threshold)
        l_box = torch.zeros((), device=device)
        l_obj = torch.zeros((), device=device)
        l_cls = torch.zeros((), device=device)
        for p, t, balance in zip(predictions, assigned, self.config.level_balance, strict=True):
            p = p.float()
            obj_target = torch.zeros(p.shape[:4], dtype=p.dtype, device=device)
            if len(t.image):
                pxy, pwh, _, pcls = p[t.image, t.anchor, t.cell_y, t.cell_x].split((2, 2, 1, self.num_classes), 1)
                pbox = torch.cat((pxy.sigmoid() * 2 - 0.5, (pwh.sigmoid() * 2) ** 2 * t.anchor_wh), dim=1)
                ciou = bbox_ciou(pbox, t.box)
                l_box = l_box + (1.0 - ciou).mean()
                obj_target = obj_target.index_put((t.image, t.anchor, t.cell_y, t.cell_x),
                                                  ciou.detach().clamp(0).to(p.dtype))
                if self.num_classes > 1:
                    cls_target = torch.full_like(pcls, self.cls_neg)
                    cls_target[torch.arange(len(t.class_id), device=device), t.class_id] = self.cls_pos
                    l_cls = l_cls + F.binary_cross_entropy_with_logits(pcls, cls_target)
            l_obj = l_obj + F.binary_cross_entropy_with_logits(p[..., 4], obj_target) * balance
        l_box = l_box * self.config.box_gain
        l_obj = l_obj * self.config.obj_gain
        l_cls = l_cls * self.config.cls_gain
        batch_size = predictions[0].shape[0]
        items = LossItems(float(l_box.detach()), float(l_obj.detach()), float(l_cls.detach()))
        return (l_box + l_obj + l_cls) * batch_size, items
