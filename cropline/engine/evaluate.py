"""Detector evaluation: COCO-style mAP, precision/recall, PR curves, and counting metrics for point labels.

* **mAP** (:class:`DetectionEvaluator`): detections are matched to ground truth per image and class, greedily
  in descending confidence, each to the unmatched box of highest IoU ≥ the threshold (COCO's rule), at the ten
  IoU thresholds 0.50:0.05:0.95. AP is COCO's 101-point interpolation: the mean over recall levels
  ``r ∈ {0, 0.01, …, 1}`` of the highest precision at recall ≥ ``r`` (0 where ``r`` is never reached).
  mAP@0.5 and mAP@0.5:0.95 average over classes that have ground truth. Range ``[0, 1]``; perfect is 1.
* **P, R**: at IoU 0.5 and the (highest) confidence threshold that maximises the class-mean F1 (YOLOv5's
  reporting, with exact step-function P and R instead of YOLOv5's interpolated ones).
* **Counting** (:class:`CountEvaluator`): for images with one point per plant, the detection count (confidence ≥
  ``count_conf``, after prediction-time NMS) against the point count: MAE and RMSE in plants per image; and
  point hits — a detection is a hit when it contains an unmatched point (greedy by confidence, the point
  nearest the box centre first), so hit precision = hits / detections and hit recall = matched points / points.

Every evaluator has the same surface: ``reset()``, ``process(...)`` per image, ``evaluate()`` → a frozen result.
Boxes are ``xyxy`` in any pixel frame shared by predictions and ground truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.detect.nms import box_iou
from cropline.fileio import atomic_path

#: COCO's IoU thresholds 0.50, 0.55, …, 0.95.
IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
#: COCO's recall levels for 101-point interpolation.
RECALL_LEVELS = np.linspace(0.0, 1.0, 101)
#: Confidence grid on which P, R and F1 curves are sampled.
CONFIDENCE_GRID = np.linspace(0.0, 1.0, 1001)


def match_detections(pred_xyxy: np.ndarray, pred_conf: np.ndarray, pred_cls: np.ndarray, gt_xyxy: np.ndarray,
                     gt_cls: np.ndarray, iou_thresholds: np.ndarray = IOU_THRESHOLDS) -> np.ndarray:
    """COCO matching for one image: ``(N_pred, T)`` bool, True where a detection is a true positive."""
    pred_xyxy = np.asarray(pred_xyxy, dtype=np.float64).reshape(-1, 4)
    gt_xyxy = np.asarray(gt_xyxy, dtype=np.float64).reshape(-1, 4)
    n_pred, n_thr = len(pred_xyxy), len(iou_thresholds)
    correct = np.zeros((n_pred, n_thr), dtype=bool)
    if n_pred == 0 or len(gt_xyxy) == 0:
        return correct
    iou = box_iou(pred_xyxy, gt_xyxy)
    iou[np.asarray(pred_cls)[:, None] != np.asarray(gt_cls)[None, :]] = -1.0  # other classes never match
    matched = np.zeros((n_thr, len(gt_xyxy)), dtype=bool)
    thresholds = np.asarray(iou_thresholds)[:, None]
    for d in np.argsort(-np.asarray(pred_conf), kind="stable"):
        candidates = np.where((iou[d][None, :] >= thresholds) & ~matched, iou[d][None, :], -np.inf)
        best = candidates.argmax(axis=1)
        ok = np.isfinite(candidates[np.arange(n_thr), best])
        correct[d] = ok
        matched[np.arange(n_thr)[ok], best[ok]] = True
    return correct


def average_precision_101(recall: np.ndarray, precision: np.ndarray) -> float:
    """COCO 101-point AP from a PR curve sampled at decreasing confidence (recall non-decreasing)."""
    recall = np.asarray(recall, dtype=np.float64)
    if len(recall) == 0:
        return 0.0
    envelope = np.maximum.accumulate(np.asarray(precision, dtype=np.float64)[::-1])[::-1]
    idx = np.searchsorted(recall, RECALL_LEVELS, side="left")
    sampled = np.where(idx < len(recall), envelope[np.minimum(idx, len(recall) - 1)], 0.0)
    return float(sampled.mean())


@dataclass(frozen=True)
class DetectionMetrics:
    """mAP and P/R over a dataset.

    Attributes:
        precision, recall: at IoU 0.5 and the confidence ``best_conf`` that maximises the mean F1.
        map50, map50_95: mean AP over classes with ground truth.
        ap: ``(C, 10)`` AP per class and IoU threshold (NaN for classes without ground truth).
        pr_precision: ``(C, 101)`` interpolated precision at :data:`RECALL_LEVELS`, IoU 0.5.
        f1_curve: ``(C, len(CONFIDENCE_GRID))`` F1 against confidence, IoU 0.5.
        num_images, num_targets: ``num_targets`` ``(C,)`` ground-truth boxes per class.
        names: class names.
    """

    precision: float
    recall: float
    map50: float
    map50_95: float
    best_conf: float
    ap: np.ndarray
    pr_precision: np.ndarray
    f1_curve: np.ndarray
    num_images: int
    num_targets: np.ndarray
    names: tuple[str, ...]

    def as_dict(self) -> dict[str, float]:
        return {"precision": self.precision, "recall": self.recall, "mAP50": self.map50,
                "mAP50-95": self.map50_95}

    @property
    def fitness(self) -> float:
        """YOLOv5's model-selection score: ``0.1·mAP@0.5 + 0.9·mAP@0.5:0.95``."""
        return 0.1 * self.map50 + 0.9 * self.map50_95


class DetectionEvaluator:
    """Accumulates matches image by image; :meth:`evaluate` gives :class:`DetectionMetrics`."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = tuple(names)
        self.reset()

    def reset(self) -> None:
        self._correct: list[np.ndarray] = []
        self._conf: list[np.ndarray] = []
        self._pred_cls: list[np.ndarray] = []
        self._gt_cls: list[np.ndarray] = []
        self._images = 0

    def process(self, pred_xyxy: np.ndarray, pred_conf: np.ndarray, pred_cls: np.ndarray, gt_xyxy: np.ndarray,
                gt_cls: np.ndarray) -> None:
        self._correct.append(match_detections(pred_xyxy, pred_conf, pred_cls, gt_xyxy, gt_cls))
        self._conf.append(np.asarray(pred_conf, dtype=np.float64).reshape(-1))
        self._pred_cls.append(np.asarray(pred_cls, dtype=np.int64).reshape(-1))
        self._gt_cls.append(np.asarray(gt_cls, dtype=np.int64).reshape(-1))
        self._images += 1

    def evaluate(self) -> DetectionMetrics:
        nc = len(self.names)
        correct = np.concatenate(self._correct) if self._correct else np.zeros((0, len(IOU_THRESHOLDS)), bool)
        conf = np.concatenate(self._conf) if self._conf else np.zeros(0)
        pred_cls = np.concatenate(self._pred_cls) if self._pred_cls else np.zeros(0, np.int64)
        gt_cls = np.concatenate(self._gt_cls) if self._gt_cls else np.zeros(0, np.int64)
        num_targets = np.bincount(gt_cls, minlength=nc)[:nc]
        ap = np.full((nc, len(IOU_THRESHOLDS)), np.nan)
        pr = np.zeros((nc, len(RECALL_LEVELS)))
        p_curve = np.zeros((nc, len(CONFIDENCE_GRID)))
        r_curve = np.zeros((nc, len(CONFIDENCE_GRID)))
        order = np.argsort(-conf, kind="stable")
        correct, conf, pred_cls = correct[order], conf[order], pred_cls[order]
        for c in range(nc):
            n_gt = int(num_targets[c])
            if n_gt == 0:
                continue
            mine = pred_cls == c
            tp = np.cumsum(correct[mine], axis=0)
            fp = np.cumsum(~correct[mine], axis=0)
            recall = tp / n_gt
            precision = tp / np.maximum(tp + fp, 1)
            ap[c] = [average_precision_101(recall[:, t], precision[:, t]) for t in range(len(IOU_THRESHOLDS))]
            if mine.any():
                envelope = np.maximum.accumulate(precision[::-1, 0])[::-1]
                idx = np.searchsorted(recall[:, 0], RECALL_LEVELS, side="left")
                pr[c] = np.where(idx < len(envelope), envelope[np.minimum(idx, len(envelope) - 1)], 0.0)
                # P and R of the detections with confidence >= each grid value (exact step functions).
                kept = np.searchsorted(-conf[mine], -CONFIDENCE_GRID, side="right")
                some = kept > 0
                r_curve[c, some] = recall[kept[some] - 1, 0]
                p_curve[c, some] = precision[kept[some] - 1, 0]
        has_gt = num_targets > 0
        f1 = 2 * p_curve * r_curve / np.maximum(p_curve + r_curve, 1e-16)
        if has_gt.any():
            mean_f1 = f1[has_gt].mean(axis=0)
            best = int(len(mean_f1) - 1 - mean_f1[::-1].argmax())  # the highest confidence with the best F1
            precision_at, recall_at = float(p_curve[has_gt, best].mean()), float(r_curve[has_gt, best].mean())
            map50, map50_95 = float(np.nanmean(ap[has_gt, 0])), float(np.nanmean(ap[has_gt]))
        else:
            best, precision_at, recall_at, map50, map50_95 = 0, 0.0, 0.0, 0.0, 0.0
        return DetectionMetrics(precision_at, recall_at, map50, map50_95, float(CONFIDENCE_GRID[best]), ap, pr, f1,
                                self._images, num_targets, self.names)


# ------------------------------------------------------------------------------------------------- counting
def match_points(pred_xyxy: np.ndarray, pred_conf: np.ndarray, points_uv_px: np.ndarray) -> np.ndarray:
    """Point hits for one image: ``(N_pred,)`` int64, the index of the point each detection matched, or −1.

    Greedy in descending confidence; a detection takes the unmatched point inside it (edges included) nearest
    its centre.
    """
    pred_xyxy = np.asarray(pred_xyxy, dtype=np.float64).reshape(-1, 4)
    points = np.asarray(points_uv_px, dtype=np.float64).reshape(-1, 2)
    match = np.full(len(pred_xyxy), -1, dtype=np.int64)
    if len(pred_xyxy) == 0 or len(points) == 0:
        return match
    inside = ((points[None, :, 0] >= pred_xyxy[:, None, 0]) & (points[None, :, 0] <= pred_xyxy[:, None, 2])
              & (points[None, :, 1] >= pred_xyxy[:, None, 1]) & (points[None, :, 1] <= pred_xyxy[:, None, 3]))
    centres = (pred_xyxy[:, :2] + pred_xyxy[:, 2:]) / 2
    dist = np.linalg.norm(centres[:, None, :] - points[None, :, :], axis=2)
    taken = np.zeros(len(points), dtype=bool)
    for d in np.argsort(-np.asarray(pred_conf), kind="stable"):
        options = np.where(inside[d] & ~taken, dist[d], np.inf)
        j = int(options.argmin())
        if np.isfinite(options[j]):
            match[d], taken[j] = j, True
    return match


@dataclass(frozen=True)
class CountMetrics:
    """Counting quality over images that have point labels.

    Attributes:
        mae, rmse: count error, plants per image (``|predicted − true|``).
        bias: mean ``predicted − true`` (negative: under-counting).
        hit_precision, hit_recall: point-hit precision and recall (module docstring), in ``[0, 1]``.
        true_counts, predicted_counts: ``(N,)`` per image, in :attr:`keys` order.
        keys: an identifier per image.
    """

    mae: float
    rmse: float
    bias: float
    hit_precision: float
    hit_recall: float
    true_counts: np.ndarray
    predicted_counts: np.ndarray
    keys: tuple[str, ...]

    def as_dict(self) -> dict[str, float]:
        return {"count_mae": self.mae, "count_rmse": self.rmse, "count_bias": self.bias,
                "hit_precision": self.hit_precision, "hit_recall": self.hit_recall}


def count_errors(true_counts: Iterable[float], predicted_counts: Iterable[float]) -> tuple[float, float, float]:
    """``(MAE, RMSE, bias)`` of predicted against true counts."""
    t = np.asarray(list(true_counts), dtype=np.float64)
    p = np.asarray(list(predicted_counts), dtype=np.float64)
    if len(t) == 0:
        return float("nan"), float("nan"), float("nan")
    err = p - t
    return float(np.abs(err).mean()), float(np.sqrt((err**2).mean())), float(err.mean())


class CountEvaluator:
    """Accumulates per-image counts and point hits; detections below ``count_conf`` are ignored."""

    def __init__(self, count_conf: float = 0.25) -> None:
        self.count_conf = count_conf
        self.reset()

    def reset(self) -> None:
        self._keys: list[str] = []
        self._true: list[int] = []
        self._pred: list[int] = []
        self._hits = 0
        self._detections = 0

    def process(self, key: str, pred_xyxy: np.ndarray, pred_conf: np.ndarray, points_uv_px: np.ndarray) -> None:
        keep = np.asarray(pred_conf) >= self.count_conf
        xyxy, conf = np.asarray(pred_xyxy).reshape(-1, 4)[keep], np.asarray(pred_conf)[keep]
        match = match_points(xyxy, conf, points_uv_px)
        self._keys.append(key)
        self._true.append(len(np.asarray(points_uv_px).reshape(-1, 2)))
        self._pred.append(len(xyxy))
        self._hits += int((match >= 0).sum())
        self._detections += len(xyxy)

    def evaluate(self) -> CountMetrics:
        mae, rmse, bias = count_errors(self._true, self._pred)
        n_points = sum(self._true)
        return CountMetrics(mae, rmse, bias, self._hits / max(self._detections, 1), self._hits / max(n_points, 1),
                            np.asarray(self._true, dtype=np.int64), np.asarray(self._pred, dtype=np.int64),
                            tuple(self._keys))


# ---------------------------------------------------------------------------------------------------- plots
def plot_pr_curve(metrics: DetectionMetrics, path: str | Path) -> Path:
    """Write the precision–recall curve (IoU 0.5) of every class with ground truth as a PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    for c, name in enumerate(metrics.names):
        if metrics.num_targets[c] > 0:
            ax.plot(RECALL_LEVELS, metrics.pr_precision[c], lw=1.5, label=f"{name} AP50 {metrics.ap[c, 0]:.3f}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02),
           title=f"PR curve, IoU 0.5: mAP@0.5 {metrics.map50:.3f}, mAP@0.5:0.95 {metrics.map50_95:.3f}")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return Path(path)


def plot_f1_curve(metrics: DetectionMetrics, path: str | Path) -> Path:
    """F1 (IoU 0.5) against the confidence threshold, per class, with the best threshold marked; atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    for c, name in enumerate(metrics.names):
        if metrics.num_targets[c] > 0:
            ax.plot(CONFIDENCE_GRID, metrics.f1_curve[c], lw=1.5, label=name)
    ax.axvline(metrics.best_conf, color="0.4", ls="--", lw=1,
               label=f"best mean F1 at conf {metrics.best_conf:.3f} (P {metrics.precision:.3f}, "
                     f"R {metrics.recall:.3f})")
    ax.set(xlabel="confidence threshold", ylabel="F1", xlim=(0, 1), ylim=(0, 1.02), title="F1 curve, IoU 0.5")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return Path(path)


# ------------------------------------------------------------------------------------------- running a model
@dataclass(frozen=True)
class ValResult:
    """What :func:`validate` measured.

    Attributes:
        detection: mAP, P, R.
        counting: count and point-hit metrics, ``None`` when no image of the split has a point file.
        seconds: wall time of the pass (inference + NMS + matching).
    """

    detection: DetectionMetrics
    counting: CountMetrics | None
    seconds: float

    def as_dict(self) -> dict[str, float]:
        out = dict(self.detection.as_dict())
        if self.counting is not None:
            out.update(self.counting.as_dict())
        return out


def validate(model, loader, names: tuple[str, ...], nms, *, device="cpu", count_nms=None,
             progress: bool = False, desc: str = "val") -> ValResult:
    """Run ``model`` (eval mode, decoded output) over a validation ``loader`` of :class:`~.data.Batch` es.

    ``nms`` is the :class:`~cropline.detect.nms.NmsConfig` for mAP (conf 0.001, IoU 0.6, as YOLOv5's val).
    Detections are matched to the labels in the letterboxed frame (IoU is unchanged by the letterbox's uniform
    scale and shift). Where an image has a point file (:func:`cropline.datasets.formats.points_path_for_image`),
    the detections *a deployed detector would report* — post-processed with ``count_nms`` (default: the
    prediction thresholds, conf 0.25, IoU 0.45) — are mapped back to its original pixels and counted against the
    points. (Counting with the mAP thresholds would count every low-score duplicate that NMS at IoU 0.6 keeps.)
    """
    import time

    import torch
    from tqdm import tqdm

    from cropline.datasets.formats import points_path_for_image, read_points
    from cropline.detect.nms import NmsConfig, cxcywh_to_xyxy, postprocess_input_px

    count_nms = count_nms or NmsConfig()
    start = time.perf_counter()
    detection = DetectionEvaluator(names)
    counting = CountEvaluator(count_nms.conf_threshold)
    any_points = False
    was_training = model.training
    model.eval()
    device = torch.device(device)
    memory_format = torch.channels_last if device.type == "cpu" else torch.contiguous_format
    try:
        for batch in tqdm(loader, desc=desc, disable=not progress, leave=False):
            x = (batch.images.to(device).float() / 255).contiguous(memory_format=memory_format)
            with torch.inference_mode():
                out = model(x).float().cpu().numpy()
            targets = batch.targets.numpy()
            for i, sample in enumerate(batch.samples):
                xyxy, conf, cls = postprocess_input_px(out[i], nms)
                t = targets[targets[:, 0] == i]
                size = sample.image.shape[1]
                detection.process(xyxy, conf, cls, cxcywh_to_xyxy(t[:, 2:6] * size), t[:, 1].astype(np.int64))
                points_file = points_path_for_image(sample.path)
                if points_file.is_file():
                    any_points = True
                    c_xyxy, c_conf, _ = postprocess_input_px(out[i], count_nms)
                    pad = np.tile(np.asarray(sample.pad_px, dtype=np.float64), 2)
                    counting.process(sample.path.stem, (c_xyxy - pad) / sample.scale, c_conf,
                                     read_points(points_file))
    finally:
        model.train(was_training)
    return ValResult(detection.evaluate(), counting.evaluate() if any_points else None,
                     time.perf_counter() - start)


def validate_detector(detector, count_detector, images, names: tuple[str, ...], *, progress: bool = False,
                      desc: str = "val") -> ValResult:
    """Like :func:`validate`, but image by image through deployed :class:`~cropline.detect.base.Detector` s, in
    each image's own pixels.

    This is the path for images much larger than the training tiles: ``detector`` is then a
    :class:`~cropline.detect.sliced.SlicedDetector` that cuts each image like the training tiles and stitches
    the boxes back, so mAP and counts describe what ``cropline predict`` reports on the whole image. ``detector``
    carries the mAP thresholds (conf 0.001), ``count_detector`` the counting ones (conf 0.25). IoU is computed in
    the original pixels against the YOLO labels.
    """
    import time

    from tqdm import tqdm

    from cropline.datasets.formats import (
        label_path_for_image,
        points_path_for_image,
        read_points,
        read_yolo_labels,
        yolo_to_boxes,
    )
    from cropline.datasets.images import read_image_bgr

    start = time.perf_counter()
    detection = DetectionEvaluator(names)
    counting = None
    for path in tqdm(list(images), desc=desc, disable=not progress, leave=False):
        path = Path(path)
        image = read_image_bgr(path)
        wh = (image.shape[1], image.shape[0])
        gt = yolo_to_boxes(read_yolo_labels(label_path_for_image(path), num_classes=len(names)), wh)
        d = detector(image)
        detection.process(d.xyxy_px, d.confidence, d.class_id, gt.xyxy_px, gt.class_id)
        points_file = points_path_for_image(path)
        if points_file.is_file():
            if counting is None:
                counting = CountEvaluator(0.0)  # count_detector has applied its own threshold
            c = count_detector(image)
            counting.process(path.stem, c.xyxy_px, c.confidence, read_points(points_file))
    return ValResult(detection.evaluate(), counting.evaluate() if counting is not None else None,
                     time.perf_counter() - start)
