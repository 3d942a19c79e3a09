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


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/maize_uav is not present")
@pytest.mark.parametrize("flip", ["lr", "ud"])
def test_flip_augmentation_is_equivariant_and_finds_the_plants(flip):
    """``augment=(flip,)`` runs the network on the input and its mirror and merges both: on a mirrored image it
    must give the mirrored boxes (the two passes swap), which fails if the flipped pass's boxes were mapped back
    wrongly. The crop is a multiple of the stride, so the letterbox adds no padding to break the symmetry."""
    image = read_image_bgr(DATA / "images" / "500012.jpg")[:384, :512].copy()
    points = read_points(DATA / "points" / "500012.txt")
    points = points[(points[:, 0] < 512) & (points[:, 1] < 384)]
    axis = 1 if flip == "lr" else 0
    plain = YoloDetector.from_checkpoint(REPO / "weights" / "yolov5n-maize.pt", threads=1, conf_threshold=0.3)
    aug = YoloDetector.from_checkpoint(REPO / "weights" / "yolov5n-maize.pt", threads=1, conf_threshold=0.3,
                                       augment=(flip,))
    a, b = aug(image), aug(np.ascontiguousarray(np.flip(image, axis)))
    assert len(a) == len(b) > 0
    size = image.shape[axis]
    mirrored = b.xyxy_px.copy()
    lo, hi = (0, 2) if flip == "lr" else (1, 3)
    mirrored[:, [lo, hi]] = size - b.xyxy_px[:, [hi, lo]]
    nearest = np.abs(a.xyxy_px[:, None, :] - mirrored[None]).max(axis=2).min(axis=1)
    assert nearest.max() < 0.01, nearest.max()
    # and it is a detector of plants: as many point hits as the plain pass, within a few
    hits = (match_points(a.xyxy_px, a.confidence, points) >= 0).sum()
    plain_hits = (match_points(plain(image).xyxy_px, plain(image).confidence, points) >= 0).sum()
    assert hits >= plain_hits - 2 and hits >= 0.8 * len(points), (hits, plain_hits, len(points))


def test_unknown_flips_are_refused():
    from cropline.models.yolo import build_model

    with pytest.raises(ValueError, match="augment"):
        YoloDetector(build_model("yolov5n", num_classes=1, img_size=64), ("maize",), 64, augment=("diagonal",))
