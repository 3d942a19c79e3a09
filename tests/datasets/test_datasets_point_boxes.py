"""Point labels → boxes: the ExG rule finds the plant (tighter than any fixed square), fixed rules are exact."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.datasets.boxes import iou_xyxy
from cropline.datasets.point_boxes import PointBoxRule, boxes_from_points
from cropline.errors import ConfigError
from cropline.synth.drone import DroneSpec, image_rng, render_drone_image

SPEC = DroneSpec(width_px=384, height_px=384)


def _mean_iou(rule: PointBoxRule, n_images: int = 6) -> tuple[float, float]:
    ious, found = [], []
    for i in range(n_images):
        scene = render_drone_image(SPEC, image_rng(11, i))
        made = boxes_from_points(scene.uv_px, (384, 384), rule, scene.image_bgr)
        ious.append(np.diag(iou_xyxy(scene.boxes.xyxy_px, made.boxes.xyxy_px)))
        found.append(made.estimated)
    return float(np.concatenate(ious).mean()), float(np.concatenate(found).mean())


def test_exg_boxes_beat_every_fixed_square_on_synthetic_truth():
    exg_iou, exg_found = _mean_iou(PointBoxRule(method="exg"))
    best_fixed = max(_mean_iou(PointBoxRule(method="fixed-px", size_px=s))[0] for s in (14, 20, 26, 32))
    assert exg_found > 0.95
    assert exg_iou > 0.6
    assert exg_iou > best_fixed + 0.05


def test_fixed_rules_give_the_stated_square_clipped_to_the_image():
    uv = np.array([[50.0, 40], [2, 3]])
    made = boxes_from_points(uv, (100, 80), PointBoxRule(method="fixed-px", size_px=20))
    np.testing.assert_allclose(made.boxes.xyxy_px, [[40, 30, 60, 50], [0, 0, 12, 13]])
    assert not made.estimated.any()
    mm = boxes_from_points(uv[:1], (100, 80), PointBoxRule(method="fixed-mm", size_mm=66, gsd_mm_per_px=3.3))
    np.testing.assert_allclose(mm.boxes.wh_px, [[20, 20]])


def test_exg_falls_back_to_the_square_where_there_is_no_vegetation():
    soil = np.full((100, 100, 3), (60, 70, 90), np.uint8)
    soil[40:60, 10:30] = (60, 160, 70)  # one green plant
    made = boxes_from_points(np.array([[20.0, 50], [80, 80]]), (100, 100), PointBoxRule(size_px=10), soil)
    np.testing.assert_allclose(made.boxes.xyxy_px[0], [9, 39, 31, 61])  # 20×20 plant + 1 px pad
    np.testing.assert_allclose(made.boxes.xyxy_px[1], [75, 75, 85, 85])
    assert made.estimated.tolist() == [True, False]


def test_exg_keeps_touching_neighbours_apart():
    img = np.full((60, 120, 3), (60, 70, 90), np.uint8)
    img[20:40, 20:100] = (60, 160, 70)  # one green strip covering two plants
    made = boxes_from_points(np.array([[40.0, 30], [80, 30]]), (120, 60), PointBoxRule(), img)
    left, right = made.boxes.xyxy_px
    assert left[2] <= 62 and right[0] >= 58  # split at the Voronoi boundary u = 60


def test_bad_rules_are_config_errors():
    with pytest.raises(ConfigError, match="gsd"):
        PointBoxRule(method="fixed-mm")
    with pytest.raises(ConfigError, match="unknown method"):
        PointBoxRule(method="round")
    with pytest.raises(ConfigError, match="unknown keys"):
        PointBoxRule.from_dict({"size": 3})
