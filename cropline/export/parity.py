"""Do two backends give the same answer? Raw-output differences and box-level agreement after NMS.

Both detectors see the *same* preprocessed input (one letterbox per image), so any difference is the network's
arithmetic. Reported per pair:

* ``max_abs_diff``: over every element of the raw ``(1, N, 5 + nc)`` output, and split into the box part
  (cx, cy, w, h in input px — float32 carries about 7 significant digits, so values near 640 px cannot agree
  better than ~6e-5 px; ``max_abs_diff_boxes_rel`` divides by the input size to put boxes on the scores' [0, 1]
  scale) and the score part (objectness, class probabilities in [0, 1]);
* box agreement after the shared NMS: each image's boxes are paired one-to-one (same class, greedily by the largest
  corner difference, smallest first); a pair is the same box when every corner agrees within ``corner_tol_px``
  (default 0.01 px in the original image — far below a pixel, far above float32 rounding), and the runs agree
  when every box has such a partner and none is left over. (An IoU threshold would not do: a sub-pixel box
  loses IoU 0.999 from a 0.0005 px shift.)
* NMS near-ties: greedy NMS is discontinuous. Two overlapping candidates whose scores differ by less than the
  backends' arithmetic noise (e.g. 0.2554726 vs 0.2554725) can swap rank, and then each backend keeps a different
  one of the two. Left-over boxes that pair up as such a swap (same class, overlapping, scores within
  ``tie_score_tol``) are counted as ``nms_tie_flips``: the boxes are *not* identical, but the difference is in the
  NMS's tie-breaking, not in the exported network.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cropline.detect.base import Detections
from cropline.detect.nms import box_iou

#: Largest corner difference (original image px) at which two boxes from different backends are the same box.
DEFAULT_CORNER_TOL_PX = 0.01
#: Largest score difference of a left-over box pair for it to count as an NMS near-tie swap (about 3× the
#: float32 score noise between backends measured on the shipped models, ~3e-6).
DEFAULT_TIE_SCORE_TOL = 1e-5
#: Columns of the raw output: box (cx, cy, w, h) then scores.
BOX_COLUMNS = slice(0, 4)
SCORE_COLUMNS = slice(4, None)


@dataclass(frozen=True)
class BoxAgreement:
    """Box-level agreement of two detection sets of one image.

    Attributes:
        n_reference, n_candidate: box counts.
        matched: one-to-one pairs of the same class with every corner within the tolerance.
        min_iou: lowest IoU among the matched pairs of positive area (1.0 when there are none).
        max_corner_diff_px: largest corner difference among matched pairs, original image px.
        max_score_diff: largest score difference among matched pairs.
        tie_flips: left-over pairs explained as NMS near-tie swaps (see the module docstring).
    """

    n_reference: int
    n_candidate: int
    matched: int
    min_iou: float
    max_corner_diff_px: float
    max_score_diff: float
    tie_flips: int = 0

    @property
    def identical(self) -> bool:
        return self.matched == self.n_reference == self.n_candidate

    @property
    def identical_up_to_ties(self) -> bool:
        return self.matched + self.tie_flips == self.n_reference == self.n_candidate


def _tie_flips(reference: Detections, candidate: Detections, left_ref: list[int], left_cand: list[int],
               tie_score_tol: float) -> int:
    """Pairs of left-over boxes (same class, overlapping, near-equal scores): NMS kept a different one of two."""
    if not left_ref or not left_cand:
        return 0
    r, c = np.array(left_ref), np.array(left_cand)
    iou = box_iou(reference.xyxy_px[r], candidate.xyxy_px[c])
    close = np.abs(reference.confidence[r][:, None] - candidate.confidence[c][None, :]) <= tie_score_tol
    same = reference.class_id[r][:, None] == candidate.class_id[c][None, :]
    ok = (iou > 0) & close & same
    used: set[int] = set()
    flips = 0
    for i in range(len(r)):
        for j in np.flatnonzero(ok[i]):
            if int(j) not in used:
                used.add(int(j))
                flips += 1
                break
    return flips


def match_boxes(reference: Detections, candidate: Detections, corner_tol_px: float = DEFAULT_CORNER_TOL_PX,
                tie_score_tol: float = DEFAULT_TIE_SCORE_TOL) -> BoxAgreement:
    """Greedy one-to-one pairing within each class by the largest corner difference (see the module docstring)."""
    n_ref, n_cand = len(reference), len(candidate)
    if n_ref == 0 or n_cand == 0:
        return BoxAgreement(n_ref, n_cand, 0, 1.0, 0.0, 0.0)
    dist = np.abs(reference.xyxy_px[:, None, :] - candidate.xyxy_px[None, :, :]).max(axis=2)
    dist[reference.class_id[:, None] != candidate.class_id[None, :]] = np.inf
    used_ref, used_cand, pairs = set(), set(), []
    for flat in np.argsort(dist, axis=None, kind="stable"):
        i, j = divmod(int(flat), n_cand)
        if dist[i, j] > corner_tol_px:
            break
        if i in used_ref or j in used_cand:
            continue
        used_ref.add(i)
        used_cand.add(j)
        pairs.append((i, j))
    left_ref = [i for i in range(n_ref) if i not in used_ref]
    left_cand = [j for j in range(n_cand) if j not in used_cand]
    flips = _tie_flips(reference, candidate, left_ref, left_cand, tie_score_tol)
    if not pairs:
        return BoxAgreement(n_ref, n_cand, 0, 1.0, 0.0, 0.0, flips)
    ri, ci = np.array(pairs).T
    iou = box_iou(reference.xyxy_px[ri], candidate.xyxy_px[ci])[np.arange(len(ri)), np.arange(len(ri))]
    iou = iou[reference.area_px2[ri] > 0]  # boxes clipped to zero area at the image edge have no IoU
    score = np.abs(reference.confidence[ri] - candidate.confidence[ci]).max()
    return BoxAgreement(n_ref, n_cand, len(pairs), float(iou.min()) if iou.size else 1.0, float(dist[ri, ci].max()), float(score),
                        flips)


@dataclass(frozen=True)
class ParityReport:
    """Agreement of ``candidate`` with ``reference`` over a set of images.

    Attributes:
        reference, candidate: backend names.
        images: how many images were compared.
        max_abs_diff: max |difference| over the whole raw output.
        max_abs_diff_boxes_px: over the box columns (input px).
        max_abs_diff_boxes_rel: the same divided by the input size (a fraction of the image).
        max_abs_diff_scores: over objectness and class probabilities.
        boxes_reference, boxes_candidate, boxes_matched: totals over the images.
        images_identical: images whose boxes agree completely (see :class:`BoxAgreement`).
        nms_tie_flips: left-over box pairs explained as NMS near-tie swaps, over all images.
        images_identical_up_to_ties: images whose only differences are such swaps (or none).
        nonfinite: NaN/inf values in the candidate's raw output (an FP16 graph that overflowed); the differences
            are then ``inf``.
        min_iou, max_corner_diff_px, max_score_diff: worst values over the matched pairs.
    """

    reference: str
    candidate: str
    images: int
    max_abs_diff: float
    max_abs_diff_boxes_px: float
    max_abs_diff_boxes_rel: float
    max_abs_diff_scores: float
    boxes_reference: int
    boxes_candidate: int
    boxes_matched: int
    images_identical: int
    min_iou: float
    max_corner_diff_px: float
    max_score_diff: float
    nms_tie_flips: int = 0
    images_identical_up_to_ties: int = 0
    nonfinite: int = 0

    @property
    def identical_boxes(self) -> bool:
        return self.images_identical == self.images and self.nonfinite == 0

    @property
    def identical_up_to_ties(self) -> bool:
        """Every difference is an NMS near-tie swap: the network agrees, the tie-breaking does not."""
        return self.images_identical_up_to_ties == self.images and self.nonfinite == 0

    def summary(self) -> str:
        verdict = "identical boxes" if self.identical_boxes else "boxes DIFFER"
        if self.nms_tie_flips:
            verdict += (f" ({self.nms_tie_flips} box(es) swapped by NMS near-ties, scores within "
                        f"{DEFAULT_TIE_SCORE_TOL:g}; {self.images_identical_up_to_ties}/{self.images} images identical "
                        "up to such ties)")
        if self.nonfinite:
            verdict += f"; {self.nonfinite} NaN/inf output values"
        return (f"{self.candidate} vs {self.reference} on {self.images} images: max |diff| {self.max_abs_diff:.3g} "
                f"(boxes {self.max_abs_diff_boxes_px:.3g} px = {self.max_abs_diff_boxes_rel:.2g} of the input, scores {self.max_abs_diff_scores:.3g}); after NMS "
                f"{self.boxes_candidate} vs {self.boxes_reference} boxes, {self.boxes_matched} matched with corners within "
                f"{DEFAULT_CORNER_TOL_PX} px (min IoU {self.min_iou:.6f}, corners within {self.max_corner_diff_px:.2g} px, "
                f"scores within {self.max_score_diff:.2g}): {verdict} on {self.images_identical}/{self.images} images")

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["identical_boxes"] = self.identical_boxes
        out["identical_up_to_ties"] = self.identical_up_to_ties
        return out


def compare_detectors(reference, candidate, images: Sequence[np.ndarray], *,
                      corner_tol_px: float = DEFAULT_CORNER_TOL_PX) -> ParityReport:
    """Run two :class:`~cropline.detect.backends.BackendDetector` s on the same BGR images and compare them.

    The reference's preprocessing makes the input for both (they share it by construction); both use their own
    NMS settings, which should be the same.
    """
    if not images:
        raise ValueError("compare_detectors: no images")
    diff = diff_box = diff_rel = diff_score = 0.0
    n_ref = n_cand = n_match = n_same = 0
    min_iou, corner, score = 1.0, 0.0, 0.0
    nonfinite = flips = n_same_ties = 0
    for image in images:
        lb, x = reference.preprocess(image)
        raw_ref = np.array(reference.infer(x), dtype=np.float32, copy=True)  # backends may reuse output buffers
        raw_cand = np.array(candidate.infer(x), dtype=np.float32, copy=True)
        if raw_ref.shape != raw_cand.shape:
            raise ValueError(f"compare_detectors: output shapes differ: {raw_ref.shape} vs {raw_cand.shape}")
        nonfinite += int((~np.isfinite(raw_cand)).sum())
        d = np.abs(raw_ref.astype(np.float64) - raw_cand.astype(np.float64))[0]
        d[~np.isfinite(d)] = np.inf  # NaN must not hide behind max()
        diff = max(diff, float(d.max()))
        diff_box = max(diff_box, float(d[:, BOX_COLUMNS].max()))
        diff_rel = max(diff_rel, float(d[:, BOX_COLUMNS].max()) / max(x.shape[2:]))
        diff_score = max(diff_score, float(d[:, SCORE_COLUMNS].max()))
        agree = match_boxes(reference.postprocess(raw_ref, lb), candidate.postprocess(raw_cand, lb), corner_tol_px)
        n_ref, n_cand, n_match = n_ref + agree.n_reference, n_cand + agree.n_candidate, n_match + agree.matched
        n_same += agree.identical
        n_same_ties += agree.identical_up_to_ties
        flips += agree.tie_flips
        if agree.matched:
            min_iou = min(min_iou, agree.min_iou)
            corner, score = max(corner, agree.max_corner_diff_px), max(score, agree.max_score_diff)
    return ParityReport(reference.name, candidate.name, len(images), diff, diff_box, diff_rel, diff_score, n_ref, n_cand,
                        n_match, n_same, min_iou, corner, score, flips, n_same_ties, nonfinite)
