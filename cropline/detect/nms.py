"""YOLO pre- and post-processing as plain numpy functions, shared by every inference backend.

The torch model, ONNX Runtime, OpenCV DNN and TensorRT all take the same letterboxed input and produce the same
``(N, 5 + nc)`` decoded tensor (see :mod:`cropline.models.head`), so these functions are the one place where an
image becomes a network input and a network output becomes :class:`~cropline.detect.base.Detections`:

    letterbox → to_input_array → (any backend) → postprocess (decode + class-aware NMS + undo letterbox)

Speed (measured on the 2-core dev CPU, ``benchmarks/yolo_speed.py``): ``to_input_array`` splits the planes with
OpenCV and scales each contiguous plane once (about 3× faster than a strided numpy transpose, bit-identical);
``decode_candidates`` filters on objectness in float32 before anything is copied; :func:`nms` is exact greedy NMS
by a vectorised sort-and-sweep over only as many of the best candidates as ``max_det`` needs (about 0.3 ms for 300 boxes instead of 8 ms for the old
N × N torch matrix, and no N × N memory for the thousands of candidates of conf 0.001).
``letterbox(..., stride=32)`` is Ultralytics' rectangular ("auto") letterbox: minimal padding to a multiple of the
stride (a 640 × 480 frame at 640 becomes 640 × 480, not 640 × 640) for backends that accept any shape.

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

#: ``"auto"`` (default): ``"opencv"`` up to :data:`_FIRST_PREFIX` candidates, ``"numpy"`` above; ``"numpy"``:
#: vectorised sort-and-sweep (:func:`_nms_prefix`); ``"opencv"``: ``cv2.dnn.NMSBoxesBatched``; ``"torch"``: kept as an
#: alias of ``"numpy"`` (the old torch backend built an N × N IoU matrix, 1.2 GB at 4,032 candidates). Measured on
#: the forward model's candidates of the real maize video (one thread): 350 candidates (conf 0.25) numpy 0.30 ms,
#: OpenCV 0.11 ms; 1,000: 2.4 / 0.54 ms; 5,500 (conf 0.001, mAP) numpy 2.3 ms, OpenCV 57 ms (it visits every
#: candidate, where the prefix sweep stops at the best few thousand). The same boxes on all of them.
NmsBackend = Literal["auto", "numpy", "opencv", "torch"]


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
              pad_value: int = PAD_VALUE, stride: int | None = None) -> Letterbox:
    """Resize ``image`` (keeping its aspect ratio) to fit ``new_hw`` and pad the rest, centred.

    Without ``stride`` the output has exactly ``new_hw`` (static shape, as the exported engines need). With
    ``stride`` (rectangular letterbox, Ultralytics' ``auto=True``) each side is padded only up to the next
    multiple of ``stride``, so the output is at most ``new_hw``. ``scale_up=False`` never enlarges a small image.
    """
    if isinstance(new_hw, int):
        new_hw = (new_hw, new_hw)
    h, w = image.shape[:2]
    scale = min(new_hw[0] / h, new_hw[1] / w)
    if not scale_up:
        scale = min(scale, 1.0)
    new_w, new_h = round(w * scale), round(h * scale)
    if (new_w, new_h) != (w, h):
        image = resize_image(image, (new_w, new_h))
    if stride:
        new_hw = _stride_padded_hw((new_h, new_w), new_hw, stride)
    dw, dh = (new_hw[1] - new_w) / 2, (new_hw[0] - new_h) / 2
    top, left = round(dh - 0.1), round(dw - 0.1)
    bottom, right = new_hw[0] - new_h - top, new_hw[1] - new_w - left
    padded = cv2.copyMakeBorder(image, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(pad_value,) * 3)
    return Letterbox(padded, scale, np.array([left, top], dtype=np.float64), (h, w))


def resize_image(image: np.ndarray, new_wh: tuple[int, int]) -> np.ndarray:
    """``image`` resized to ``new_wh`` for a network: bilinear up, area-averaged down, fast.

    OpenCV's ``INTER_AREA`` is the right filter for shrinking (each output pixel the mean of the input pixels under
    it, so fine texture does not alias), but by a non-integer factor it takes its slow general path: 1.7 ms for an
    856×480 frame at 416 px, 5.7 ms for 1080p, against 0.2 ms for ``INTER_LINEAR``. Here a shrink by ``1/s ≥ 2``
    is an ``INTER_AREA`` by the whole factor ``f = ⌊1/s⌋`` (its fast path: exact f×f means) and then
    ``INTER_LINEAR`` for the rest, a factor ``f·s`` in ``(2/3, 1]`` that aliases little: 0.2 ms at 856×480, 2.3 ms
    at 1080p. A shrink by less than 2 keeps ``INTER_AREA`` itself (linear alone would skip input pixels there).
    The result is not bit-identical to ``INTER_AREA`` (mean difference ~2 counts on the real maize video, as the
    two sample the same scene on slightly different grids); detections were checked to match (docs/performance.md).
    """
    h, w = image.shape[:2]
    if new_wh[0] >= w and new_wh[1] >= h:
        return cv2.resize(image, new_wh, interpolation=cv2.INTER_LINEAR)
    factor = int(min(w / new_wh[0], h / new_wh[1]))
    if factor < 2:
        return cv2.resize(image, new_wh, interpolation=cv2.INTER_AREA)
    if w % factor or h % factor:  # the whole-factor path needs whole blocks: drop the last partial ones
        image = image[:h - h % factor, :w - w % factor]
    small = cv2.resize(image, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
    if small.shape[1::-1] == tuple(new_wh):
        return small
    return cv2.resize(small, new_wh, interpolation=cv2.INTER_LINEAR)


def _stride_padded_hw(resized_hw: tuple[int, int], target_hw: tuple[int, int], stride: int) -> tuple[int, int]:
    """The rectangular letterbox's output: each side of the resized image padded by what is left of the target
    side modulo ``stride`` (so a target that is a multiple of the stride gives a multiple of the stride)."""
    return (resized_hw[0] + (target_hw[0] - resized_hw[0]) % stride,
            resized_hw[1] + (target_hw[1] - resized_hw[1]) % stride)


def rect_input_hw(frame_hw: tuple[int, int], img_size: int, stride: int = 32) -> tuple[int, int]:
    """``(H, W)`` of the network input that :func:`letterbox` with ``stride`` makes of a ``frame_hw`` frame at
    ``img_size`` (long side ``img_size``, the other padded to a multiple of ``stride``): the shape to export a
    static graph at for one camera, so the graph runs on as few padded pixels as the eager path."""
    h, w = frame_hw
    scale = min(img_size / h, img_size / w)
    return _stride_padded_hw((round(h * scale), round(w * scale)), (img_size, img_size), stride)


def to_input_array(letterboxed_bgr: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """BGR uint8 ``(H, W, 3)`` → the network input: ``(1, 3, H, W)`` float32 RGB in ``[0, 1]``, contiguous.

    One OpenCV split into contiguous planes, then one ``uint8 / 255`` per plane straight into the output (the
    same float32 values as ``rgb.astype(float32) / 255``). ``out``: a preallocated ``(1, 3, H, W)`` float32 buffer
    to fill (and return) instead of a new array.
    """
    h, w = letterboxed_bgr.shape[:2]
    if out is None or out.shape != (1, 3, h, w) or out.dtype != np.float32 or not out.flags.c_contiguous:
        out = np.empty((1, 3, h, w), dtype=np.float32)
    planes = cv2.split(np.ascontiguousarray(letterboxed_bgr))
    for c in range(3):
        np.divide(planes[2 - c], np.float32(255.0), out=out[0, c], casting="unsafe")
    return out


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
    pred = np.asarray(prediction)
    if pred.ndim != 2 or pred.shape[1] < 6:
        raise ValueError(f"decode_candidates: expected (N, 5 + nc) with nc >= 1, got shape {pred.shape}")
    # Filter on objectness before any copy (float32 → float64 is exact, so the comparison is unchanged).
    pred = pred[pred[:, 4].astype(np.float64) > conf_threshold].astype(np.float64)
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
    # a score threshold below every score: the caller has thresholded already (and a 0 score is kept, as by numpy)
    keep = cv2.dnn.NMSBoxesBatched(xywh.tolist(), score.tolist(), class_id.tolist(), -1.0, iou_threshold)
    return np.asarray(keep, dtype=np.int64).reshape(-1)


#: Vectorised rounds of :func:`_nms_sweep` before it falls back to one sequential sweep.
_FIXPOINT_ROUNDS = 6
#: Candidate pairs generated at once by :func:`_overlapping_pairs` (bounds its memory to a few MB).
_PAIR_CHUNK = 1 << 16
#: Candidates :func:`_nms_prefix` starts from.
_FIRST_PREFIX = 1024


def _overlapping_pairs(xyxy: np.ndarray, iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of boxes with IoU above ``iou_threshold``, by sort-and-sweep on ``x1``.

    After sorting by ``x1`` only boxes ``j`` whose ``x1`` lies before box ``i``'s ``x2`` can overlap it, so IoUs are
    computed for those pairs only (a few per box for detections) instead of all ``N²``; candidate pairs are made
    in chunks of at most :data:`_PAIR_CHUNK`, so memory stays bounded even for thousands of dense candidates.
    """
    n = len(xyxy)
    order = np.argsort(xyxy[:, 0], kind="stable")
    x1, y1, x2, y2 = (np.ascontiguousarray(c) for c in xyxy[order].T)
    area = (x2 - x1) * (y2 - y1)
    # IoU > t needs an x-overlap above t · w_i, and the overlap is at most x2_i − x1_j (j starts after i): only
    # boxes [i + 1, end) with x1_j < x2_i − t · w_i can pass.
    end = np.searchsorted(x1, x2 - iou_threshold * (x2 - x1), side="left")
    counts = np.maximum(end - np.arange(n) - 1, 0)
    cum = np.cumsum(counts)
    if n == 0 or cum[-1] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    out_a, out_b = [], []
    lo = 0
    while lo < n:
        base = cum[lo - 1] if lo else 0
        hi = max(int(np.searchsorted(cum, base + _PAIR_CHUNK, side="right")), lo + 1)
        c = counts[lo:hi]
        total = int(c.sum())
        if total:
            first = np.repeat(np.arange(lo, hi), c)
            second = first + 1 + (np.arange(total) - np.repeat(np.cumsum(c) - c, c))
            ih = np.minimum(y2[first], y2[second]) - np.maximum(y1[first], y1[second])
            yes = ih > 0  # most x-overlapping pairs miss in y: drop them before the rest of the arithmetic
            first, second, ih = first[yes], second[yes], ih[yes]
            iw = np.minimum(x2[first], x2[second]) - x1[second]  # sorted: the second box starts later
            inter = np.clip(iw, 0, None) * ih
            union = area[first] + area[second] - inter
            iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
            hit = iou > iou_threshold
            out_a.append(order[first[hit]])
            out_b.append(order[second[hit]])
        lo = hi
    return np.concatenate(out_a), np.concatenate(out_b)


def _nms_sweep(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy class-aware NMS, exactly, without an ``N × N`` matrix.

    Boxes of different classes are moved apart on ``x`` (a multiple of the data's own extent) so they never
    overlap; :func:`_overlapping_pairs` lists the overlapping pairs, each oriented from the better-ranked box to the
    worse one. Greedy NMS keeps box ``i`` iff no *kept* better-ranked box overlaps it; that rule has one solution
    (it depends on better ranks only) and iterating ``keep ← not any(keep[better] for overlapping better)`` from
    "keep all" reaches it in as many rounds as the longest suppression chain (2–4 for detections). After
    :data:`_FIXPOINT_ROUNDS` rounds without convergence one sequential sweep over the suppressing boxes finishes.
    """
    n = len(xyxy)
    boxes = xyxy
    if n and class_id.max() != class_id.min():
        span = float(boxes[:, 2].max() - boxes[:, 0].min()) + 1.0
        boxes = boxes.copy()
        shift = (class_id - class_id.min()).astype(np.float64) * span
        boxes[:, 0] += shift
        boxes[:, 2] += shift
    order = np.argsort(-score, kind="stable")
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    a, b = _overlapping_pairs(boxes, iou_threshold)
    if len(a) == 0:
        return order
    better = np.minimum(rank[a], rank[b])  # in rank space from here on: rank 0 is the best box
    worse = np.maximum(rank[a], rank[b])
    keep = np.ones(n, dtype=bool)
    for _ in range(_FIXPOINT_ROUNDS):
        suppressed = np.zeros(n, dtype=bool)
        suppressed[worse[keep[better]]] = True
        if np.array_equal(~suppressed, keep):
            return order[keep]
        keep = ~suppressed
    # Long suppression chains (dense, heavily overlapping candidates): finish with one sequential sweep over the
    # boxes that suppress others, their pairs grouped by the better box.
    by_better = np.argsort(better, kind="stable")
    better, worse = better[by_better], worse[by_better]
    firsts, starts = np.unique(better, return_index=True)
    ends = np.append(starts[1:], len(better))
    suppressed = np.zeros(n, dtype=bool)
    for r, s, e in zip(firsts.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if not suppressed[r]:
            suppressed[worse[s:e]] = True
    return order[~suppressed]


def _nms_prefix(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float,
                max_det: int) -> np.ndarray:
    """Exact greedy NMS that looks only at as many of the best candidates as ``max_det`` needs.

    Greedy NMS decides each box from better-ranked boxes only, so greedy NMS over the ``K`` best candidates makes
    the same decisions for them as over all of them. :func:`_nms_sweep` runs on the best ``K`` (at least
    :data:`_FIRST_PREFIX`, 4 × ``max_det``); if that keeps fewer than ``max_det`` boxes, ``K`` doubles. At conf 0.25
    (a few hundred candidates) that is one pass over everything; at conf 0.001 (tens of thousands of candidates,
    mAP evaluation) it touches a few thousand.
    """
    n = len(xyxy)
    order = np.argsort(-score, kind="stable")
    k = min(n, max(_FIRST_PREFIX, 4 * max_det))
    while True:
        top = order[:k]
        keep = top[_nms_sweep(xyxy[top], score[top], class_id[top], iou_threshold)]
        if k == n or len(keep) >= max_det:
            return keep[:max_det]
        k = min(n, 2 * k)


def nms(xyxy: np.ndarray, score: np.ndarray, class_id: np.ndarray, iou_threshold: float, *,
        max_det: int = 300, backend: NmsBackend = "auto") -> np.ndarray:
    """Class-aware greedy non-maximum suppression.

    A box is dropped when a higher-scoring box *of the same class* overlaps it with IoU above
    ``iou_threshold``. Returns indices of kept boxes, highest score first, at most ``max_det`` of them. The
    backends give the same result: ``"numpy"`` (and its alias ``"torch"``) is :func:`_nms_prefix` (a vectorised
    sort-and-sweep over only as many of the best candidates as ``max_det`` needs; memory bounded, never ``N × N``),
    ``"opencv"`` calls ``cv2.dnn.NMSBoxesBatched``, ``"auto"`` picks the faster for the number of candidates
    (:data:`NmsBackend`).
    """
    xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    score = np.asarray(score, dtype=np.float64).reshape(-1)
    class_id = np.asarray(class_id, dtype=np.int64).reshape(-1)
    if len(xyxy) == 0:
        return np.zeros(0, dtype=np.int64)
    finite = np.isfinite(xyxy).all(axis=1) & np.isfinite(score)
    if not finite.all():  # a box without finite corners or score is never kept (by any backend)
        index = np.flatnonzero(finite)
        return index[nms(xyxy[finite], score[finite], class_id[finite], iou_threshold, max_det=max_det,
                         backend=backend)]
    if backend == "auto":
        backend = "opencv" if len(xyxy) <= _FIRST_PREFIX else "numpy"
    if backend == "opencv":
        keep = _nms_opencv(xyxy, score, class_id, iou_threshold)
    elif backend in ("numpy", "torch"):
        keep = _nms_prefix(xyxy, score, class_id, iou_threshold, max_det)
    else:
        raise ValueError(f"nms: unknown backend {backend!r}; expected 'auto', 'numpy', 'opencv' or 'torch'")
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
        backend: ``"auto"`` (default), ``"numpy"`` (vectorised sort-and-sweep), ``"opencv"`` or ``"torch"`` (alias of
            ``"numpy"``); see :data:`NmsBackend`.
    """

    conf_threshold: float = 0.25
    iou_threshold: float = 0.45
    max_det: int = 300
    multi_label: bool = False
    classes: tuple[int, ...] | None = None
    backend: NmsBackend = "auto"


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
