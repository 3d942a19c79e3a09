"""The mAP evaluator against pycocotools (COCO's own code) on real predictions of the shipped detector.

Dev-only: skipped where pycocotools is not installed (it is in the [dev] extra). maxDets = 300, as the
project's evaluator keeps up to 300 boxes per image.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from cropline.datasets.coco import coco_document
from cropline.datasets.formats import read_yolo_labels, yolo_to_boxes
from cropline.datasets.images import read_image_bgr
from cropline.detect.nms import NmsConfig
from cropline.detect.yolo import YoloDetector
from cropline.engine.evaluate import DetectionEvaluator

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "datasets" / "sample_drone"


def test_map_equals_pycocotools_on_real_predictions() -> None:
    coco_mod = pytest.importorskip("pycocotools.coco")
    cocoeval = pytest.importorskip("pycocotools.cocoeval")
    detector = YoloDetector.from_checkpoint(REPO / "weights" / "yolov5n-maize.pt",
                                            nms=NmsConfig(conf_threshold=0.001, iou_threshold=0.6, max_det=300))
    ours = DetectionEvaluator(detector.names)
    entries, records = [], []
    for path in sorted((SAMPLE / "images").iterdir()):
        image = read_image_bgr(path)
        gt = yolo_to_boxes(read_yolo_labels(SAMPLE / "labels" / f"{path.stem}.txt"), (image.shape[1], image.shape[0]))
        det = detector(image)
        ours.process(det.xyxy_px, det.confidence, det.class_id, gt.xyxy_px, gt.class_id)
        entries.append((path.name, gt))
        image_id = len(entries)  # coco_document numbers images from 1
        records += [{"image_id": image_id, "category_id": int(c) + 1, "bbox": [x1, y1, x2 - x1, y2 - y1],
                     "score": float(p)}  # full precision: the same numbers the evaluator saw
                    for (x1, y1, x2, y2), p, c in zip(det.xyxy_px.tolist(), det.confidence, det.class_id,
                                                      strict=True)]
    mine = ours.evaluate()
    truth = coco_document(entries, detector.names)
    results = records
    assert results, "the shipped detector found nothing on the sample"
    with contextlib.redirect_stdout(io.StringIO()):
        gt_api = coco_mod.COCO()
        gt_api.dataset = truth
        gt_api.createIndex()
        dt_api = gt_api.loadRes(results)
        ev = cocoeval.COCOeval(gt_api, dt_api, "bbox")
        ev.params.maxDets = [1, 10, 300]
        ev.evaluate()
        ev.accumulate()
    # precision[T, R, K, A, M]: all areas (A=0), maxDets = 300 (M=2); summarize() would use 100
    prec = ev.eval["precision"][:, :, :, 0, 2]
    coco_map50_95 = float(np.mean(prec[prec > -1]))
    coco_map50 = float(np.mean(prec[0][prec[0] > -1]))
    assert abs(mine.map50_95 - coco_map50_95) < 1e-9, (mine.map50_95, coco_map50_95)
    assert abs(mine.map50 - coco_map50) < 1e-9, (mine.map50, coco_map50)
    assert 0 < coco_map50 <= 1
