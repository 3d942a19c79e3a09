"""Offset without a calibration: rows found in the image, scaled to millimetres by the known row spacing.

For a video whose camera is unknown (the real maize video, CRBD) the ground plane is not available. The rows
still converge to a vanishing point, and :class:`~cropline.rows.image_rows.ImageRowDetector` finds them as
``u_k(v) = c(v) + k·d(v)``. At the evaluation row ``v_eval`` the image scale *across the rows* follows from the
known row spacing: ``d(v_eval)`` pixels are ``row_spacing_mm`` on the ground, so

    offset_mm = (u_implement − c(v_eval)) · row_spacing_mm / d(v_eval)

with ``u_implement`` the image column of the implement's centre line (the image centre by default: a camera on the
tractor's centre line looking straight ahead). This is the paper's Eq. 8–10 with its resolution ``R`` measured in
every frame instead of assumed; it is exact for a camera without roll above flat ground, at the depth of
``v_eval``. Heading needs the focal length: with ``hfov_deg`` given, ``ψ = atan((u_vp − c_x)/f_x)`` from the
vanishing point's column; otherwise heading is NaN (and the filter tracks the offset alone). The focal length
also turns the image model's curvature term into the rows' curvature on the ground
(:meth:`~cropline.rows.image_rows.ImageRows.ground_curvature_per_spacing`, reported as the measurement's
``curvature_1pm``, 0 when the straight model was chosen); without it that is NaN, not a claim of straight rows.
The filter's curvature tracker is not fed from image space (its ``curvature_data_1pm`` stays NaN).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from cropline.detect.base import Detections, Detector
from cropline.offset.filter import FilterConfig, OffsetFilter
from cropline.offset.measure import OffsetMeasurement, evidence_confidence, structure_factor
from cropline.offset.pipeline import (
    NO_PLANTS,
    NO_ROWS,
    OK,
    STAGES,
    FrameResult,
    frame_problem,
    min_frame_side_px,
)
from cropline.rows.fit import above_chance
from cropline.rows.image_rows import ImageRowDetector, ImageRows

#: A plant is on row ``k`` when its centre lies within this fraction of the local spacing ``d(v)`` of the row.
ROW_BAND_FRACTION = 0.35


def _row_positions(rows: ImageRows, centers_uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each plant centre's ``u`` from the centre row in local spacings at its own image row, ``(N,)``, and whether
    that is known (a finite centre inside a row range with a positive spacing)."""
    c = np.asarray(centers_uv_px, dtype=np.float64).reshape(-1, 2)
    h = len(rows.center_u_px)
    finite = np.isfinite(c).all(axis=1)
    v = np.clip(np.where(finite, c[:, 1], 0).astype(np.int64), 0, h - 1)
    d = rows.spacing_px[v]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (c[:, 0] - rows.center_u_px[v]) / d
    return r, finite & np.isfinite(r) & (d > 0)


def plants_on_rows(rows: ImageRows, centers_uv_px: np.ndarray) -> tuple[int, int, float]:
    """``(on row 0, on rows ±1, fraction on any row)`` of plant centres ``(N, 2)``, each compared with the fitted
    rows at its own image row (within :data:`ROW_BAND_FRACTION` of the spacing there)."""
    return _on_rows(*_row_positions(rows, centers_uv_px))


def _on_rows(r: np.ndarray, ok: np.ndarray) -> tuple[int, int, float]:
    """:func:`plants_on_rows` from :func:`_row_positions`."""
    if len(r) == 0:
        return 0, 0, 0.0
    k = np.round(np.where(ok, r, 0.0))
    on = ok & (np.abs(r - k) < ROW_BAND_FRACTION)
    return int(np.sum(on & (k == 0))), int(np.sum(on & (np.abs(k) == 1))), float(on.sum() / len(r))


#: The rows' contrast (:func:`image_row_contrast`) counts a plant centre within this fraction of the local spacing
#: as on a row: random centres land there with probability ``2 ×`` this.
CONTRAST_BAND_FRACTION = 0.2


def image_row_contrast(rows: ImageRows, centers_uv_px: np.ndarray) -> float:
    """The image-space counterpart of :func:`cropline.rows.fit.row_contrast`: the share of plant centres within
    :data:`CONTRAST_BAND_FRACTION` of the local spacing of a fitted row, against the ``2 ×`` that fraction that
    random centres give, rescaled to ``[0, 1]`` (NaN without centres in the rows' range).

    The agreement term of :func:`image_rows_confidence` counts a centre within 0.35 of the spacing, where random
    centres land 70 % of the time, so it could not tell rows from scatter. Per frame, ``cropline offset`` without
    a calibration: 0.54–0.79 on a rendered drive (the paper's D435), 0.06–0.53 (median 0.41) on the real maize
    video with the classical detector (blurred frames, leaf fragments around the rows), −0.11–0.17 at growth
    stage V1 (seedlings of a few pixels among weeds of their size)."""
    return _contrast(*_row_positions(rows, centers_uv_px))


def _contrast(r: np.ndarray, ok: np.ndarray) -> float:
    """:func:`image_row_contrast` from :func:`_row_positions`."""
    if not ok.any():
        return math.nan
    share = float(np.mean(np.abs(r[ok] - np.round(r[ok])) < CONTRAST_BAND_FRACTION))
    return above_chance(share, 2.0 * CONTRAST_BAND_FRACTION)


def image_rows_confidence(rows: ImageRows, centers_uv_px: np.ndarray) -> tuple[float, int]:
    """``(confidence, plants on row 0)`` of an image-space measurement: :func:`~cropline.offset.measure.evidence_confidence`
    with the rows' comb contrast as the quality, the plants on row 0 and on rows ±1 as the support, and the fraction
    of plants lying on any fitted row as the spacing agreement; times the
    :func:`~cropline.offset.measure.structure_factor` of :func:`image_row_contrast`, as on the ground plane. On
    stage-V1 drives that took the acted-on frames (tracking, confidence ≥ 0.2) from 47 and 82 of 120 to none; the
    real maize video keeps 267 of its 274 (classical detector; 171 of 172 with the forward model) at the same
    jitter, 9.2 mm (docs/rows.md)."""
    positions = _row_positions(rows, centers_uv_px)  # once, for both terms
    n0, n_nb, on_rows = _on_rows(*positions)
    structure = structure_factor(_contrast(*positions))
    return evidence_confidence(float(rows.confidence), n0, n_nb, on_rows) * structure, n0


@dataclass(frozen=True)
class ImageSpaceConfig:
    """Attributes:
        row_spacing_mm: known spacing between rows (the scale).
        eval_v_frac: image row where the offset is measured, as a fraction of the height (1 = bottom, nearest the
            tractor; 0.5 = the paper's horizontal centre line).
        implement_u_frac: image column of the implement's centre line, fraction of the width.
        hfov_deg: horizontal field of view, for heading; ``None`` = unknown.
        min_confidence: row detections whose comb contrast is below this are not used (the measurement's own
            confidence, :func:`image_rows_confidence`, is then judged by the filter).
    """

    row_spacing_mm: float = 600.0
    eval_v_frac: float = 0.9
    implement_u_frac: float = 0.5
    hfov_deg: float | None = None
    min_confidence: float = 0.05
    rows: ImageRowDetector = field(default_factory=ImageRowDetector)
    filter: FilterConfig = field(default_factory=FilterConfig)


class ImageSpacePipeline:
    """Per-frame image-space offset; same :class:`FrameResult` as the calibrated pipeline (``image_rows`` set)."""

    def __init__(self, detector: Detector, config: ImageSpaceConfig | None = None) -> None:
        self.detector = detector
        self.config = config or ImageSpaceConfig()
        self.filter = OffsetFilter(self.config.filter, row_spacing_mm=self.config.row_spacing_mm)
        self.min_side_px = min_frame_side_px(detector)

    def _mask_and_detections(self, image_bgr: np.ndarray) -> tuple[np.ndarray, Detections]:
        analyse = getattr(self.detector, "analyse", None)
        if analyse is not None:  # the classical detector gives its vegetation mask for free
            comp = analyse(image_bgr)
            return comp.mask, comp.detections
        dets = self.detector(image_bgr)
        return None, dets

    def process(self, image_bgr: np.ndarray | None, time_s: float, index: int = 0, decode_ms: float = 0.0,
                error: str = "") -> FrameResult:
        cfg = self.config
        lat = dict.fromkeys(STAGES, 0.0)
        lat["decode"] = decode_ms
        empty = Detections.empty(getattr(self.detector, "names", ("maize",)))

        def no_measurement(status: str, dets: Detections, reason: str, rows=None) -> FrameResult:
            t = time.perf_counter()
            out = self.filter.step(time_s, None, reason_if_none=reason)
            lat["filter"] = (time.perf_counter() - t) * 1000
            return FrameResult(index, time_s, status, dets, None, None, None, out, None, lat, out.reason, rows)

        problem = frame_problem(image_bgr, error, min_side_px=self.min_side_px)
        if problem is not None:
            return no_measurement(problem[0], empty, problem[1])
        h, w = image_bgr.shape[:2]
        t0 = time.perf_counter()
        mask, dets = self._mask_and_detections(image_bgr)
        t1 = time.perf_counter()
        lat["detect"] = (t1 - t0) * 1000
        if len(dets) == 0:
            return no_measurement(NO_PLANTS, dets, "no plants detected")
        if mask is not None:
            rows = cfg.rows(mask)
        else:
            rows = cfg.rows.from_points(dets.centers_uv_px, (w, h), weights=dets.confidence)
        t2 = time.perf_counter()
        lat["fit"] = (t2 - t1) * 1000
        meas = None
        if rows is not None and rows.confidence >= cfg.min_confidence:
            v = int(np.clip(round(cfg.eval_v_frac * h - 0.5), 0, h - 1))
            c, d = float(rows.center_u_px[v]), float(rows.spacing_px[v])
            if math.isfinite(c) and math.isfinite(d) and d > 0:
                u_imp = cfg.implement_u_frac * w
                offset_mm = (u_imp - c) * cfg.row_spacing_mm / d
                # row k sits k spacings right of row 0, so its offset is offset_0 − k·s: while tracking, follow the
                # row the filter expects instead of whichever is nearest the image centre in this frame
                pred = self.filter.predicted()
                if pred is not None:
                    k = round((offset_mm - pred[0]) / cfg.row_spacing_mm)
                    offset_mm -= k * cfg.row_spacing_mm
                heading = curvature = math.nan
                if cfg.hfov_deg is not None:
                    fx = (w / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
                    if np.all(np.isfinite(rows.vanishing_point_uv_px)):
                        heading = math.degrees(math.atan((rows.vanishing_point_uv_px[0] - w / 2) / fx))
                    # the rows' ground curvature at the evaluation row, from the image model's curvature term
                    curvature = rows.ground_curvature_per_spacing(v, fx) * 1000.0 / cfg.row_spacing_mm
                n_rows = int(np.sum(np.any(np.isfinite(rows.u_px), axis=0)))
                confidence, n_target = image_rows_confidence(rows, dets.centers_uv_px)
                meas = OffsetMeasurement(offset_mm, heading, confidence, n_target, n_rows, math.nan,
                                         curvature_1pm=curvature)
        if meas is None:
            return no_measurement(NO_ROWS, dets, "no rows found in the image", rows)
        out = self.filter.step(time_s, meas)
        lat["filter"] = (time.perf_counter() - t2) * 1000
        return FrameResult(index, time_s, OK, dets, None, None, meas, out, None, lat, out.reason, rows)
