"""Must-show bad input: truncated JPEG, 4-field label line, negative width, XML that does not parse, label for
a missing image — each reported with file and line, the good files still processed, the exit code says so."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.boxes import ImageBoxes
from cropline.datasets.check import check_dataset
from cropline.datasets.formats import boxes_to_yolo, write_voc_xml, write_yolo_labels
from cropline.datasets.images import read_image_bgr, write_image
from cropline.datasets.stats import plot_stats, summary_table
from cropline.datasets.tile_folder import tile_dataset
from cropline.errors import InputError


def _image(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (96, 128, 3), dtype=np.uint8)


def make_bad_yolo_folder(root: Path) -> Path:
    """Five images: good0, good1, truncated, fourfields (line 2 bad), negwidth (line 1 bad); an orphan label."""
    boxes = ImageBoxes(np.array([[10.0, 10, 40, 30], [60, 50, 90, 80]]), np.array([0, 0]), (128, 96))
    for i, name in enumerate(("good0", "good1", "truncated", "fourfields", "negwidth")):
        write_image(root / "images" / f"{name}.jpg", _image(i))
        write_yolo_labels(root / "labels" / f"{name}.txt", boxes_to_yolo(boxes))
    data = (root / "images" / "truncated.jpg").read_bytes()
    (root / "images" / "truncated.jpg").write_bytes(data[: len(data) // 2])
    (root / "labels" / "fourfields.txt").write_text("0 0.2 0.2 0.1 0.1\n0 0.5 0.5 0.1\n")
    (root / "labels" / "negwidth.txt").write_text("0 0.5 0.5 -0.2 0.1\n0 0.3 0.3 0.1 0.1\n")
    (root / "labels" / "ghost.txt").write_text("0 0.5 0.5 0.1 0.1\n")  # label for a missing image
    return root


def make_bad_voc_folder(root: Path) -> Path:
    boxes = ImageBoxes(np.array([[10.0, 10, 40, 30]]), np.array([0]), (128, 96))
    for i, name in enumerate(("good", "broken")):
        write_image(root / "images" / f"{name}.jpg", _image(i))
        write_voc_xml(root / "annotations" / f"{name}.xml", boxes, ("maize",), image_path=root / "images" / name)
    text = (root / "annotations" / "broken.xml").read_text().replace("</object>", "</objekt>")
    (root / "annotations" / "broken.xml").write_text(text)
    return root


def test_read_image_raises_on_truncated_jpeg(tmp_path):
    write_image(tmp_path / "a.jpg", _image(0))
    data = (tmp_path / "a.jpg").read_bytes()
    (tmp_path / "a.jpg").write_bytes(data[:-400])
    with pytest.raises(InputError, match="truncated"):
        read_image_bgr(tmp_path / "a.jpg")


def test_exif_orientation_is_honoured(tmp_path):
    from PIL import Image

    rgb = np.zeros((20, 40, 3), np.uint8)
    rgb[:, :10] = (255, 0, 0)  # red band on the left of the stored pixels
    exif = Image.Exif()
    exif[274] = 6  # "rotate 90° clockwise to display"
    Image.fromarray(rgb).save(tmp_path / "r.jpg", exif=exif, quality=95)
    shown = read_image_bgr(tmp_path / "r.jpg")
    assert shown.shape == (40, 20, 3)  # width and height swapped as displayed
    assert shown[:10, :, 2].mean() > 200 and shown[-10:, :, 2].mean() < 60  # the band is now on top


def test_check_reports_each_bad_file_with_line_and_keeps_the_good(tmp_path):
    root = make_bad_yolo_folder(tmp_path / "ds")
    scan = check_dataset(root, progress=False)
    found = {(Path(i.path).name, i.line, i.kind) for i in scan.issues}
    assert found == {("truncated.jpg", None, "bad-image"), ("fourfields.txt", 2, "field-count"),
                     ("negwidth.txt", 1, "negative-size"), ("ghost.txt", None, "orphan-label")}
    split = scan.splits[0]
    assert (split.images, split.bad_images) == (5, 1)
    assert split.boxes == 2 + 2 + 1 + 1  # good0, good1 whole; one good line left in each bad file
    assert scan.errors == 4


def test_check_voc_reports_xml_parse_error_with_line(tmp_path):
    root = make_bad_voc_folder(tmp_path / "voc")
    scan = check_dataset(root, progress=False)
    assert scan.label_format == "voc"
    [issue] = scan.issues
    assert issue.kind == "bad-xml" and Path(issue.path).name == "broken.xml" and issue.line is not None
    assert scan.splits[0].boxes == 1


def test_check_finds_duplicates_and_missing_labels(tmp_path):
    root = tmp_path / "d"
    write_image(root / "images" / "a.jpg", _image(0))
    write_image(root / "images" / "b.jpg", _image(1))
    (root / "labels").mkdir()
    (root / "labels" / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n0 0.3 0.3 0.1 0.1\n0 0.5 0.5 0.2 0.2\n")
    scan = check_dataset(root, progress=False)
    kinds = {(Path(i.path).name, i.line, i.kind, i.severity) for i in scan.issues}
    assert ("a.txt", 3, "duplicate-box", "error") in kinds
    assert ("b.jpg", None, "missing-label", "warning") in kinds


def test_cli_check_exit_codes(tmp_path):
    runner = CliRunner()
    bad = make_bad_yolo_folder(tmp_path / "bad")
    result = runner.invoke(cli, ["dataset", "check", str(bad), "--no-progress"])
    assert result.exit_code == 2
    assert "fourfields.txt:2: error: expected 5 fields" in result.output
    assert "negwidth.txt:1: error: negative width" in result.output
    assert "truncated.jpg: error: truncated image" in result.output
    assert "ghost.txt: error: label file has no image" in result.output
    assert "4 errors" in result.output
    good = tmp_path / "good"
    (good / "images").mkdir(parents=True)
    (good / "labels").mkdir()
    for name in ("good0", "good1"):
        shutil.copy(bad / "images" / f"{name}.jpg", good / "images")
        shutil.copy(bad / "labels" / f"{name}.txt", good / "labels")
    result = runner.invoke(cli, ["dataset", "check", str(good), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "issues: 0 errors, 0 warnings" in result.output


def test_tile_goes_on_after_bad_files_and_exits_2(tmp_path):
    bad = make_bad_yolo_folder(tmp_path / "bad")
    report = tile_dataset(bad, tmp_path / "tiles", progress=False)
    assert report.sources == 4 and report.skipped_images == 1 and report.tiles == 36
    result = CliRunner().invoke(cli, ["dataset", "tile", str(bad), "--out", str(tmp_path / "t2"), "--no-progress"])
    assert result.exit_code == 2 and "36 tiles" in result.output and "fourfields.txt:2:" in result.output


def test_stats_table_and_png(tmp_path):
    root = make_bad_yolo_folder(tmp_path / "ds")
    scan = check_dataset(root, progress=False)
    table = summary_table(scan)
    assert "all" in table and "maize: 6" in table and "field-count 1" in table
    png = plot_stats(scan, tmp_path / "s.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    result = CliRunner().invoke(cli, ["dataset", "stats", str(root), "--out", str(tmp_path / "c.png"),
                                      "--no-progress"])
    assert result.exit_code == 0 and (tmp_path / "c.png").stat().st_size > 10_000
    again = CliRunner().invoke(cli, ["dataset", "stats", str(root), "--out", str(tmp_path / "c.png"),
                                     "--no-progress"])
    assert again.exit_code == 2 and "--force" in again.output


def test_too_small_image_is_skipped_and_reported(tmp_path):
    root = make_bad_yolo_folder(tmp_path / "ds")
    write_image(root / "images" / "tiny.png", np.zeros((2, 2, 3), np.uint8))
    report = tile_dataset(root, tmp_path / "tiles", progress=False)
    assert ("tiny.png", "too-small") in {(Path(i.path).name, i.kind) for i in report.issues}
    assert report.sources == 4 and report.skipped_images == 2


def test_warnings_fail_only_with_strict(tmp_path):
    root = tmp_path / "w"
    write_image(root / "images" / "a.jpg", _image(0))
    write_image(root / "images" / "b.jpg", _image(1))
    (root / "labels").mkdir()
    (root / "labels" / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    lenient = CliRunner().invoke(cli, ["dataset", "check", str(root), "--no-progress"])
    strict = CliRunner().invoke(cli, ["dataset", "check", str(root), "--strict", "--no-progress"])
    assert lenient.exit_code == 0 and "b.jpg: warning: image has no label file" in lenient.output
    assert strict.exit_code == 2
