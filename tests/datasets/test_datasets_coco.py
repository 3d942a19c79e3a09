"""COCO interop: YOLO → COCO → YOLO is exact, Roboflow-style COCO exports read, hostile JSON named."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.coco import read_coco
from cropline.datasets.formats import read_yolo_labels
from cropline.errors import ConfigError

SAMPLE = Path(__file__).resolve().parents[2] / "datasets" / "sample_drone"


def _run(*args: str):
    return CliRunner().invoke(cli, ["dataset", "convert", *args, "--no-progress"])


def test_yolo_coco_yolo_round_trip_is_exact(tmp_path: Path) -> None:
    r = _run(str(SAMPLE), "--to", "coco", "--out", str(tmp_path / "coco"))
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "coco" / "annotations.json").read_text())
    n_boxes = sum(len(read_yolo_labels(p).class_id) for p in (SAMPLE / "labels").glob("*.txt"))
    assert len(doc["annotations"]) == n_boxes and len(doc["images"]) == len(list((SAMPLE / "images").iterdir()))
    assert [c["name"] for c in doc["categories"]] == ["maize"] and doc["categories"][0]["id"] == 1
    r = _run(str(tmp_path / "coco"), "--to", "yolo", "--out", str(tmp_path / "yolo"))
    assert r.exit_code == 0, r.output
    for original in sorted((SAMPLE / "labels").glob("*.txt")):
        back = tmp_path / "yolo" / "labels" / original.name
        a, b = read_yolo_labels(original), read_yolo_labels(back)
        assert np.array_equal(a.class_id, b.class_id)
        assert np.max(np.abs(a.xywhn - b.xywhn), initial=0) <= 1e-6  # the YOLO text's own precision
        assert original.read_text() == back.read_text()


def test_roboflow_style_coco_export(tmp_path: Path) -> None:
    """Roboflow: images beside ``_annotations.coco.json``, category ids from 0 with a super-category first."""
    export = tmp_path / "export" / "train"
    export.mkdir(parents=True)
    image = next((SAMPLE / "images").iterdir())
    shutil.copy(image, export / image.name)
    doc = {"images": [{"id": 0, "file_name": image.name, "width": 384, "height": 384}],
           "categories": [{"id": 0, "name": "plants", "supercategory": "none"},
                          {"id": 1, "name": "maize", "supercategory": "plants"}],
           "annotations": [{"id": 0, "image_id": 0, "category_id": 1, "bbox": [10.5, 20.25, 30, 40], "iscrowd": 0},
                           {"id": 1, "image_id": 0, "category_id": 1, "bbox": [100, 100, 5, 5], "iscrowd": 1}]}
    (export / "_annotations.coco.json").write_text(json.dumps(doc))
    coco = read_coco(export / "_annotations.coco.json")
    assert coco.names == ("plants", "maize")
    boxes = coco.boxes[image.name]
    assert boxes.xyxy_px.tolist() == [[10.5, 20.25, 40.5, 60.25]] and boxes.class_id.tolist() == [1]  # crowd out
    r = _run(str(export), "--to", "yolo", "--out", str(tmp_path / "yolo"))
    assert r.exit_code == 0, r.output
    line = (tmp_path / "yolo" / "labels" / f"{image.stem}.txt").read_text().split()
    assert line[0] == "1" and abs(float(line[1]) - 25.5 / 384) < 1e-6


@pytest.mark.parametrize("doc, field", [
    ({"images": [], "annotations": []}, "categories"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 0, "height": 5}], "annotations": [],
      "categories": [{"id": 1, "name": "m"}]}, "images[0]"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 5, "height": 5}],
      "annotations": [{"image_id": 1, "category_id": 1, "bbox": [0, 0, "x", 1]}],
      "categories": [{"id": 1, "name": "m"}]}, "annotations[0]"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 5, "height": 5}],
      "annotations": [{"image_id": 1, "category_id": 9, "bbox": [0, 0, 1, 1]}],
      "categories": [{"id": 1, "name": "m"}]}, "annotations[0]"),
])
def test_hostile_coco_names_the_field(tmp_path: Path, doc: dict, field: str) -> None:
    path = tmp_path / "annotations.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        read_coco(path)


def test_binary_coco_file(tmp_path: Path) -> None:
    path = tmp_path / "annotations.json"
    path.write_bytes(b"\x00\xff" * 100)
    with pytest.raises(ConfigError, match="binary"):
        read_coco(path)
