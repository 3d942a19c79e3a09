"""``cropline dataset ...`` through the root CLI: exit codes, output, and what lands on disk."""

from __future__ import annotations

import shutil
from pathlib import Path

import yaml
from click.testing import CliRunner

from cropline.cli import cli

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "datasets" / "sample_drone"


def run(*args: str):
    return CliRunner().invoke(cli, [*args, "--no-progress"] if args[1] != "--help" else list(args))


def test_help_lists_commands_with_examples():
    result = CliRunner().invoke(cli, ["dataset", "--help"])
    assert result.exit_code == 0
    for name in ("tile", "split", "check", "stats", "convert", "points-to-boxes", "build", "build-maize-uav"):
        assert name in result.output
        sub = CliRunner().invoke(cli, ["dataset", name, "--help"])
        assert sub.exit_code == 0 and "Example:" in sub.output, name


def test_tile_split_check_on_the_shipped_sample(tmp_path):
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "tiles"), "--grid", "3x3",
                 "--overlap-px", "16", "--voc")
    assert result.exit_code == 0, result.output
    assert "4 source images → 36 tiles" in result.output and "0 source boxes in no tile" in result.output
    assert len(list((tmp_path / "tiles" / "annotations").glob("*.xml"))) == 36
    result = run("dataset", "split", str(tmp_path / "tiles"), "--out", str(tmp_path / "ds"), "--ratios", "2:1:1",
                 "--seed", "1")
    assert result.exit_code == 0, result.output
    data = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())
    assert data["names"] == ["maize"] and data["train"] == "images/train"
    assert [data["counts"][s]["images"] for s in ("train", "val", "test")] == [18, 9, 9]
    assert "sources shared between splits: 0" in result.output
    result = run("dataset", "check", str(tmp_path / "ds" / "dataset.yaml"))
    assert result.exit_code == 0, result.output
    assert "total       36" in result.output


def test_existing_output_is_refused_without_force(tmp_path):
    (tmp_path / "tiles").mkdir()
    (tmp_path / "tiles" / "mine.txt").write_text("x")
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "tiles"))
    assert result.exit_code == 2 and "already exists" in result.output and "--force" in result.output
    assert "Traceback" not in result.output
    # --force replaces only what cropline wrote: a user's folder of other files is never deleted
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "tiles"), "--force")
    assert result.exit_code == 2 and "did not write" in result.output
    assert (tmp_path / "tiles" / "mine.txt").read_text() == "x"
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "tiles2"))
    assert result.exit_code == 0
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "tiles2"), "--force")
    assert result.exit_code == 0 and (tmp_path / "tiles2" / ".cropline-output").exists()


def test_convert_voc_to_yolo_matches_the_generator_labels(tmp_path):
    voc_only = tmp_path / "voc"
    shutil.copytree(SAMPLE / "images", voc_only / "images")
    shutil.copytree(SAMPLE / "annotations", voc_only / "annotations")
    result = run("dataset", "convert", str(voc_only), "--to", "yolo", "--out", str(tmp_path / "yolo"))
    assert result.exit_code == 0, result.output
    for label in (SAMPLE / "labels").glob("*.txt"):
        ours = [list(map(float, line.split())) for line in (tmp_path / "yolo" / "labels" / label.name).open()]
        theirs = [list(map(float, line.split())) for line in label.open()]
        assert len(ours) == len(theirs)
        for a, b in zip(ours, theirs, strict=True):
            assert a[0] == b[0] and max(abs(x - y) * 384 for x, y in zip(a[1:], b[1:], strict=True)) <= 0.5


def test_points_to_boxes_and_bad_options(tmp_path):
    points_only = tmp_path / "pts"
    shutil.copytree(SAMPLE / "images", points_only / "images")
    shutil.copytree(SAMPLE / "points", points_only / "points")
    result = run("dataset", "points-to-boxes", str(points_only), "--out", str(tmp_path / "b"), "--rule", "fixed-mm",
                 "--size-mm", "66", "--gsd-mm-per-px", "3.3")
    assert result.exit_code == 0, result.output
    assert "fixed 66 mm square at 3.3 mm/px (20.0 px)" in result.output
    result = run("dataset", "points-to-boxes", str(points_only), "--out", str(tmp_path / "c"), "--rule", "fixed-mm")
    assert result.exit_code == 2 and "gsd_mm_per_px" in result.output and "Traceback" not in result.output
    result = run("dataset", "tile", str(SAMPLE), "--out", str(tmp_path / "t"), "--grid", "3by3")
    assert result.exit_code == 2 and "ROWSxCOLS" in result.output


def test_build_recipe_on_the_maize_uav_sample(tmp_path):
    result = run("dataset", "build", str(REPO / "datasets" / "maize_uav" / "recipe.yaml"),
                 str(REPO / "datasets" / "maize_uav" / "sample"), "--out", str(tmp_path / "m"))
    assert result.exit_code == 0, result.output
    assert "3 source images → 12 tiles" in result.output
    assert (tmp_path / "m" / "counts.csv").is_file() and (tmp_path / "m" / "recipe.yaml").is_file()
