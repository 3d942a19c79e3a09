"""Per-plot counting over a tiled point-labelled dataset: an oracle detector must count every plot exactly."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.formats import label_path_for_image, load_dataset_yaml, read_yolo_labels
from cropline.datasets.images import read_image_bgr
from cropline.datasets.recipe import build_dataset, maize_uav_recipe
from cropline.detect.base import Detections
from cropline.detect.nms import cxcywh_to_xyxy
from cropline.engine.plots import count_plots
from cropline.errors import InputError
from cropline.models import build_model
from cropline.models.checkpoint import ModelSpec, save_checkpoint

SAMPLE = Path(__file__).resolve().parents[2] / "datasets" / "maize_uav" / "sample"


class OracleDetector:
    """Returns each tile's own label boxes: a perfect detector, recognised by the tile's pixels."""

    names = ("maize",)

    def __init__(self, images: list[Path]) -> None:
        self.boxes = {}
        for path in images:
            image = read_image_bgr(path)
            h, w = image.shape[:2]
            labels = read_yolo_labels(label_path_for_image(path))
            self.boxes[hashlib.sha1(image.tobytes()).hexdigest()] = cxcywh_to_xyxy(labels.xywhn * [w, h, w, h])

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        xyxy = self.boxes[hashlib.sha1(image_bgr.tobytes()).hexdigest()]
        return Detections(xyxy, np.ones(len(xyxy)), np.zeros(len(xyxy), np.int64))


@pytest.fixture(scope="module")
def tiled(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiled") / "maize_sample"
    build_dataset(maize_uav_recipe(), SAMPLE, out, progress=False)
    # Three source plots split 7:2:1 leave the test split empty, and the build writes `test: images/test`
    # without creating the folder, which load_dataset_yaml rejects; an empty folder is what it means.
    (out / "images" / "test").mkdir(exist_ok=True)
    return out / "dataset.yaml"


def test_oracle_counts_each_plot_exactly(tiled):
    spec = load_dataset_yaml(tiled)
    oracle = OracleDetector(list(spec.images("train")) + list(spec.images("val")))
    for split in ("train", "val"):
        counts = count_plots(oracle, tiled, split, progress=False)
        assert len(counts.plots) >= 1
        # Plants cut by a tile border are in two tiles' labels; stitching must merge them back into one.
        assert counts.mae == 0.0, (counts.true_counts, counts.predicted_counts)
    with pytest.raises(InputError, match="no tiles of split"):
        count_plots(oracle, tiled, "test", progress=False)


def test_val_cli_reports_tile_and_plot_counts(tiled, tmp_path):
    # An untrained model: the predicted counts are arbitrary, but the true counts must come from the points.
    torch.manual_seed(0)
    model = build_model("yolov5n", num_classes=1, img_size=64)
    weights = save_checkpoint(tmp_path / "m.pt", ModelSpec("yolov5n", model.config, 1, 64, ("maize",)),
                              model.state_dict())
    result = CliRunner().invoke(cli, ["val", "--weights", str(weights), "--data", str(tiled), "--split", "train",
                                      "--per-source", "--plots", "--out", str(tmp_path / "val"), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "per plot (2 plots" in result.output and "point hits" in result.output
    with open(tmp_path / "val" / "plot_counts.csv", newline="") as fh:
        plots = {r["plot"]: int(r["true_count"]) for r in csv.DictReader(fh)}
    with open(tiled.parent / "counts.csv", newline="") as fh:
        expected = {r["source"]: int(r["points"]) for r in csv.DictReader(fh) if r["split"] == "train"}
    assert plots == expected
    with open(tmp_path / "val" / "counts.csv", newline="") as fh:
        tiles = {r["image"]: int(r["true_count"]) for r in csv.DictReader(fh)}
    points_dir = tiled.parent / "points" / "train"
    assert tiles == {p.stem: len(p.read_text().split()) for p in points_dir.glob("*.txt")}
    assert sum(tiles.values()) == sum(expected.values())  # each point lies in exactly one tile
    # --plots: the figures a person looks at
    import cv2

    mosaic = cv2.imread(str(tmp_path / "val" / "predictions.jpg"))
    assert mosaic is not None and mosaic.shape[0] >= 320 and (tmp_path / "val" / "f1_curve.png").stat().st_size > 0
