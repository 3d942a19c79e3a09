"""Must-show: 400 synthetic drone photos → exactly 3,600 tiles → 2,520 / 720 / 360, no photo in two splits,
every box in at least one tile; the dataset YAML reads back through the detector's interface."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from cropline.datasets.formats import label_path_for_image, load_dataset_yaml, read_yolo_labels
from cropline.datasets.recipe import Recipe, build_dataset
from cropline.datasets.split import split_dataset
from cropline.datasets.tile_folder import tile_dataset
from cropline.datasets.tiling import TileGrid, parse_tile_name
from cropline.errors import InputError
from cropline.synth.drone import DroneSpec, generate_drone_dataset

#: Small photos so that 400 of them (3,600 tiles) take seconds; the numbers do not depend on the size.
SMALL = DroneSpec(width_px=192, height_px=192, row_spacing_px=64, plant_spacing_px=30, leaf_length_px=(5, 10),
                  straw_per_mpx=400)


@pytest.fixture(scope="module")
def drone400(tmp_path_factory):
    out = tmp_path_factory.mktemp("drone") / "drone400"
    generate_drone_dataset(out, 400, seed=0, spec=SMALL, progress=False, voc=False)
    return out


@pytest.mark.slow
def test_400_photos_to_3600_tiles_to_2520_720_360_grouped(drone400, tmp_path):
    tiles = tile_dataset(drone400, tmp_path / "tiles", TileGrid(rows=3, cols=3), progress=False)
    assert (tiles.sources, tiles.tiles) == (400, 3600)
    assert tiles.lost_boxes == 0 and tiles.source_boxes > 2000  # every box lands in ≥ 1 tile
    assert tiles.clipped_boxes == len(tiles.clipped_fractions) > 0
    assert tiles.clipped_fractions.min() >= 0.25 and tiles.clipped_fractions.max() < 1.0
    assert not tiles.issues

    report = split_dataset(tmp_path / "tiles", tmp_path / "ds", ratios="7:2:1", seed=0, mode="link",
                           progress=False)
    assert [report.counts[s]["images"] for s in ("train", "val", "test")] == [2520, 720, 360]
    assert [report.counts[s]["groups"] for s in ("train", "val", "test")] == [280, 80, 40]
    assert report.shared_groups == 0

    spec = load_dataset_yaml(report.yaml_path)
    assert spec.names == ("maize",)
    sources = {split: {parse_tile_name(p.stem)[0] for p in spec.images(split)} for split in spec.splits}
    assert sum(len(v) for v in sources.values()) == 400
    assert not (sources["train"] & sources["val"] or sources["train"] & sources["test"]
                or sources["val"] & sources["test"])
    tile_boxes = sum(len(read_yolo_labels(label_path_for_image(p))) for s in spec.splits for p in spec.images(s))
    assert tile_boxes == tiles.tile_boxes == sum(report.counts[s]["boxes"] for s in report.counts)
    assert spec.counts["val"] == {"images": 720, "boxes": report.counts["val"]["boxes"], "sources": 80}

    with (tmp_path / "ds" / "counts.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 400 and sum(int(r["boxes"]) for r in rows) == tiles.source_boxes
    assert sum(int(r["points"]) for r in rows) == 0  # YOLO source: no points
    plain = split_dataset(tmp_path / "tiles", tmp_path / "plain", group=False, mode="link", progress=False)
    assert [plain.counts[s]["images"] for s in ("train", "val", "test")] == [2520, 720, 360]
    assert plain.shared_groups > 300  # the paper's plain split leaks photos across splits


def test_paper_recipe_builds_the_paper_layout(drone400, tmp_path):
    recipe = Recipe.from_yaml(_repo() / "datasets" / "maize_paper.yaml")
    report = build_dataset(recipe, drone400, tmp_path / "paper", progress=False)
    assert report.tiling.tiles == 3600
    assert [report.split.counts[s]["images"] for s in ("train", "val", "test")] == [2520, 720, 360]
    assert report.split.shared_groups == 0
    assert (tmp_path / "paper" / "dataset.yaml").is_file() and not (tmp_path / "paper" / "_tiles").exists()


def test_outputs_are_never_overwritten_without_force(drone400, tmp_path):
    out = tmp_path / "t"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    with pytest.raises(InputError, match="already exists"):
        tile_dataset(drone400, out, progress=False)
    assert (out / "keep.txt").read_text() == "user data"


def test_points_from_the_generator_sit_inside_their_boxes(drone400):
    uv = np.loadtxt(drone400 / "points" / "drone_0000.txt", delimiter=",", ndmin=2)
    labels = read_yolo_labels(drone400 / "labels" / "drone_0000.txt")
    from cropline.datasets.formats import yolo_to_boxes

    boxes = yolo_to_boxes(labels, (SMALL.width_px, SMALL.height_px)).xyxy_px
    assert len(uv) == len(boxes) > 0
    inside = (uv[:, 0] >= boxes[:, 0] - 1e-3) & (uv[:, 0] <= boxes[:, 2] + 1e-3)
    inside &= (uv[:, 1] >= boxes[:, 1] - 1e-3) & (uv[:, 1] <= boxes[:, 3] + 1e-3)
    assert inside.all()


def _repo():
    from pathlib import Path

    return Path(__file__).resolve().parents[2]
