"""Image-space offset mode reports the rows' ground curvature from the image model when the focal length is known."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cropline.detect.base import Detections
from cropline.offset.image_space import ImageSpaceConfig, ImageSpacePipeline

FOCAL_PX, PITCH_DEG, HEIGHT_M, SPACING_M = 300.0, 25.0, 1.2, 0.45
W, H = 320, 240


def plant_centres(curvature_1pm: float) -> np.ndarray:
    """Plants every 0.15 m along ground rows ``X_k = 0.1 + k·0.45 + 0.02·Y + ½·κ·Y²`` (m), projected by a pinhole
    camera (focal 300 px, pitched down 25°, 1.2 m up, principal point at the image centre), as ``(u, v)`` px."""
    pitch = math.radians(PITCH_DEG)
    y = np.arange(1.2, 20.0, 0.15)
    z = y * math.cos(pitch) + HEIGHT_M * math.sin(pitch)
    v = H / 2 + FOCAL_PX * (HEIGHT_M * math.cos(pitch) - y * math.sin(pitch)) / z
    pts = []
    for k in range(-12, 13):
        x = 0.1 + k * SPACING_M + 0.02 * y + 0.5 * curvature_1pm * y * y
        u = W / 2 + FOCAL_PX * x / z
        keep = (u >= 0) & (u < W) & (v >= 15) & (v < H)
        pts.append(np.column_stack([u[keep], v[keep]]))
    return np.concatenate(pts)


class RenderedRows:
    """A detector that sees the plants of :func:`plant_centres`: discs in the mask, one box per plant."""

    names = ("maize",)

    def __init__(self, curvature_1pm: float) -> None:
        self.centres = plant_centres(curvature_1pm)
        self.mask = np.zeros((H, W), np.float32)
        for u, v in self.centres:
            # plants grow with nearness: a disc of a tenth of the local spacing
            cv2.circle(self.mask, (int(u), int(v)), max(1, int(0.04 * (v + 20))), 1.0, -1)

    def analyse(self, image_bgr: np.ndarray) -> SimpleNamespace:
        c = self.centres
        boxes = np.column_stack([c[:, 0] - 2, c[:, 1] - 2, c[:, 0] + 2, c[:, 1] + 2])
        dets = Detections(boxes, np.full(len(c), 0.9), np.zeros(len(c), dtype=np.int64))
        return SimpleNamespace(mask=self.mask, detections=dets)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        return self.analyse(image_bgr).detections


def soil() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.clip(np.array([60, 90, 130]) + rng.normal(0, 8, (H, W, 3)), 0, 255).astype(np.uint8)


def measure(curvature_1pm: float, hfov_deg: float | None):
    cfg = ImageSpaceConfig(row_spacing_mm=SPACING_M * 1000, hfov_deg=hfov_deg, eval_v_frac=0.6)
    result = ImageSpacePipeline(RenderedRows(curvature_1pm), cfg).process(soil(), 0.0, 0)
    assert result.status == "ok" and result.measurement is not None
    return result


HFOV = math.degrees(2 * math.atan(W / 2 / FOCAL_PX))


@pytest.mark.parametrize("curvature_1pm", [0.02, -0.015])
def test_curved_rows_give_their_ground_curvature(curvature_1pm):
    result = measure(curvature_1pm, HFOV)
    assert result.image_rows.curve_terms >= 1
    assert result.measurement.curvature_1pm == pytest.approx(curvature_1pm, rel=0.2)  # measured within 9 %


def test_straight_rows_report_zero_and_no_focal_length_reports_nothing():
    straight = measure(0.0, HFOV)
    assert straight.image_rows.curve_terms == 0 and straight.measurement.curvature_1pm == 0.0
    unknown = measure(0.02, None)  # no focal length: no metric curvature (not a claim of straight rows)
    assert math.isnan(unknown.measurement.curvature_1pm) and math.isnan(unknown.measurement.heading_deg)
