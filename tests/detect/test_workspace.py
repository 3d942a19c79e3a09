"""Scratch arrays reused across frames (cropline.detect.workspace): results never alias them."""

from __future__ import annotations

import threading

import cv2
import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.detect.workspace import work_buffer
from cropline.rows.points import mask_points_uv


def _scene(seed: int, h: int = 240, w: int = 320) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal((70, 95, 120), 8, (h, w, 3)), 0, 255).astype(np.uint8)
    for u, v in rng.uniform((10, 10), (w - 10, h - 10), (25, 2)):
        cv2.circle(img, (int(u), int(v)), int(rng.integers(3, 9)), (50, 150, 70), -1)
    return img


def test_same_array_per_name_shape_and_dtype_and_per_thread():
    a = work_buffer("t", (4, 5), np.float32)
    assert work_buffer("t", (4, 5), np.float32) is a
    assert work_buffer("t", (4, 6), np.float32) is not a
    assert work_buffer("t", (4, 5), np.float64) is not a
    assert work_buffer("u", (4, 5), np.float32) is not a
    other = []
    thread = threading.Thread(target=lambda: other.append(work_buffer("t", (4, 5), np.float32)))
    thread.start()
    thread.join()
    assert other[0] is not a


def test_results_of_one_frame_survive_the_next():
    det = ClassicalDetector()
    first, second = _scene(1), _scene(2)
    kept = det.analyse(first)
    mask, boxes, conf = kept.mask.copy(), kept.detections.xyxy_px.copy(), kept.detections.confidence.copy()
    points = mask_points_uv(kept.mask, kept.detections.xyxy_px)
    points_copy = points.copy()
    det.analyse(second)
    mask_points_uv(det.mask(second), boxes)
    np.testing.assert_array_equal(kept.mask, mask)
    np.testing.assert_array_equal(kept.detections.xyxy_px, boxes)
    np.testing.assert_array_equal(kept.detections.confidence, conf)
    np.testing.assert_array_equal(points, points_copy)
    again = det.analyse(first)  # and a frame analysed again gives the same result
    np.testing.assert_array_equal(again.detections.xyxy_px, boxes)
    np.testing.assert_array_equal(again.detections.confidence, conf)
    np.testing.assert_array_equal(mask_points_uv(again.mask, again.detections.xyxy_px), points_copy)
