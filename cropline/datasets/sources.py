"""A folder of labelled images as the dataset tools find it, and reading one image's labels in any format.

Layouts understood (the label format is detected from which folders exist, or given):

* YOLO: ``images/…/x.jpg`` with ``labels/…/x.txt`` (:func:`~.formats.label_path_for_image`), class names in
  ``classes.txt`` (root or labels folder) or given;
* VOC: ``images/…/x.jpg`` with ``annotations/…/x.xml``, or the XML beside the image (LabelImg's default);
* points: ``images/x.jpg`` with ``points/x.txt`` (the maize_uav layout), turned into boxes by a
  :class:`~.point_boxes.PointBoxRule`.

A folder without an ``images`` sub-folder is scanned itself for images.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.datasets.boxes import ImageBoxes
from cropline.datasets.formats import (
    label_path_for_image,
    parse_points,
    parse_voc_xml,
    parse_yolo_labels_with_lines,
    points_path_for_image,
    read_class_names,
    voc_path_for_image,
    yolo_to_boxes,
)
from cropline.datasets.images import list_images
from cropline.datasets.issues import Issue, make_issue
from cropline.datasets.point_boxes import PointBoxRule, boxes_from_points
from cropline.errors import InputError

LABEL_FORMATS = ("yolo", "voc", "points")

#: Class names used when a YOLO folder has no ``classes.txt`` and none are given: the paper's one class.
DEFAULT_NAMES: tuple[str, ...] = ("maize",)
_NO_LINES = np.zeros(0, dtype=np.int64)


def image_root(root: Path) -> Path:
    """Where the images of a dataset folder are: ``root/images`` when it exists, else ``root``."""
    return root / "images" if (root / "images").is_dir() else root


def detect_label_format(root: str | Path) -> str:
    """``yolo`` / ``voc`` / ``points`` from the folders present (in that order of preference)."""
    root = Path(root)
    if (root / "labels").is_dir():
        return "yolo"
    if (root / "annotations").is_dir() or any(image_root(root).rglob("*.xml")):
        return "voc"
    if (root / "points").is_dir():
        return "points"
    raise InputError("no labels/, annotations/ (or *.xml beside the images) or points/ folder", path=root,
                     hint="pass --labels yolo|voc|points to say which")


def label_file_for(image_path: Path, label_format: str) -> Path:
    """The label file an image would have in ``label_format`` (it may not exist)."""
    if label_format == "yolo":
        return label_path_for_image(image_path)
    if label_format == "points":
        return points_path_for_image(image_path)
    voc = voc_path_for_image(image_path)
    beside = image_path.with_suffix(".xml")
    return voc if voc.exists() or not beside.exists() else beside


def resolve_names(root: Path, names: Sequence[str] | None) -> tuple[tuple[str, ...], str]:
    """Class names and where they came from: given > ``classes.txt`` > :data:`DEFAULT_NAMES`."""
    if names:
        return tuple(names), "given"
    for candidate in (root / "classes.txt", root / "labels" / "classes.txt"):
        if candidate.is_file():
            return read_class_names(candidate), str(candidate)
    return DEFAULT_NAMES, "default"


@dataclass(frozen=True)
class LabelledImage:
    """One image's labels as read: boxes in pixels, the points they came from (``(0, 2)`` if none), issues.

    Attributes:
        boxes: boxes in image pixels.
        uv_px: shape ``(P, 2)`` plant points in image pixels (points format only; else ``(0, 2)``).
        estimated: shape ``(N,)`` bool, for point-derived boxes whether the plant extent was found.
        label_path: the label file used, ``None`` when there is none (a background image).
        line_no: shape ``(N,)`` int64, the line of each box in ``label_path`` (for reports).
    """

    boxes: ImageBoxes
    uv_px: np.ndarray
    estimated: np.ndarray
    label_path: Path | None
    line_no: np.ndarray


def read_labels_for_image(image_path: Path, image_wh_px: tuple[int, int], label_format: str,
                          names: Sequence[str], rule: PointBoxRule | None = None,
                          image_bgr: np.ndarray | None = None) -> tuple[LabelledImage, list[Issue]]:
    """Read the labels of one image; bad entries are dropped and returned as issues (the rest is kept).

    A missing label file gives no boxes and a ``missing-label`` warning. Point labels become boxes by
    ``rule`` (the ``exg`` rule needs ``image_bgr``).
    """
    if label_format not in LABEL_FORMATS:
        raise InputError(f"unknown label format {label_format!r}; expected one of {list(LABEL_FORMATS)}")
    path = label_file_for(image_path, label_format)
    none = np.zeros((0, 2))
    if not path.exists():
        issue = make_issue("missing-label", "image has no label file (treated as background)", image_path,
                           severity="warning")
        return LabelledImage(ImageBoxes.empty(image_wh_px), none, np.zeros(0, bool), None, _NO_LINES), [issue]
    issues: list[Issue]
    if label_format == "yolo":
        labels, lines, issues = parse_yolo_labels_with_lines(path, num_classes=len(names))
        boxes = yolo_to_boxes(labels, image_wh_px)
        return LabelledImage(boxes, none, np.zeros(len(boxes), bool), path, lines), issues
    if label_format == "voc":
        ann, issues = parse_voc_xml(path)
        if ann is None:
            return LabelledImage(ImageBoxes.empty(image_wh_px), none, np.zeros(0, bool), path, _NO_LINES), issues
        if ann.image_wh_px is not None and ann.image_wh_px != image_wh_px:
            issues.append(make_issue("size-mismatch", f"<size> says {ann.image_wh_px[0]}×{ann.image_wh_px[1]} but "
                                     f"the image is {image_wh_px[0]}×{image_wh_px[1]} (EXIF rotation?)", path,
                                     severity="warning"))
        boxes, more = ann.to_boxes(names, image_wh_px, path)
        lines = ann.line_no[[i for i, n in enumerate(ann.names) if n in set(names)]]
        return LabelledImage(boxes, none, np.zeros(len(boxes), bool), path, lines), issues + more
    uv_px, issues = parse_points(path)
    width, height = image_wh_px
    inside = (uv_px[:, 0] >= 0) & (uv_px[:, 0] < width) & (uv_px[:, 1] >= 0) & (uv_px[:, 1] < height)
    for u, v in uv_px[~inside]:
        issues.append(make_issue("outside-image", f"point ({u:g}, {v:g}) is outside the {width}×{height} image",
                                 path))
    uv_px = uv_px[inside]
    made = boxes_from_points(uv_px, image_wh_px, rule or PointBoxRule(), image_bgr)
    return LabelledImage(made.boxes, uv_px, made.estimated, path, np.zeros(len(uv_px), dtype=np.int64)), issues


def find_images(root: str | Path) -> list[Path]:
    """The images of a dataset folder, sorted (see :func:`image_root`)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("is not a folder", path=root)
    return list_images(image_root(root))
