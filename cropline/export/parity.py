"""Do two backends give the same answer? Raw-output differences and box-level agreement after NMS.

Both detectors see the *same* preprocessed input (one letterbox per image), so any difference is the network's
arithmetic. Reported per pair:

* ``max_abs_diff``: over every element of the raw ``(1, N, 5 + nc)`` output, and split into the box part
  (cx, cy, w, h in input px — float32 carries about 7 significant digits, so values near 640 px cannot agree
  better than ~6e-5) and the score part (objectness, class probabilities in [0, 1]);
* box agreement after the shared NMS: each image's boxes are matched one-to-one (same class, greedy by IoU); the
  runs agree when every box has a partner with IoU >= ``iou_identical`` (default 0.999: corners within about
  0.01 px for seedling-sized boxes) and none is left over.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cropline.detect.base import Detections
from cropline.detect.nms import box_iou

#: IoU at or above which two boxes from different backends count as the same box.
DEFAULT_IOU_IDENTICAL = 0.999
#: Columns of the raw output: box (cx, cy, w, h) then scores.
BOX_COLUMNS = slice(0, 4)
SCORE_COLUMNS = slice(4, None)


@dataclass(frozen=True)
class BoxAgreement:
    """Box-level agreement of two detection sets of one image.

    Attributes:
        n_reference, n_candidate: box counts.
        matched: one-to-one pairs with the same class and IoU >= the threshold.
        min_iou: lowest IoU among the matched pairs (1.0 when there are none).
        max_corner_diff_px: largest corner difference among matched pairs, original image px.
        max_score_diff: largest score difference among matched pairs.
    """

    n_reference: int
    n_candidate: int
    matched: int
    min_iou: float
    max_corner_diff_px: float
    max_score_diff: float

    @property
    def identical(self) -> bool:
        return self.matched == self.n_reference == self.n_candidate


def match_boxes(reference: Detections, candidate: Detections, iou_identical: float = DEFAULT_IOU_IDENTICAL
                ) -> BoxAgreement:
    """Greedy one-to-one matching by IoU within each class."""
    n_ref, n_cand = len(reference), len(candidate)
    if n_ref == 0 or n_cand == 0:
        return BoxAgreement(n_ref, n_cand, 0, 1.0, 0.0, 0.0)
    iou = box_iou(reference.xyxy_px, candidate.xyxy_px)
    iou[reference.class_id[:, None] != candidate.class_id[None, :]] = 0.0
    pairs = []
    for flat in np.argsort(-iou, axis=None, kind="stable"):
        i, j = divmod(int(flat), n_cand)
        if iou[i, j] < iou_identical:
            break
        if any(i == a or j == b for a, b in pairs):
            continue
        pairs.append((i, j))
    if not pairs:
        return BoxAgreement(n_ref, n_cand, 0, 1.0, 0.0, 0.0)
    ri, ci = np.array(pairs).T
    corner = np.abs(reference.xyxy_px[ri] - candidate.xyxy_px[ci]).max()
    score = np.abs(reference.confidence[ri] - candidate.confidence[ci]).max()
    return BoxAgreement(n_ref, n_cand, len(pairs), float(iou[ri, ci].min()), float(corner), float(score))


@dataclass(frozen=True)
class ParityReport:
    """Agreement of ``candidate`` with ``reference`` over a set of images.

    Attributes:
        reference, candidate: backend names.
        images: how many images were compared.
        max_abs_diff: max |difference| over the whole raw output.
        max_abs_diff_boxes_px: over the box columns (input px).
        max_abs_diff_scores: over objectness and class probabilities.
        boxes_reference, boxes_candidate, boxes_matched: totals over the images.
        images_identical: images whose boxes agree completely (see :class:`BoxAgreement`).
        min_iou, max_corner_diff_px, max_score_diff: worst values over the matched pairs.
    """

    reference: str
    candidate: str
    images: int
    max_abs_diff: float
    max_abs_diff_boxes_px: float
    max_abs_diff_scores: float
    boxes_reference: int
    boxes_candidate: int
    boxes_matched: int
    images_identical: int
    min_iou: float
    max_corner_diff_px: float
    max_score_diff: float

    @property
    def identical_boxes(self) -> bool:
        return self.images_identical == self.images

    def summary(self) -> str:
        verdict = "identical boxes" if self.identical_boxes else "boxes DIFFER"
        return (f"{self.candidate} vs {self.reference} on {self.images} images: max |diff| {self.max_abs_diff:.3g} "
                f"(boxes {self.max_abs_diff_boxes_px:.3g} px, scores {self.max_abs_diff_scores:.3g}); after NMS "
                f"{self.boxes_candidate} vs {self.boxes_reference} boxes, {self.boxes_matched} matched at IoU >= "
                f"{DEFAULT_IOU_IDENTICAL} (min IoU {self.min_iou:.6f}, corners within {self.max_corner_diff_px:.2g} px, "
                f"scores within {self.max_score_diff:.2g}): {verdict} on {self.images_identical}/{self.images} images")

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["identical_boxes"] = self.identical_boxes
        return out


def compare_detectors(reference, candidate, images: Sequence[np.ndarray], *,
                      iou_identical: float = DEFAULT_IOU_IDENTICAL) -> ParityReport:
    """Run two :class:`~cropline.export.backends.BackendDetector` s on the same BGR images and compare them.

    The reference's preprocessing makes the input for both (they share it by construction); both use their own
    NMS settings, which should be the same.
    """
    if not images:
        raise ValueError("compare_detectors: no images")
    diff = diff_box = diff_score = 0.0
    n_ref = n_cand = n_match = n_same = 0
    min_iou, corner, score = 1.0, 0.0, 0.0
    for image in images:
        lb, x = reference.preprocess(image)
        raw_ref = np.array(reference.infer(x), dtype=np.float32, copy=True)  # backends may reuse output buffers
        raw_cand = np.array(candidate.infer(x), dtype=np.float32, copy=True)
        if raw_ref.shape != raw_cand.shape:
            raise ValueError(f"compare_detectors: output shapes differ: {raw_ref.shape} vs {raw_cand.shape}")
        d = np.abs(raw_ref.astype(np.float64) - raw_cand.astype(np.float64))[0]
        diff = max(diff, float(d.max()))
        diff_box = max(diff_box, float(d[:, BOX_COLUMNS].max()))
        diff_score = max(diff_score, float(d[:, SCORE_COLUMNS].max()))
        agree = match_boxes(reference.postprocess(raw_ref, lb), candidate.postprocess(raw_cand, lb), iou_identical)
        n_ref, n_cand, n_match = n_ref + agree.n_reference, n_cand + agree.n_candidate, n_match + agree.matched
        n_same += agree.identical
        if agree.matched:
            min_iou = min(min_iou, agree.min_iou)
            corner, score = max(corner, agree.max_corner_diff_px), max(score, agree.max_score_diff)
    return ParityReport(reference.name, candidate.name, len(images), diff, diff_box, diff_score, n_ref, n_cand,
                        n_match, n_same, min_iou, corner, score)
