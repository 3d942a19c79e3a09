"""The mask anchor (``mask_points_uv``): all boxes at once must give what cropping box by box gives."""

from __future__ import annotations

import cv2
import numpy as np

from cropline.rows.points import mask_points_uv


def _per_box(mask: np.ndarray, boxes: np.ndarray, ridge_fraction: float = 0.7) -> np.ndarray:
    """The definition, one crop per box: weighted centroid of the distance transform at or above
    ``ridge_fraction`` of the crop's maximum; the box centre where the crop has no mask."""
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)
    h, w = mask.shape
    out = []
    for u1, v1, u2, v2 in boxes:
        a, b = max(int(u1), 0), max(int(v1), 0)
        c, d = min(int(np.ceil(u2)) + 1, w), min(int(np.ceil(v2)) + 1, h)
        roi = dist[b:max(d, b), a:max(c, a)].astype(np.float64)  # a box left of or above the image is empty
        peak = roi.max() if roi.size else 0.0
        if peak <= 0:
            out.append(((u1 + u2) / 2, (v1 + v2) / 2))
            continue
        vv, uu = np.nonzero(roi >= np.float32(ridge_fraction * peak))
        wt = roi[vv, uu]
        out.append((a + (uu * wt).sum() / wt.sum() + 0.5, b + (vv * wt).sum() / wt.sum() + 0.5))
    return np.array(out).reshape(-1, 2)


def _scene() -> np.ndarray:
    mask = np.zeros((120, 160), np.uint8)
    cv2.circle(mask, (30, 30), 9, 1, -1)
    cv2.ellipse(mask, (90, 40), (20, 8), 30, 0, 360, 1, -1)
    cv2.line(mask, (20, 110), (150, 70), 1, 6)  # a row: its pieces' boxes overlap each other and the plants
    mask[100:120, 140:160] = 1  # touching the image corner
    return mask.astype(bool)


def test_all_boxes_at_once_equal_box_by_box():
    mask = _scene()
    rng = np.random.default_rng(0)
    corner = rng.uniform(-10, 150, (200, 2))
    size = rng.uniform(0.5, 40, (200, 2))
    boxes = np.column_stack((corner, corner + size))
    boxes = np.vstack((boxes, [[20, 20, 41, 41], [70, 30, 111, 51], [139.5, 99.2, 160, 120],
                               [0, 0, 160, 120], [5, 5, 6, 6], [159, 119, 160, 120], [170, 130, 180, 140],
                               [-20, 10, -5, 30]]))
    got = mask_points_uv(mask, boxes)
    np.testing.assert_allclose(got, _per_box(mask, boxes), atol=1e-4)


def test_box_without_mask_falls_back_to_its_centre_and_no_boxes_give_no_points():
    mask = _scene()
    boxes = np.array([[120.0, 5.0, 130.0, 12.0], [200.0, 10.0, 210.0, 20.0]])  # empty; outside the image
    np.testing.assert_array_equal(mask_points_uv(mask, boxes), [[125.0, 8.5], [205.0, 15.0]])
    assert mask_points_uv(mask, np.zeros((0, 4))).shape == (0, 2)


def test_a_disc_points_at_its_centre():
    mask = np.zeros((60, 60), bool)
    cv2.circle(mask.view(np.uint8), (25, 32), 8, 1, -1)
    point = mask_points_uv(mask, np.array([[17.0, 24.0, 34.0, 41.0]]))[0]
    np.testing.assert_allclose(point, [25.5, 32.5], atol=0.05)


def test_points_on_a_working_resolution_mask_map_back_to_the_image():
    """A half-size mask (as ``ClassicalDetector(work_scale=0.5)`` keeps) gives the full mask's points, in image
    pixels, within the working pixel: the boxes are scaled onto it and the points back."""
    full = np.zeros((240, 320), np.uint8)
    centres = [(60.0, 50.0), (200.0, 120.0), (120.0, 200.0)]
    for u, v in centres:  # pixel centres at integer + 0.5: the circle's centre pixel is (u - 0.5, v - 0.5)
        cv2.circle(full, (int(u - 0.5), int(v - 0.5)), 14, 1, -1)
    half = cv2.resize(full, (160, 120), interpolation=cv2.INTER_AREA) >= 1
    boxes = np.array([[u - 16, v - 16, u + 16, v + 16] for u, v in centres])
    at_full = mask_points_uv(full.astype(bool), boxes)
    at_half = mask_points_uv(half, boxes, mask_scale_uv=(0.5, 0.5))
    assert np.abs(at_full - np.array(centres)).max() < 0.6
    assert np.abs(at_half - at_full).max() < 1.0
    # a box on no mask keeps its centre, in image pixels
    empty = mask_points_uv(half, np.array([[250.0, 10.0, 270.0, 30.0]]), mask_scale_uv=(0.5, 0.5))
    np.testing.assert_allclose(empty, [[260.0, 20.0]])
