"""Hostile CSV and YAML inputs: ground truth (--gt), recorded offsets (--offsets), dataset YAML (--data), dataset
folders. Each is one InputError naming the file, the line and the column, never a traceback."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.check import check_dataset
from cropline.datasets.layout import load_dataset_yaml
from cropline.errors import InputError
from cropline.eval.offset_eval import evaluate_offset, read_ground_truth_csv
from cropline.sim.field import measured_offsets_from_csv

GT_HEADER = "frame,time_s,distance_mm,lateral_mm,heading_deg,offset_mm,camera_offset_mm,n_plants_visible"
RUN_HEADER = "frame,time_s,offset_mm,heading_deg,plants,rows,confidence,state"


def _gt(tmp_path: Path, rows: list[str] | None = None, header: str = GT_HEADER) -> Path:
    rows = rows if rows is not None else [f"{f},{f / 30:.4f},{f * 20.0},0,0.5,{f * 0.1:.3f},0,9" for f in range(5)]
    path = tmp_path / "ground_truth.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def _run(tmp_path: Path) -> Path:
    path = tmp_path / "run.csv"
    path.write_text("\n".join([RUN_HEADER] + [f"{f},{f / 30:.4f},{f * 0.1:.3f},0.5,9,2,1,tracking"
                                              for f in range(5)]) + "\n")
    return path


# ------------------------------------------------------------------------------------------ ground truth CSV
def test_ground_truth_reader_reads_a_good_file(tmp_path: Path) -> None:
    gt = read_ground_truth_csv(_gt(tmp_path))
    assert set(gt) == {"frame", "time_s", "offset_mm", "heading_deg"}
    assert gt["frame"].dtype == np.int64 and gt["offset_mm"][4] == pytest.approx(0.4)


@pytest.mark.parametrize("rows, expected", [
    (["0,0.0,0,0,0.5,1.0,0,9", "1,0.03,20,0,0.5,abc,0,9"], "ground_truth.csv:3: offset_mm: 'abc' is not a number"),
    (["0,0.0,0,0,0.5,1.0,0,9", "1,0.03,20,0,nan,1.0,0,9"], "ground_truth.csv:3: heading_deg: 'nan' is not a finite number"),
    (["0,0.0,0,0,0.5,inf,0,9"], "ground_truth.csv:2: offset_mm: 'inf' is not a finite number"),
    (["0,0.0,0,0,0.5,,0,9"], "ground_truth.csv:2: offset_mm: an empty cell is not a number"),
    (["0,0.0,0,0,0.5"], "ground_truth.csv:2: offset_mm: an empty cell is not a number"),
    (["x,0.0,0,0,0.5,1.0,0,9"], "ground_truth.csv:2: frame: frame 'x' is not an integer"),
    (["0,0.0,0,0,0.5,1.0,0,9", "0,0.1,0,0,0.5,1.0,0,9"], "ground_truth.csv:3: frame: frame 0 appears twice"),
    ([], "ground_truth.csv:2: has a header but no rows"),
])
def test_hostile_ground_truth(tmp_path: Path, rows: list[str], expected: str) -> None:
    path = _gt(tmp_path, rows)
    with pytest.raises(InputError) as info:
        read_ground_truth_csv(path)
    assert str(info.value).startswith(f"{tmp_path}/{expected}")


def test_ground_truth_missing_column_and_binary(tmp_path: Path) -> None:
    path = _gt(tmp_path, ["0,0.0,1.0"], header="frame,time_s,offset_mm")
    with pytest.raises(InputError, match=r"ground_truth\.csv:1: heading_deg: no column 'heading_deg'"):
        read_ground_truth_csv(path)
    path.write_bytes(b"frame,time_s\n" + bytes(range(256)))
    with pytest.raises(InputError, match=r"ground_truth\.csv:3: not a text CSV file \(binary content\)"):
        read_ground_truth_csv(path)
    path.write_bytes(b"frame,time_s,offset_mm,heading_deg\n1,\x00\x00,0,0\n")
    with pytest.raises(InputError, match=r"ground_truth\.csv:2: not a text CSV file \(binary content: NUL"):
        read_ground_truth_csv(path)


def test_eval_offset_cli_refuses_a_hostile_ground_truth(tmp_path: Path) -> None:
    run = _run(tmp_path)
    gt = _gt(tmp_path, ["0,0.0,0,0,0.5,1.0,0,9", "1,0.03,20,0,0.5,1e999,0,9"])
    with pytest.raises(InputError, match=r"ground_truth\.csv:3: offset_mm: '1e999' is not a finite number"):
        evaluate_offset(run, gt)
    result = CliRunner().invoke(cli, ["eval", "offset", str(run), str(gt)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and f"{gt}:3: offset_mm: '1e999' is not a finite number" in result.output


# -------------------------------------------------------------------------------------- recorded offsets CSV
@pytest.mark.parametrize("content, expected", [
    ("time_s,offset_mm\n0,1\n0.1,abc\n", "offsets.csv:3: offset_mm: 'abc' is not a number"),
    ("time_s,offset_mm\n0,1\n0.1,inf\n", "offsets.csv:3: offset_mm: 'inf' is not a finite number"),
    ("time_s,offset_mm\n0,1\nnan,2\n", "offsets.csv:3: time_s: empty cell; a time is needed on every row"),
    ("time_s,offset_mm,heading_deg\n0,1,0\n0.1,2,-inf\n", "offsets.csv:3: heading_deg: '-inf' is not a finite"),
    ("time_s,offset_mm,confidence\n0,1,high\n0.1,2,1\n", "offsets.csv:2: confidence: 'high' is not a number"),
    ("time_s,lateral\n0,1\n", "offsets.csv:1: needs an offset_mm column"),
])
def test_hostile_offsets_csv(tmp_path: Path, content: str, expected: str) -> None:
    path = tmp_path / "offsets.csv"
    path.write_text(content)
    with pytest.raises(InputError) as info:
        measured_offsets_from_csv(path)
    assert str(info.value).startswith(f"{tmp_path}/{expected}")


def test_binary_offsets_csv(tmp_path: Path) -> None:
    path = tmp_path / "offsets.csv"
    path.write_bytes(b"time_s,offset_mm\n0,1\n" + bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"offsets\.csv:3: --offsets: not a text CSV file \(binary content\)"):
        measured_offsets_from_csv(path)
    result = CliRunner().invoke(cli, ["simulate", "run", "--offsets", str(path), "--speeds", "2.25", "--runs", "1"])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and f"{path}:3: --offsets: not a text CSV file" in result.output


def test_nan_offsets_are_lost_frames_not_errors(tmp_path: Path) -> None:
    path = tmp_path / "offsets.csv"
    path.write_text("time_s,offset_mm\n0,1\n0.1,nan\n0.2,\n0.3,4\n")
    measured = measured_offsets_from_csv(path)
    assert np.isnan(measured.offset_mm[1:3]).all() and measured.offset_mm[3] == 4


# --------------------------------------------------------------------------------------------- dataset YAML
def _image(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((32, 32, 3), 120, np.uint8))


def _label(path: Path, text: str = "0 0.5 0.5 0.2 0.2\n") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


@pytest.mark.parametrize("content, expected", [
    ("train: images\nval: images\nnames: []\n", "data.yaml: names: is empty; a dataset needs at least one class"),
    ("train: images\nval: images\n", "data.yaml: names: missing key"),
    ("train: images\nnames: [maize]\nnc: two\n", "data.yaml: nc: expected an integer, got 'two'"),
    ("train: images\nnames: [maize, null]\n", "data.yaml: names: class 1 has no usable name"),
    ("train: 5\nnames: [maize]\n", "data.yaml: train: expected a folder, a .txt image list or a list of them, got 5"),
    ("path: nowhere\ntrain: images\nnames: [maize]\n", "data.yaml: path: 'nowhere' is a folder neither under the working"),
    ("train: [images, {a: 1}]\nnames: [maize]\n", "data.yaml: train: expected a folder or a .txt image list"),
    ("- train\n- val\n", "data.yaml: expected a mapping with path/train/val/names"),
])
def test_hostile_dataset_yaml(tmp_path: Path, content: str, expected: str) -> None:
    _image(tmp_path / "images" / "a.png")
    path = tmp_path / "data.yaml"
    path.write_text(content)
    with pytest.raises(InputError) as info:
        load_dataset_yaml(path)
    assert str(info.value).startswith(f"{tmp_path}/{expected}")


def test_binary_dataset_yaml_library_and_cli(tmp_path: Path) -> None:
    path = tmp_path / "data.yaml"
    path.write_bytes(b"train: images\n" + bytes(range(128, 256)))
    with pytest.raises(InputError, match=r"data\.yaml:2: not a text YAML file \(binary content\)"):
        load_dataset_yaml(path)
    result = CliRunner().invoke(cli, ["dataset", "check", str(path)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and f"{path}:2: not a text YAML file" in result.output


def test_empty_names_through_the_cli(tmp_path: Path) -> None:
    _image(tmp_path / "images" / "a.png")
    path = tmp_path / "data.yaml"
    path.write_text("train: images\nnames: []\n")
    result = CliRunner().invoke(cli, ["dataset", "check", str(path)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert f"{path}: names: is empty" in result.output and "Traceback" not in result.output


def test_binary_label_file_names_the_file(tmp_path: Path) -> None:
    from cropline.datasets.formats import read_yolo_labels

    label = tmp_path / "labels" / "a.txt"
    label.parent.mkdir()
    label.write_bytes(bytes(range(128, 256)))
    with pytest.raises(InputError, match=r"labels/a\.txt: .*cannot read"):
        read_yolo_labels(label)
    label.write_text("0 0.5 nan 0.2 0.2\n")
    with pytest.raises(InputError, match=r"labels/a\.txt:1: .*non-finite value"):
        read_yolo_labels(label)


def test_ultralytics_layout_resolves_path_against_the_working_directory(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # an Ultralytics export: datasets/maize/{images,labels}/{train,val}, YAML elsewhere with a relative path:
    root = tmp_path / "work" / "datasets" / "maize"
    for split in ("train", "val"):
        _image(root / "images" / split / f"{split}0.jpg")
        _label(root / "labels" / split / f"{split}0.txt")
    yaml_dir = tmp_path / "configs"
    yaml_dir.mkdir()
    path = yaml_dir / "maize.yaml"
    path.write_text("path: datasets/maize\ntrain: images/train\nval: images/val\nnames:\n  0: maize\n")
    monkeypatch.chdir(tmp_path / "work")
    spec = load_dataset_yaml(path)
    assert spec.root == root.resolve() and spec.names == ("maize",)
    assert [p.name for p in spec.images("train")] == ["train0.jpg"]
    # a folder of that name beside the YAML is used when the working directory has none
    monkeypatch.chdir(tmp_path)
    beside = yaml_dir / "datasets" / "maize"
    _image(beside / "images" / "train" / "b.jpg")
    (beside / "images" / "val").mkdir()
    assert load_dataset_yaml(path).root == beside.resolve()


def test_roboflow_export_reads_where_it_lies(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    export = tmp_path / "maize.v1i.yolov5pytorch"
    for split in ("train", "valid", "test"):
        _image(export / split / "images" / f"{split}0.jpg")
        _label(export / split / "labels" / f"{split}0.txt")
    (export / "data.yaml").write_text(
        "train: ../train/images\nval: ../valid/images\ntest: ../test/images\n\nnc: 1\nnames: ['maize']\n\n"
        "roboflow:\n  workspace: lab\n  project: maize\n  version: 1\n  license: CC BY 4.0\n"
        "  url: https://universe.roboflow.com/lab/maize/dataset/1\n")
    monkeypatch.chdir(tmp_path)
    spec = load_dataset_yaml(export / "data.yaml")
    assert [p.name for p in spec.images("val")] == ["valid0.jpg"]
    assert set(spec.splits) == {"train", "val", "test"}
    scan = check_dataset(export / "data.yaml", progress=False)
    assert [s.images for s in scan.splits] == [1, 1, 1] and scan.errors == 0
    assert os.getcwd() == str(tmp_path)


# ------------------------------------------------------------------------------------------ dataset folders
def test_dataset_check_on_a_folder_without_images(tmp_path: Path) -> None:
    (tmp_path / "empty" / "images").mkdir(parents=True)
    with pytest.raises(InputError, match=r"empty: no images found"):
        check_dataset(tmp_path / "empty", progress=False)
    result = CliRunner().invoke(cli, ["dataset", "check", str(tmp_path / "empty")])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert f"{tmp_path / 'empty'}: no images found" in result.output


def test_split_writes_every_split_and_train_reads_it(tmp_path: Path) -> None:
    from cropline.datasets.split import split_dataset

    src = tmp_path / "src"
    for i in range(3):
        _image(src / "images" / f"p{i}.png")
        _label(src / "labels" / f"p{i}.txt")
    report = split_dataset(src, tmp_path / "ds", ratios="1:0:0", progress=False)
    for split in ("train", "val", "test"):
        assert (tmp_path / "ds" / "images" / split).is_dir() and (tmp_path / "ds" / "labels" / split).is_dir()
    spec = load_dataset_yaml(report.yaml_path)
    assert len(spec.images("train")) == 3 and spec.images("val") == () and spec.images("test") == ()
    with pytest.raises(InputError, match="ratios: ratios 0:1:0 leave the train split without images"):
        split_dataset(src, tmp_path / "ds2", ratios="0:1:0", progress=False)
    assert not (tmp_path / "ds2").exists()


def test_split_refuses_a_binary_or_incomplete_tiles_csv(tmp_path: Path) -> None:
    from cropline.datasets.split import split_dataset

    src = tmp_path / "src"
    _image(src / "images" / "p0.png")
    _label(src / "labels" / "p0.txt")
    (src / "tiles.csv").write_bytes(b"tile,source\n" + bytes(range(128, 256)))
    with pytest.raises(InputError, match=r"tiles\.csv: not a text CSV file \(binary content\)"):
        split_dataset(src, tmp_path / "ds", progress=False)
    (src / "tiles.csv").write_text("tile,photo\np0.png,a\n")
    with pytest.raises(InputError, match=r"tiles\.csv:1: source: no column 'source'"):
        split_dataset(src, tmp_path / "ds", progress=False)
    assert not (tmp_path / "ds").exists()


def test_binary_recipe_and_class_names(tmp_path: Path) -> None:
    from cropline.datasets.formats import read_class_names
    from cropline.datasets.recipe import Recipe

    path = tmp_path / "recipe.yaml"
    path.write_bytes(bytes(range(128, 256)))
    with pytest.raises(InputError, match=r"recipe\.yaml: not a text YAML file"):
        Recipe.from_yaml(path)
    with pytest.raises(InputError, match=r"recipe\.yaml: not a text file of class names"):
        read_class_names(path)
