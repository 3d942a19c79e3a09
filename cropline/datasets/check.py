"""Dataset checks: what is broken or suspicious in a labelled folder or a dataset YAML, file by file.

Found (``kind`` of each :class:`~.issues.Issue`):

* images: ``bad-image`` — corrupt or truncated (fully decoded with Pillow, which raises on a cut-off stream);
* label lines: ``field-count``, ``not-a-number``, ``bad-class``, ``unknown-class``, ``negative-size``,
  ``zero-size``, ``outside-image``; VOC: ``bad-xml`` (with the parser's line), ``missing-field``, ``bad-size``,
  ``size-mismatch`` (``<size>`` differs from the image, often an EXIF rotation);
* ``duplicate-box`` — two boxes of one class in one image with IoU ≥ ``duplicate_iou`` (a double click);
* ``missing-label`` (warning) — an image without a label file, which YOLO trains as background;
* ``orphan-label`` — a label file whose image does not exist.

Everything else is still scanned: a bad line drops that line, a bad image that image. The scan also collects
box sizes and per-image counts for :mod:`cropline.datasets.stats`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cropline.datasets.boxes import iou_xyxy
from cropline.datasets.images import IMAGE_SUFFIXES, read_image_bgr
from cropline.datasets.issues import ERROR, Issue, make_issue
from cropline.datasets.layout import load_dataset_yaml
from cropline.datasets.sources import (
    LABEL_FORMATS,
    detect_label_format,
    find_images,
    label_file_for,
    read_labels_for_image,
    resolve_names,
)
from cropline.errors import InputError

#: Default IoU above which two same-class boxes of one image count as a duplicate.
DUPLICATE_IOU = 0.9
_LABEL_FOLDERS = {"yolo": ("labels", ".txt"), "voc": ("annotations", ".xml"), "points": ("points", ".txt")}


@dataclass
class SplitScan:
    """What was found in one split (or the whole folder, split ``"all"``).

    Attributes:
        images: image files seen; ``bad_images`` of them could not be decoded.
        labelled: images with a label file; ``background`` of those have no boxes.
        box_wh_px: shape ``(M, 2)`` width and height of every kept box, pixels.
        box_class: shape ``(M,)`` class of every kept box.
        boxes_per_image: shape ``(images − bad_images,)`` kept boxes per readable image.
        image_wh_px: shape ``(images − bad_images, 2)`` image sizes.
    """

    name: str
    images: int = 0
    bad_images: int = 0
    labelled: int = 0
    background: int = 0
    box_wh_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    box_class: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    boxes_per_image: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    image_wh_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    @property
    def boxes(self) -> int:
        return len(self.box_class)


@dataclass(frozen=True)
class DatasetScan:
    """The result of :func:`check_dataset`: per-split scans, class names, and every issue found."""

    splits: tuple[SplitScan, ...]
    names: tuple[str, ...]
    names_from: str
    label_format: str
    issues: tuple[Issue, ...]

    @property
    def errors(self) -> int:
        return sum(1 for issue in self.issues if issue.severity == ERROR)

    @property
    def warnings(self) -> int:
        return len(self.issues) - self.errors

    def issue_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for issue in self.issues:
            counts[issue.kind] = counts.get(issue.kind, 0) + 1
        return dict(sorted(counts.items()))


def check_dataset(data: str | Path, *, label_format: str | None = None, names: Sequence[str] | None = None,
                  duplicate_iou: float = DUPLICATE_IOU, progress: bool = True) -> DatasetScan:
    """Scan a dataset folder (``images/`` + labels) or a dataset YAML (its splits) for problems and statistics."""
    data = Path(data)
    if data.is_file() and data.suffix in (".yaml", ".yml"):
        spec = load_dataset_yaml(data)
        groups = [(split, list(paths)) for split, paths in spec.splits.items() if paths]
        label_format = label_format or "yolo"
        names_used, names_from = tuple(names) if names else spec.names, "given" if names else str(data)
        label_root = None
        if not groups:
            raise InputError("no images in any split", path=data)
    elif data.is_dir():
        groups = [("all", find_images(data))]
        if not groups[0][1]:
            raise InputError("no images found in the folder (nor in its images/ subfolder)", path=data,
                             hint="check the path; images are .jpg, .png, .tif, …")
        label_format = label_format or detect_label_format(data)
        label_root = data / _LABEL_FOLDERS[label_format][0]
        names_used, names_from = resolve_names(data, names)
    else:
        raise InputError("expected a dataset folder or a dataset YAML", path=data)
    if label_format not in LABEL_FORMATS:
        raise InputError(f"unknown label format {label_format!r}")
    issues: list[Issue] = []
    scans = []
    total = sum(len(paths) for _, paths in groups)
    with tqdm(total=total, desc="check", unit="img", disable=not progress) as bar:
        for split, paths in groups:
            scans.append(_scan_split(split, paths, label_format, names_used, duplicate_iou, issues, bar))
            issues += _orphans(paths, label_format, label_root)
    return DatasetScan(tuple(scans), tuple(names_used), names_from, label_format, tuple(issues))


def _scan_split(split: str, paths: Sequence[Path], label_format: str, names: Sequence[str], duplicate_iou: float,
                issues: list[Issue], bar: tqdm) -> SplitScan:
    scan = SplitScan(split)
    wh_all, cls_all, per_image, sizes = [], [], [], []
    for image_path in paths:
        bar.update(1)
        scan.images += 1
        try:
            image = read_image_bgr(image_path)
        except InputError as exc:
            issues.append(make_issue("bad-image", exc.detail, image_path))
            scan.bad_images += 1
            continue
        wh = (image.shape[1], image.shape[0])
        labelled, found = read_labels_for_image(image_path, wh, label_format, names, image_bgr=image)
        issues += found
        boxes = labelled.boxes
        if labelled.label_path is not None:
            scan.labelled += 1
            scan.background += len(boxes) == 0
            issues += _duplicates(boxes.xyxy_px, boxes.class_id, labelled.line_no, labelled.label_path, duplicate_iou)
        wh_all.append(boxes.wh_px)
        cls_all.append(boxes.class_id)
        per_image.append(len(boxes))
        sizes.append(wh)
    if wh_all:
        scan.box_wh_px = np.concatenate(wh_all)
        scan.box_class = np.concatenate(cls_all)
        scan.boxes_per_image = np.array(per_image, dtype=np.int64)
        scan.image_wh_px = np.array(sizes, dtype=np.int64)
    return scan


def _duplicates(xyxy: np.ndarray, cls: np.ndarray, lines: np.ndarray, path: Path, threshold: float) -> list[Issue]:
    if len(xyxy) < 2:
        return []
    iou = np.triu(iou_xyxy(xyxy, xyxy), k=1)
    same = (cls[:, None] == cls[None, :]) & (iou >= threshold)
    out = []
    for i, j in zip(*np.nonzero(same), strict=True):
        other = f"line {lines[i]}" if len(lines) and lines[i] else f"box {i + 1}"
        out.append(make_issue("duplicate-box", f"duplicates {other} (IoU {iou[i, j]:.2f})", path,
                              int(lines[j]) if len(lines) and lines[j] else None))
    return out


def _orphans(image_paths: Sequence[Path], label_format: str, label_root: Path | None = None) -> list[Issue]:
    """Label files that belong to no image: under ``label_root`` (recursively) and beside these images' labels."""
    folder, suffix = _LABEL_FOLDERS[label_format]
    expected = {label_file_for(p, label_format).resolve() for p in image_paths}
    candidates: dict[Path, Path] = {}  # resolved → as found (for messages in the user's own terms)
    dirs = {label_file_for(p, label_format).parent for p in image_paths}
    for label_dir in dirs:
        if label_dir.is_dir() and (label_format == "voc" or label_dir.name != "images"):
            candidates.update({p.resolve(): p for p in label_dir.glob(f"*{suffix}")})
    if label_root is not None and label_root.is_dir():
        candidates.update({p.resolve(): p for p in label_root.rglob(f"*{suffix}")})
    out = []
    for label in sorted(candidates[r] for r in set(candidates) - expected):
        if label.name == "classes.txt" or label.name.startswith("."):
            continue
        if any(label.with_suffix(s).exists() for s in IMAGE_SUFFIXES):  # VOC XML beside its image
            continue
        image_dir = _image_dir_for(label.parent, folder)
        out.append(make_issue("orphan-label", f"label file has no image ({label.stem}.* not in {image_dir})", label))
    return out


def _image_dir_for(label_dir: Path, folder: str) -> Path:
    parts = list(label_dir.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == folder:
            parts[i] = "images"
            return Path(*parts)
    return label_dir
