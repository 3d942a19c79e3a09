"""Confidence means evidence: one plant is never trusted, a normal frame is (see ``evidence_confidence``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cropline.detect.base import Detections
from cropline.detect.classical import ClassicalDetector
from cropline.geometry.frames import RowLineTractor
from cropline.offset.image_space import ImageSpacePipeline
from cropline.offset.measure import evidence_confidence, fit_confidence
from cropline.rows.fit import FittedRow, RowFit, RowFitConfig

HANDOFF_MIN_CONFIDENCE = 0.2  # HandOff.min_confidence's default


def _row(k: int, n: int, rms: float = 10.0, x0: float | None = None) -> FittedRow:
    return FittedRow(k, RowLineTractor(600.0 * k if x0 is None else x0, 0.0), n, rms)


def _fit(*rows: FittedRow) -> RowFit:
    n = sum(r.n_points for r in rows)
    return RowFit("joint", tuple(rows), np.zeros(n, dtype=np.int64), np.ones(n, dtype=bool))


def test_formula_values() -> None:
    assert evidence_confidence(1.0, 1, 0) == pytest.approx((1 - math.exp(-1 / 6)) * 0.5)
    assert evidence_confidence(1.0, 1, 10_000) < HANDOFF_MIN_CONFIDENCE  # one plant never passes
    assert evidence_confidence(1.0, 3, 0) < HANDOFF_MIN_CONFIDENCE  # three plants alone on one line
    assert evidence_confidence(1.0, 25, 50) > 0.9
    assert evidence_confidence(1.0, 25, 50, agreement=0.0) == pytest.approx(evidence_confidence(1.0, 25, 0))
    for bad in (math.nan, math.inf, "x", None):
        assert evidence_confidence(bad, 25, 50) == 0.0
        assert evidence_confidence(1.0, bad, 50) == 0.0
    assert 0.0 <= evidence_confidence(7.0, 10**9, 10**9, 3.0) <= 1.0


def test_ground_plane_fit_confidence() -> None:
    cfg = RowFitConfig()
    assert fit_confidence(_fit(_row(0, 1)), cfg) < HANDOFF_MIN_CONFIDENCE
    normal = fit_confidence(_fit(_row(-1, 25), _row(0, 25), _row(1, 25)), cfg)
    assert normal > 0.5
    assert fit_confidence(_fit(_row(0, 25, rms=math.nan)), cfg) == 0.0  # a residual nobody knows vouches for nothing
    assert fit_confidence(_fit(_row(0, 25, rms=90.0)), cfg) < 0.5 * fit_confidence(_fit(_row(0, 25)), cfg) + 1e-9
    # neighbours at the wrong spacing (independent fits that disagree) count for little
    off = fit_confidence(_fit(_row(-1, 25, x0=-300.0), _row(0, 25), _row(1, 25, x0=300.0)), cfg)
    assert off < 0.6 * normal
    assert fit_confidence(_fit(_row(1, 25)), cfg) == 0.0  # no target row


def _soil(seed: int = 0) -> np.ndarray:
    return np.clip(np.random.default_rng(seed).normal((60, 90, 120), 6, (480, 640, 3)), 0, 255).astype(np.uint8)


def _field_frame() -> np.ndarray:
    img = _soil()
    for k in range(-3, 4):
        ub = 340 + 230 * k
        for z in np.arange(0, 1, 0.045):
            s = 1 / (1 + 4 * z)
            cv2.circle(img, (int(320 + (ub - 320) * s), int(-150 + 630 * s)), max(2, int(14 * s)), (40, 150, 50), -1)
    return img


def test_normal_synthetic_frame_is_confident() -> None:
    pipe = ImageSpacePipeline(ClassicalDetector())
    for i in range(3):
        r = pipe.process(_field_frame(), i / 30, i)
    assert r.status == "ok" and r.output.state == "tracking"
    assert r.measurement.confidence > 0.5 and r.measurement.n_points >= 5


class OneBlob:
    """A detector whose vegetation mask is one plant: the row detector's comb contrast alone is 1.0 here."""

    names = ("maize",)

    def analyse(self, image_bgr: np.ndarray) -> SimpleNamespace:
        mask = np.zeros(image_bgr.shape[:2], np.float32)
        mask[280:320, 310:350] = 1.0
        dets = Detections(np.array([[310.0, 280.0, 350.0, 320.0]]), np.array([0.95]), np.zeros(1, dtype=np.int64))
        return SimpleNamespace(mask=mask, detections=dets)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        return self.analyse(image_bgr).detections


def test_one_plant_is_not_trusted() -> None:
    pipe = ImageSpacePipeline(OneBlob())
    r = pipe.process(_soil(), 0.0, 0)
    assert r.image_rows is not None and r.image_rows.confidence > 0.9  # what used to be reported
    assert r.measurement is not None and r.measurement.confidence < HANDOFF_MIN_CONFIDENCE
    assert r.output.state == "lost"  # too weak to acquire


def test_structure_factor_ramps_from_no_rows_to_rows() -> None:
    from dataclasses import replace

    from cropline.offset.measure import NO_ROWS_CONTRAST, ROWS_CONTRAST, structure_factor

    assert structure_factor(0.0) == structure_factor(NO_ROWS_CONTRAST) == 0.0
    assert structure_factor(ROWS_CONTRAST) == structure_factor(1.0) == 1.0
    assert structure_factor((NO_ROWS_CONTRAST + ROWS_CONTRAST) / 2) == pytest.approx(0.5)
    assert structure_factor(math.nan) == 1.0  # a fit that did not measure it (built by hand) keeps its confidence
    cfg = RowFitConfig()
    normal = _fit(_row(-1, 25), _row(0, 25), _row(1, 25))
    assert fit_confidence(replace(normal, row_contrast=0.05), cfg) == 0.0
    assert fit_confidence(replace(normal, row_contrast=0.7), cfg) == fit_confidence(normal, cfg)


def _scatter_frame(seed: int) -> np.ndarray:
    """Seedlings too small to tell from the weeds: the same green discs as :func:`_field_frame`'s, anywhere."""
    img = _soil(seed)
    rng = np.random.default_rng(seed)
    for _ in range(150):
        v = rng.uniform(200, 480)
        s = (v + 150) / 630
        cv2.circle(img, (int(rng.uniform(0, 640)), int(v)), max(2, int(14 * s)), (40, 150, 50), -1)
    return img


def test_image_space_scatter_gives_no_offset_to_act_on() -> None:
    """Without a calibration too: a comb laid over scattered plants is not a measurement the hand-off acts on
    (rendered stage-V1 drives: 47 and 82 of 120 frames were, with offsets unsupported by any row)."""
    from cropline.offset.image_space import image_row_contrast

    pipe = ImageSpacePipeline(ClassicalDetector())
    acted, contrast = 0, []
    for i in range(30):
        r = pipe.process(_scatter_frame(i), i / 30, i)
        if r.image_rows is not None:
            contrast.append(image_row_contrast(r.image_rows, r.detections.centers_uv_px))
        acted += r.output.state == "tracking" and r.output.confidence >= HANDOFF_MIN_CONFIDENCE
    # the comb chooses its spacing too here, so scatter reaches 0.27 now and then (median 0.15)
    assert np.median(contrast) < 0.2
    assert acted <= 2  # 7 of 30 without the structure factor
    rows = ImageSpacePipeline(ClassicalDetector())
    for i in range(3):
        r = rows.process(_field_frame(), i / 30, i)
    assert image_row_contrast(r.image_rows, r.detections.centers_uv_px) > 0.5
