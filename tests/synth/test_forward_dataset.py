"""`cropline synth forward-dataset`: a YOLO dataset of forward views whose boxes hold the rendered plants."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.formats import load_dataset_yaml, read_yolo_labels, yolo_to_boxes


def test_forward_dataset_boxes_hold_green_plants(tmp_path: Path) -> None:
    out = tmp_path / "fwd"
    r = CliRunner().invoke(cli, ["synth", "forward-dataset", "--out", str(out), "-n", "5", "--seed", "1",
                                 "--max-side-px", "400", "--val-fraction", "0.2", "--no-progress"])
    assert r.exit_code == 0, r.output
    spec = load_dataset_yaml(out / "dataset.yaml")
    assert spec.names == ("maize",) and len(spec.images("train")) == 4 and len(spec.images("val")) == 1
    views = list(csv.DictReader(open(out / "views.csv")))
    assert len(views) == 5 and len({(v["width_px"], v["fx_px"], v["pitch_deg"]) for v in views}) == 5  # all differ
    coverage = []
    for image_path in spec.images("train"):
        img = cv2.imread(str(image_path)).astype(float)
        green = (2 * img[..., 1] - img[..., 0] - img[..., 2]) > 15
        label = out / "labels" / "train" / f"{image_path.stem}.txt"
        boxes = yolo_to_boxes(read_yolo_labels(label), (img.shape[1], img.shape[0]))
        for x1, y1, x2, y2 in boxes.xyxy_px:
            coverage.append(green[int(y1):int(np.ceil(y2)), int(x1):int(np.ceil(x2))].mean())
        side = np.minimum(boxes.xyxy_px[:, 2] - boxes.xyxy_px[:, 0], boxes.xyxy_px[:, 3] - boxes.xyxy_px[:, 1])
        assert np.all(side >= 4.0 - 1e-6)
    # the boxes are where the plants are: well above the image's green share, and rarely empty
    assert np.median(coverage) > 0.3 and np.mean(np.asarray(coverage) < 0.02) < 0.1
    again = CliRunner().invoke(cli, ["synth", "forward-dataset", "--out", str(tmp_path / "fwd2"), "-n", "5",
                                     "--seed", "1", "--max-side-px", "400", "--val-fraction", "0.2", "--no-progress"])
    assert again.exit_code == 0
    first = sorted((out / "labels" / "train").iterdir())[0]
    assert first.read_text() == (tmp_path / "fwd2" / "labels" / "train" / first.name).read_text()  # deterministic


def test_far_field_is_cut_below_the_smallest_plant() -> None:
    """crop_far keeps only the near field, where every maize plant is labelled; keep_far keeps the whole view."""
    from cropline.synth.forward_dataset import ForwardDatasetSpec, random_view, render_view

    spec = ForwardDatasetSpec(n_images=1, seed=3, max_side_px=320, min_box_px=8.0)
    rng = np.random.default_rng(3)
    for _ in range(10):  # as the dataset builder does: a view whose near field is a sliver is drawn again
        view = random_view(rng, spec, 0)
        near, near_boxes = render_view(view, 8.0, crop_far=True)
        h = view.camera.intrinsics.height_px
        if near.shape[0] >= 0.3 * h:
            break
    full, full_boxes = render_view(view, 8.0, crop_far=False)
    assert full.shape[0] == h and near.shape[0] < h and near.shape[1] == full.shape[1]
    cut = h - near.shape[0]
    assert np.array_equal(near, full[cut:])  # the near field is the bottom of the same picture
    sides = np.minimum(np.diff(near_boxes.xyxy_px[:, [0, 2]]), np.diff(near_boxes.xyxy_px[:, [1, 3]]))
    assert len(near_boxes.xyxy_px) > 0 and np.all(sides >= 8.0 - 1e-9)
    assert np.all(near_boxes.xyxy_px[:, 1] >= 0) and np.all(near_boxes.xyxy_px[:, 3] <= near.shape[0])
    # every plant labelled in the full view whose box lies below the cut is labelled in the near field too
    below = full_boxes.xyxy_px[full_boxes.xyxy_px[:, 1] >= cut]
    assert len(near_boxes.xyxy_px) >= len(below)
