"""Label formats: YOLO txt, LabelImg VOC XML, point lists, label paths and the dataset YAML."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cropline.datasets.boxes import ImageBoxes, iou_xyxy, xywhn_to_xyxy_px, xyxy_px_to_xywhn
from cropline.datasets.formats import (
    YoloLabels,
    boxes_to_yolo,
    label_path_for_image,
    load_dataset_yaml,
    parse_points,
    parse_voc_xml,
    parse_yolo_labels,
    read_voc_xml,
    read_yolo_labels,
    voc_path_for_image,
    write_voc_xml,
    write_yolo_labels,
    yolo_to_boxes,
)
from cropline.errors import ConfigError, InputError


def test_label_path_for_image_follows_yolov5():
    assert label_path_for_image("data/images/train/a.jpg") == Path("data/labels/train/a.txt")
    # only the LAST 'images' folder is swapped, never the file name
    assert label_path_for_image("/x/images/y/images/images.png") == Path("/x/images/y/labels/images.txt")
    assert label_path_for_image("plain/a.JPG") == Path("plain/a.txt")
    assert voc_path_for_image("d/images/a.jpg") == Path("d/annotations/a.xml")


def test_yolo_write_read_round_trip_and_unpacking(tmp_path):
    cls = np.array([0, 1, 0])
    xywhn = np.array([[0.5, 0.5, 0.2, 0.1], [0.1, 0.9, 0.05, 0.05], [0.123456, 0.654321, 0.01, 0.02]])
    path = tmp_path / "labels" / "a.txt"
    write_yolo_labels(path, (cls, xywhn))
    class_id, read = read_yolo_labels(path)
    np.testing.assert_array_equal(class_id, cls)
    np.testing.assert_allclose(read, xywhn, atol=5e-7)
    assert path.read_text().splitlines()[0] == "0 0.500000 0.500000 0.200000 0.100000"


def test_missing_yolo_file_is_background_unless_required(tmp_path):
    assert len(read_yolo_labels(tmp_path / "none.txt")) == 0
    with pytest.raises(InputError, match="not found"):
        read_yolo_labels(tmp_path / "none.txt", missing_ok=False)


def test_bad_yolo_lines_are_reported_with_line_numbers_and_skipped(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("0 0.5 0.5 0.1 0.1\n"       # 1 good
                    "0 0.5 0.5 0.1\n"           # 2 four fields
                    "0 0.5 0.5 -0.1 0.1\n"      # 3 negative width
                    "0 0.5 0.5 0.0 0.1\n"       # 4 zero width
                    "3 0.5 0.5 0.1 0.1\n"       # 5 unknown class (nc = 2)
                    "0 0.98 0.5 0.1 0.1\n"      # 6 leaves the image
                    "x 0.5 0.5 0.1 0.1\n"       # 7 not a number
                    "\n"                        # 8 blank: ignored
                    "1 0.25 0.25 0.5 0.5\n")    # 9 good
    labels, issues = parse_yolo_labels(path, num_classes=2)
    assert [(i.line, i.kind) for i in issues] == [(2, "field-count"), (3, "negative-size"), (4, "zero-size"),
                                                  (5, "unknown-class"), (6, "outside-image"), (7, "not-a-number")]
    assert all(i.path == str(path) for i in issues)
    np.testing.assert_array_equal(labels.class_id, [0, 1])
    with pytest.raises(InputError) as exc:
        read_yolo_labels(path, num_classes=2)
    assert f"{path}:2:" in str(exc.value) and "expected 5 fields" in str(exc.value)


def test_box_format_conversions_are_inverse():
    rng = np.random.default_rng(0)
    xyxy = np.sort(rng.uniform(0, 500, (50, 4)).reshape(50, 2, 2), axis=1).transpose(0, 2, 1).reshape(50, 4)
    back = xywhn_to_xyxy_px(xyxy_px_to_xywhn(xyxy, (640, 512)), (640, 512))
    np.testing.assert_allclose(back, xyxy, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(width=st.integers(20, 6000), height=st.integers(20, 4000), seed=st.integers(0, 2**31))
def test_voc_to_yolo_to_voc_is_lossless(tmp_path_factory, width, height, seed):
    """LabelImg writes integer corners; VOC → YOLO (6 decimals) → VOC must return the same integers."""
    tmp = tmp_path_factory.mktemp("rt")
    rng = np.random.default_rng(seed)
    u = np.sort(rng.integers(0, width + 1, (30, 2)), axis=1)
    v = np.sort(rng.integers(0, height + 1, (30, 2)), axis=1)
    keep = (u[:, 1] > u[:, 0]) & (v[:, 1] > v[:, 0])
    xyxy = np.column_stack((u[:, 0], v[:, 0], u[:, 1], v[:, 1]))[keep].astype(float)
    boxes = ImageBoxes(xyxy, rng.integers(0, 2, len(xyxy)), (width, height))
    write_voc_xml(tmp / "a.xml", boxes, ("maize", "weed"), image_path=tmp / "a.jpg")
    ann = read_voc_xml(tmp / "a.xml")
    from_voc, _ = ann.to_boxes(("maize", "weed"))
    write_yolo_labels(tmp / "a.txt", boxes_to_yolo(from_voc))
    from_yolo = yolo_to_boxes(read_yolo_labels(tmp / "a.txt"), (width, height))
    assert np.abs(from_yolo.xyxy_px - xyxy).max() <= 0.5  # the must-show bound (YOLO text rounding)
    write_voc_xml(tmp / "b.xml", from_yolo, ("maize", "weed"), image_path=tmp / "a.jpg")
    again, _ = read_voc_xml(tmp / "b.xml").to_boxes(("maize", "weed"))
    np.testing.assert_array_equal(again.xyxy_px, xyxy)  # and back in VOC: the same integers
    np.testing.assert_array_equal(again.class_id, boxes.class_id)


def test_voc_reads_labelimg_layout_and_reports_problems_with_lines(tmp_path):
    path = tmp_path / "a.xml"
    path.write_text("""<annotation>
  <filename>a.jpg</filename>
  <size><width>100</width><height>80</height><depth>3</depth></size>
  <object><name>maize</name><difficult>1</difficult>
    <bndbox><xmin>10</xmin><ymin>5</ymin><xmax>30</xmax><ymax>25</ymax></bndbox></object>
  <object><name>maize</name>
    <bndbox><xmin>40</xmin><ymin>5</ymin><xmax>30</xmax><ymax>25</ymax></bndbox></object>
  <object><name>thistle</name>
    <bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object>
</annotation>
""")
    ann, issues = parse_voc_xml(path)
    assert ann.filename == "a.jpg" and ann.image_wh_px == (100, 80)
    assert [(i.line, i.kind) for i in issues] == [(7, "negative-size")]
    boxes, more = ann.to_boxes(("maize",))
    np.testing.assert_array_equal(boxes.xyxy_px, [[10, 5, 30, 25]])
    assert [(i.line, i.kind) for i in more] == [(8, "unknown-class")]
    assert ann.difficult.tolist() == [True, False]


def test_voc_that_does_not_parse_gives_the_parser_line(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<annotation>\n  <object>\n    <name>maize</name>\n  </objekt>\n</annotation>\n")
    ann, issues = parse_voc_xml(path)
    assert ann is None
    assert issues[0].kind == "bad-xml" and issues[0].line == 4
    with pytest.raises(InputError, match=r"broken.xml:4: XML does not parse"):
        read_voc_xml(path)


def test_points_accept_commas_and_spaces_and_report_bad_lines(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("166,152\n1979, 116\n12 13\n1,2,3\nabc,4\n\n")
    uv, issues = parse_points(path)
    np.testing.assert_array_equal(uv, [[166, 152], [1979, 116], [12, 13]])
    assert [(i.line, i.kind) for i in issues] == [(4, "field-count"), (5, "not-a-number")]


def test_load_dataset_yaml_resolves_folders_lists_and_names(tmp_path):
    root = tmp_path / "ds"
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True)
        for i in range(3 if split == "train" else 2):
            (root / "images" / split / f"{split}{i}.jpg").write_bytes(b"")
    (root / "test.txt").write_text("./images/val/val0.jpg\nimages/train/train1.jpg\n")
    (root / "data.yaml").write_text("path: .\ntrain: images/train\nval: images/val\ntest: test.txt\n"
                                    "names: {0: maize, 1: weed}\ncounts: {train: {images: 3}}\n")
    spec = load_dataset_yaml(root / "data.yaml")
    assert spec.root == root.resolve() and spec.names == ("maize", "weed") and spec.nc == 2
    assert [p.name for p in spec.images("train")] == ["train0.jpg", "train1.jpg", "train2.jpg"]
    assert [p.name for p in spec.images("test")] == ["train1.jpg", "val0.jpg"]
    assert spec.counts["train"]["images"] == 3
    (root / "bad.yaml").write_text("train: images/train\nnc: 2\nnames: [maize]\n")
    with pytest.raises(ConfigError, match="nc is 2 but 1 names"):
        load_dataset_yaml(root / "bad.yaml")
    (root / "nonames.yaml").write_text("train: images/train\n")
    with pytest.raises(ConfigError, match="names"):
        load_dataset_yaml(root / "nonames.yaml")


def test_image_kind_is_read_written_and_checked(tmp_path):
    """``image_kind`` (frames / tiles) round-trips, is not taken for a split, and a wrong value names the field."""
    from cropline.datasets.layout import write_dataset_yaml

    (tmp_path / "images" / "train").mkdir(parents=True)
    (tmp_path / "frames").mkdir()  # a folder named like the value must not become a split
    write_dataset_yaml(tmp_path / "a.yaml", names=["maize"], splits={"train": "images/train"}, image_kind="frames")
    spec = load_dataset_yaml(tmp_path / "a.yaml")
    assert spec.image_kind == "frames" and set(spec.splits) == {"train", "val", "test"}
    write_dataset_yaml(tmp_path / "b.yaml", names=["maize"], splits={"train": "images/train"})
    assert load_dataset_yaml(tmp_path / "b.yaml").image_kind is None
    (tmp_path / "c.yaml").write_text("train: images/train\nnames: [maize]\nimage_kind: crops\n")
    with pytest.raises(ConfigError, match="image_kind") as err:
        load_dataset_yaml(tmp_path / "c.yaml")
    assert "frames, tiles" in str(err.value)


def test_iou_known_values():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]])
    np.testing.assert_allclose(iou_xyxy(a, b), [[50 / 150, 0.0, 1.0]])


def test_yolo_labels_validates_shapes():
    with pytest.raises(ValueError, match="2 class ids but 1 boxes"):
        YoloLabels(np.array([0, 1]), np.array([[0.5, 0.5, 0.1, 0.1]]))
