"""Whole-folder label conversion: YOLO ↔ LabelImg VOC ↔ COCO JSON, and point labels → boxes.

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

TARGETS = ("yolo", "voc", "both", "coco")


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
    from cropline.datasets.coco import find_coco_json

    if from_format == "coco" or (from_format is None and not (src / "labels").is_dir()
                                 and find_coco_json(src) is not None):
        return _convert_from_coco(src, out, to=to, names=names, force=force, progress=progress)
    images = find_images(src)
    if not images:
        raise InputError("no images found", path=image_root(src))
    from_format = from_format or detect_label_format(src)
    names, _ = resolve_names(src, names)
    root = image_root(src)
    rule = rule or PointBoxRule()
    issues: list[Issue] = []
    boxes_total = skipped = estimated = 0
    coco_entries = []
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
            if to == "coco":
                coco_entries.append((rel.as_posix(), labelled.boxes))
            boxes_total += len(labelled.boxes)
            estimated += int(labelled.estimated.sum())
        if to == "coco":
            _write_coco(tmp / "annotations.json", coco_entries, names)
        with atomic_open(tmp / "classes.txt", "w", encoding="utf-8") as fh:
            fh.write("".join(f"{n}\n" for n in names))
    return ConvertReport(len(images) - skipped, boxes_total, skipped, estimated, tuple(issues))


def _write_coco(path: Path, entries: list, names: Sequence[str]) -> None:
    import json

    from cropline.datasets.coco import coco_document

    with atomic_open(path, "w", encoding="utf-8") as fh:
        json.dump(coco_document(entries, names), fh)


def _convert_from_coco(src: Path, out: str | Path, *, to: str, names: Sequence[str] | None, force: bool,
                       progress: bool) -> ConvertReport:
    """A COCO-layout folder (images + one JSON, :mod:`cropline.datasets.coco`) → YOLO and/or VOC (or COCO)."""
    from cropline.datasets.coco import find_coco_json, read_coco

    json_path = find_coco_json(src)
    if json_path is None:
        raise InputError("no COCO annotations JSON (annotations.json, _annotations.coco.json, instances*.json)",
                         path=src)
    coco = read_coco(json_path)
    if names and tuple(names) != coco.names:
        raise ConfigError(f"--names {list(names)} differ from the file's categories {list(coco.names)}",
                          path=json_path, field="categories")
    names = coco.names
    issues: list[Issue] = []
    entries = []
    boxes_total = skipped = 0
    with atomic_dir(out, force=force) as tmp:
        for file_name, boxes in tqdm(sorted(coco.boxes.items()), desc="convert", unit="img", disable=not progress):
            candidates = [json_path.parent / file_name, image_root(src) / file_name, src / file_name]
            image_path = next((c for c in candidates if c.is_file()), None)
            if image_path is None:
                issues.append(make_issue("missing-image", f"the JSON names {file_name!r} but no such image exists",
                                         json_path))
                skipped += 1
                continue
            wh = image_size_wh(image_path)
            if wh != boxes.image_wh_px:
                issues.append(make_issue("size-mismatch", f"JSON says {boxes.image_wh_px[0]}×{boxes.image_wh_px[1]}"
                                         f" but the image is {wh[0]}×{wh[1]}", image_path, severity="warning"))
            rel = Path(file_name)
            _link_or_copy(image_path, tmp / "images" / rel)
            if to in ("yolo", "both"):
                write_yolo_labels(tmp / "labels" / rel.with_suffix(".txt"), boxes_to_yolo(boxes), atomic=False)
            if to in ("voc", "both"):
                write_voc_xml(tmp / "annotations" / rel.with_suffix(".xml"), boxes, names,
                              image_path=Path(out) / "images" / rel, atomic=False)
            entries.append((rel.as_posix(), boxes))
            boxes_total += len(boxes)
        if to == "coco":
            _write_coco(tmp / "annotations.json", entries, names)
        with atomic_open(tmp / "classes.txt", "w", encoding="utf-8") as fh:
            fh.write("".join(f"{n}\n" for n in names))
    return ConvertReport(len(entries), boxes_total, skipped, 0, tuple(issues))


def _link_or_copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        target.hardlink_to(source)
    except OSError:
        shutil.copy2(source, target)
