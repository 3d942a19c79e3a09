"""mAP, P/R and counting metrics against hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.engine.evaluate import (
    CountEvaluator,
    DetectionEvaluator,
    average_precision_101,
    count_errors,
    match_detections,
    match_points,
    plot_pr_curve,
)

GT = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], dtype=float)


def _evaluate(images, names=("a",)):
    ev = DetectionEvaluator(names)
    for pred, conf, pcls, gt, gcls in images:
        ev.process(np.asarray(pred, float), np.asarray(conf, float), np.asarray(pcls), np.asarray(gt, float),
                   np.asarray(gcls))
    return ev.evaluate()


def test_perfect_predictions_score_one():
    rng = np.random.default_rng(0)
    images = []
    for _ in range(5):
        xy = rng.uniform(0, 200, (6, 2))
        gt = np.column_stack((xy, xy + rng.uniform(5, 40, (6, 2))))
        cls = rng.integers(0, 3, 6)
        images.append((gt, rng.uniform(0.3, 1, 6), cls, gt, cls))
    m = _evaluate(images, names=("a", "b", "c"))
    assert m.map50 == 1.0 and m.map50_95 == 1.0
    assert m.precision == 1.0 and m.recall == 1.0


def test_crafted_case_has_known_101_point_ap():
    # Ranked: TP (0.9), FP (0.8), TP (0.7) over 2 GT. Precision envelope: 1.0 up to recall 0.5, then 2/3.
    # COCO 101-point: recall levels 0.00..0.50 (51 levels) get 1.0, 0.51..1.00 (50 levels) get 2/3.
    pred = [[0, 0, 10, 10], [50, 50, 60, 60], [20, 20, 30, 30]]
    m = _evaluate([(pred, [0.9, 0.8, 0.7], [0, 0, 0], GT, [0, 0])])
    expected = (51 * 1.0 + 50 * 2 / 3) / 101
    assert m.map50 == pytest.approx(expected)
    assert m.map50_95 == pytest.approx(expected)  # exact boxes: the same at every IoU threshold
    assert m.precision == pytest.approx(2 / 3) and m.recall == 1.0  # best F1 (0.8) keeps all three


def test_iou_thresholds_count_separately():
    # One box with IoU exactly 0.6 to its GT: a TP at 0.50, 0.55, 0.60 and a miss at 0.65..0.95.
    gt = np.array([[0, 0, 10, 10]], float)
    pred = np.array([[0, 0, 10, 6]], float)  # intersection 60, union 100
    m = _evaluate([(pred, [0.9], [0], gt, [0])])
    assert m.map50 == 1.0
    assert m.map50_95 == pytest.approx(3 / 10)


def test_duplicates_and_other_classes_are_false_positives():
    gt = np.array([[0, 0, 10, 10]], float)
    pred = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10]], float)
    correct = match_detections(pred, np.array([0.5, 0.9, 0.7]), np.array([0, 0, 1]), gt, np.array([0]))
    # The most confident same-class box wins; the duplicate and the other-class box do not match.
    assert correct[:, 0].tolist() == [False, True, False]


def test_missing_detections_and_classes_without_ground_truth():
    # Class 0 fully missed (AP 0); class 1 has no GT so it is left out of the mean; class 2 perfect.
    gt = np.array([[0, 0, 10, 10], [40, 40, 50, 50]], float)
    m = _evaluate([(np.array([[40, 40, 50, 50], [80, 80, 90, 90]], float), [0.9, 0.8], [2, 1], gt, [0, 2])],
                  names=("a", "b", "c"))
    assert np.isnan(m.ap[1]).all()
    assert m.ap[0, 0] == 0.0 and m.ap[2, 0] == 1.0
    assert m.map50 == pytest.approx(0.5)


def test_ap_of_empty_curve_is_zero():
    assert average_precision_101(np.zeros(0), np.zeros(0)) == 0.0
    m = _evaluate([(np.zeros((0, 4)), [], [], GT, [0, 0])])
    assert m.map50 == 0.0 and m.recall == 0.0


def test_point_hits_and_counts():
    points = np.array([[5, 5], [25, 25], [26, 26], [90, 90]], float)
    boxes = np.array([[0, 0, 10, 10], [20, 20, 30, 30], [21, 21, 31, 31], [60, 60, 70, 70]], float)
    match = match_points(boxes, np.array([0.9, 0.8, 0.7, 0.6]), points)
    # Box 1 (centre 25,25) takes point 1; box 2 (centre 26,26) takes the remaining point 2; box 3 hits nothing.
    assert match.tolist() == [0, 1, 2, -1]
    ev = CountEvaluator(count_conf=0.65)  # box 3 (0.6) is below the counting threshold
    ev.process("plot1_a", boxes, np.array([0.9, 0.8, 0.7, 0.6]), points)
    ev.process("plot1_b", np.zeros((0, 4)), np.zeros(0), np.array([[1, 1], [2, 2]], float))
    c = ev.evaluate()
    assert c.true_counts.tolist() == [4, 2] and c.predicted_counts.tolist() == [3, 0]
    assert c.mae == pytest.approx(1.5) and c.rmse == pytest.approx(np.sqrt((1 + 4) / 2)) and c.bias == -1.5
    assert c.hit_precision == 1.0 and c.hit_recall == pytest.approx(3 / 6)


def test_count_errors_known_values():
    mae, rmse, bias = count_errors([10, 20, 30], [12, 17, 30])
    assert (mae, rmse, bias) == pytest.approx((5 / 3, np.sqrt(13 / 3), -1 / 3))


def test_pr_curve_png(tmp_path):
    m = _evaluate([([[0, 0, 10, 10], [50, 50, 60, 60]], [0.9, 0.8], [0, 0], GT, [0, 0])])
    path = plot_pr_curve(m, tmp_path / "pr.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
