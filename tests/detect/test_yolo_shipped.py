"""The shipped weights on real drone plots they were not trained on (maize_uav test split)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cropline.datasets.formats import read_points
from cropline.datasets.images import read_image_bgr
from cropline.datasets.stitch import stitch_detections
from cropline.datasets.tiling import TileGrid
from cropline.detect.yolo import YoloDetector
from cropline.engine.evaluate import match_points

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / ".." / "shared" / "data" / "maize_uav"
#: Plots of the recipe's test split (seed 0), never seen in training.
TEST_PLOTS = ("500012", "500019", "500020")



@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/maize_uav is not present")
@pytest.mark.parametrize("weights", ["yolov5n-maize.pt", "tia-yolov5n-maize.pt"])
def test_shipped_weights_count_held_out_plots(weights):
    detector = YoloDetector.from_checkpoint(REPO / "weights" / weights, conf_threshold=0.3)
    for plot in TEST_PLOTS:
        image = read_image_bgr(DATA / "images" / f"{plot}.jpg")
        points = read_points(DATA / "points" / f"{plot}.txt")
        windows = TileGrid(rows=1, cols=4).windows((image.shape[1], image.shape[0]))
        det = stitch_detections([detector(windows.crop(image, i)) for i in range(len(windows))], windows)
        hits = match_points(det.xyxy_px, det.confidence, points) >= 0
        # Measured when shipped (conf 0.3): count errors 0-5 plants of 80-83, hit recall and precision >= 0.92.
        assert abs(len(det) - len(points)) <= 0.12 * len(points), (plot, len(det), len(points))
        assert hits.sum() / len(points) >= 0.85 and hits.mean() >= 0.85, (plot, hits.sum(), len(points))
        assert np.all(det.xyxy_px[:, 2] <= image.shape[1])
