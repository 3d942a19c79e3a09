"""Whole-folder label conversion: YOLO ↔ LabelImg VOC, and point labels → boxes.

The output is a new dataset folder with the same images (hard-linked where the file system allows, else
copied), the labels in the requested format(s) and ``classes.txt``. Conversions go through pixel boxes
(:class:`~cropline.datasets.boxes.ImageBoxes`) and the image's real size, so VOC → YOLO → VOC returns the
same integer corners.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from cropline.datasets.formats import boxes_to_yolo, write_voc_xml, write_yolo_labels
from cropline.datasets.images import image_size_wh, read_image_bgr
from cropline.datasets.issues import Issue, count_errors, make_issue
from cropline.datasets.point_boxes import PointBoxRule
from cropline.datasets.sources import (
    detect_label_format,
    find_images,
    image_root,
    read_labels_for_image,
    resolve_names,
)
from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_dir, atomic_open

TARGETS = ("yolo", "voc", "both")


@dataclass(frozen=True)
class ConvertReport:
    images: int
    boxes: int
    skipped_images: int
    estimated_boxes: int
    issues: tuple[Issue, ...]

    @property
    def errors(self) -> int:
        return count_errors(self.issues)

    def summary(self) -> str:
        text = f"{self.images} images, {self.boxes} boxes converted ({self.skipped_images} images skipped)"
        if self.estimated_boxes:
            text += f"; {self.estimated_boxes} boxes from the plant's vegetation extent"
        return text


def convert_dataset(src: str | Path, out: str | Path, *, to: str = "yolo", from_format: str | None = None,
                    names: Sequence[str] | None = None, rule: PointBoxRule | None = None, force: bool = False,
                    progress: bool = True) -> ConvertReport:
    """Convert the labels of ``src`` into ``out/labels`` (YOLO) and/or ``out/annotations`` (VOC).

    ``from_format="points"`` turns point labels into boxes by ``rule`` (the ``exg`` rule decodes each image).
    """
    if to not in TARGETS:
        raise ConfigError(f"unknown target {to!r}; expected one of {list(TARGETS)}", field="to")
    src = Path(src)
    images = find_images(src)
    if not images:
        raise InputError("no images found", path=image_root(src))
    from_format = from_format or detect_label_format(src)
    names, _ = resolve_names(src, names)
    root = image_root(src)
    rule = rule or PointBoxRule()
    issues: list[Issue] = []
    boxes_total = skipped = estimated = 0
    with atomic_dir(out, force=force) as tmp:
        for image_path in tqdm(images, desc="convert", unit="img", disable=not progress):
            needs_pixels = from_format == "points" and rule.method == "exg"
            try:
                image = read_image_bgr(image_path) if needs_pixels else None
                wh = (image.shape[1], image.shape[0]) if image is not None else image_size_wh(image_path)
            except InputError as exc:
                issues.append(make_issue("bad-image", exc.detail, image_path))
                skipped += 1
                continue
            labelled, found = read_labels_for_image(image_path, wh, from_format, names, rule, image)
            issues += found
            rel = image_path.relative_to(root)
            target_image = tmp / "images" / rel
            _link_or_copy(image_path, target_image)
            if to in ("yolo", "both"):
                write_yolo_labels(tmp / "labels" / rel.with_suffix(".txt"), boxes_to_yolo(labelled.boxes), atomic=False)
            if to in ("voc", "both"):
                write_voc_xml(tmp / "annotations" / rel.with_suffix(".xml"), labelled.boxes, names,
                              image_path=Path(out) / "images" / rel, atomic=False)
            boxes_total += len(labelled.boxes)
            estimated += int(labelled.estimated.sum())
        with atomic_open(tmp / "classes.txt", "w", encoding="utf-8") as fh:
            fh.write("".join(f"{n}\n" for n in names))
    return ConvertReport(len(images) - skipped, boxes_total, skipped, estimated, tuple(issues))


def _link_or_copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        target.hardlink_to(source)
    except OSError:
        shutil.copy2(source, target)
