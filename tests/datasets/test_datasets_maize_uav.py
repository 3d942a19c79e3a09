"""The maize_uav recipe on the real data (skipped without ../shared/data) and on the synthetic sample."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.formats import label_path_for_image, load_dataset_yaml, read_yolo_labels
from cropline.datasets.recipe import Recipe, build_dataset, maize_uav_recipe

REPO = Path(__file__).resolve().parents[2]
MAIZE_UAV = REPO / ".." / "shared" / "data" / "maize_uav"
SAMPLE = REPO / "datasets" / "maize_uav" / "sample"


def test_shipped_recipe_yaml_equals_the_built_in_recipe():
    assert Recipe.from_yaml(REPO / "datasets" / "maize_uav" / "recipe.yaml") == maize_uav_recipe()


def test_recipe_rejects_unknown_keys(tmp_path):
    (tmp_path / "r.yaml").write_text("name: x\ntiling: {rows: 3, colz: 3}\n")
    with pytest.raises(Exception, match="colz"):
        Recipe.from_yaml(tmp_path / "r.yaml")


def test_recipe_runs_on_the_synthetic_sample(tmp_path):
    report = build_dataset(maize_uav_recipe(), SAMPLE, tmp_path / "ds", progress=False)
    n_plots = len(list((SAMPLE / "images").glob("*.jpg")))
    assert report.tiling.tiles == 4 * n_plots and report.tiling.lost_boxes == 0
    points = sum(len(p.read_text().split()) for p in (SAMPLE / "points").glob("*.txt"))
    assert report.tiling.source_boxes == points
    assert sum(c["groups"] for c in report.split.counts.values()) == n_plots


@pytest.mark.slow
@pytest.mark.skipif(not MAIZE_UAV.is_dir(), reason=f"real data not found at {MAIZE_UAV} (../shared/data absent)")
def test_build_maize_uav_on_the_real_plots(tmp_path):
    out = tmp_path / "maize_uav"
    result = CliRunner().invoke(cli, ["dataset", "build-maize-uav", "--src", str(MAIZE_UAV), "--out", str(out),
                                      "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "0 source boxes in no tile" in result.output
    spec = load_dataset_yaml(out / "dataset.yaml")
    assert [len(spec.images(s)) for s in ("train", "val", "test")] == [280, 80, 40]
    with (out / "counts.csv").open() as fh:
        plots = list(csv.DictReader(fh))
    assert len(plots) == 100
    assert sum(int(p["points"]) for p in plots) == 8322  # every plant point of the source (one line has a space)
    assert sum(int(p["boxes_estimated"]) for p in plots) >= 0.99 * 8322  # ExG found nearly every plant
    by_split: dict[str, set[str]] = {}
    for p in plots:
        by_split.setdefault(p["split"], set()).add(p["source"])
    assert {k: len(v) for k, v in by_split.items()} == {"train": 70, "val": 20, "test": 10}
    # tile-level points add up to the plot counts (tiles without overlap partition the plot)
    tile_points = sum(len((out / "points" / s / f"{p.stem}.txt").read_text().split())
                      for s in spec.splits for p in spec.images(s))
    assert tile_points == 8322
    sizes = np.concatenate([read_yolo_labels(label_path_for_image(p)).xywhn[:, 2:] for p in spec.images("test")])
    assert 10 < np.median(sizes[:, 0]) * 517 < 60  # plants are tens of pixels across in ~500 px tiles
