"""COCO detection annotations (``instances`` JSON): read and write, for interop with the tools people use.

COCO's ``bbox`` is ``[x, y, width, height]`` in pixels from the image's top-left corner — the same pixel
convention as the project's boxes (:mod:`cropline.datasets.boxes`), so the conversion is exact: no half-pixel
shift, no rounding (coordinates are written with full float precision, so YOLO → COCO → YOLO reproduces the
label files). Category ids are written 1-based (COCO's habit; 0 is often read as background) with the class
names in id order; on reading, categories are sorted by id and mapped to class indices 0..K-1, whatever ids a
file uses (Roboflow exports start at 0 with a super-category).

A dataset folder in COCO layout is ``images/`` plus one JSON: ``annotations.json`` (what cropline writes),
``_annotations.coco.json`` (Roboflow) or ``instances*.json`` (COCO itself), in the folder or in ``annotations/``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.datasets.boxes import ImageBoxes
from cropline.errors import ConfigError

COCO_NAMES = ("annotations.json", "_annotations.coco.json")


def find_coco_json(root: str | Path) -> Path | None:
    """The COCO JSON of a dataset folder (see the module docstring), or ``None``."""
    root = Path(root)
    for folder in (root, root / "annotations", root / "images"):
        for name in COCO_NAMES:
            if (folder / name).is_file():
                return folder / name
        found = sorted(folder.glob("instances*.json")) if folder.is_dir() else []
        if found:
            return found[0]
    return None


@dataclass(frozen=True)
class CocoDataset:
    """What a COCO file says: class names (index order) and boxes per image ``file_name``."""

    names: tuple[str, ...]
    boxes: dict[str, ImageBoxes]
    path: Path


def _fail(path: Path, field: str, why: str) -> ConfigError:
    return ConfigError(why, path=path, field=field)


def read_coco(path: str | Path) -> CocoDataset:
    """Read a COCO instances file; every malformed entry is a :class:`ConfigError` naming the field."""
    path = Path(path)
    try:
        doc = json.loads(path.read_bytes())
    except UnicodeDecodeError:
        raise _fail(path, "file", "not a text JSON file (binary content)") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    if not isinstance(doc, dict):
        raise _fail(path, "file", "expected a COCO object with images, annotations and categories")
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise _fail(path, key, "missing, or not a list")
    cats = []
    for i, c in enumerate(doc["categories"]):
        if not isinstance(c, dict) or not isinstance(c.get("id"), int) or not isinstance(c.get("name"), str):
            raise _fail(path, f"categories[{i}]", "expected {'id': int, 'name': str}")
        cats.append((c["id"], c["name"]))
    if not cats:
        raise _fail(path, "categories", "is empty; a dataset needs at least one class")
    cats.sort()
    if len({cid for cid, _ in cats}) != len(cats):
        raise _fail(path, "categories", "two categories share an id")
    index = {cid: k for k, (cid, _) in enumerate(cats)}
    images: dict[int, tuple[str, int, int]] = {}
    for i, im in enumerate(doc["images"]):
        ok = isinstance(im, dict) and isinstance(im.get("id"), int) and isinstance(im.get("file_name"), str)
        w, h = (im.get("width"), im.get("height")) if ok else (None, None)
        if not ok or not isinstance(w, int) or not isinstance(h, int) or w <= 0 or h <= 0:
            raise _fail(path, f"images[{i}]", "expected id, file_name and positive integer width/height")
        images[im["id"]] = (im["file_name"], w, h)
    per_image: dict[int, tuple[list, list]] = {k: ([], []) for k in images}
    for i, a in enumerate(doc["annotations"]):
        where = f"annotations[{i}]"
        if not isinstance(a, dict) or a.get("image_id") not in images:
            raise _fail(path, where, "image_id names no image")
        if a.get("category_id") not in index:
            raise _fail(path, where, f"category_id {a.get('category_id')!r} names no category")
        bbox = a.get("bbox")
        if (not isinstance(bbox, list) or len(bbox) != 4
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in bbox)):
            raise _fail(path, where, "bbox must be four finite numbers [x, y, width, height]")
        if bbox[2] <= 0 or bbox[3] <= 0:
            raise _fail(path, where, f"bbox {bbox} has no area")
        if a.get("iscrowd"):
            continue  # crowd regions are not objects to detect (COCO's evaluator ignores them too)
        x, y, bw, bh = (float(v) for v in bbox)
        per_image[a["image_id"]][0].append((x, y, x + bw, y + bh))
        per_image[a["image_id"]][1].append(index[a["category_id"]])
    boxes = {}
    for iid, (name, w, h) in images.items():
        xyxy, cls = per_image[iid]
        boxes[name] = ImageBoxes(np.asarray(xyxy, dtype=np.float64).reshape(-1, 4),
                                 np.asarray(cls, dtype=np.int64), (w, h))
    return CocoDataset(tuple(n for _, n in cats), boxes, path)


def coco_document(entries: Sequence[tuple[str, ImageBoxes]], names: Sequence[str]) -> dict:
    """A COCO instances document for ``(file_name, boxes)`` pairs (ids 1-based, see the module docstring)."""
    images, annotations = [], []
    for image_id, (name, b) in enumerate(entries, start=1):
        w, h = b.image_wh_px
        images.append({"id": image_id, "file_name": name, "width": int(w), "height": int(h)})
        for (x1, y1, x2, y2), cls in zip(b.xyxy_px.tolist(), b.class_id.tolist(), strict=True):
            annotations.append({"id": len(annotations) + 1, "image_id": image_id, "category_id": int(cls) + 1,
                                "bbox": [x1, y1, x2 - x1, y2 - y1], "area": (x2 - x1) * (y2 - y1),
                                "iscrowd": 0})
    return {"info": {"description": "written by cropline"}, "images": images, "annotations": annotations,
            "categories": [{"id": k + 1, "name": n, "supercategory": "plant"} for k, n in enumerate(names)]}
