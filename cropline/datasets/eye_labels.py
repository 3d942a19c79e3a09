"""Plant boxes drawn by eye on real forward frames, turned into a detector dataset.

No proposer we have gives plant boxes on real cab frames that a reviewer could merely accept or reject: the
classical detector's pieces are leaf fragments and rows of merged plants, and the forward model trained on
synthetic views finds about half of the plants and boxes single leaves (docs/model_cards/yolov5n-forward.md).
So the plants are boxed by eye, roughly, on a 50-px grid, and each rough box is then *snapped* to the vegetation
inside it (the ExG mask, :func:`cropline.detect.classical.vegetation_mask`): the box shrinks to the leaves'
extent, so the label's precision is the mask's, not the eye's. Where weeds crowd the plants (grass among the
maize) the snap would grow boxes onto weeds; ``snap off`` keeps such a frame's boxes as drawn.

Only the part of a frame where every plant can be told apart is labelled: the rows at and below ``v_cut``.
The frame is cut there, so no unlabelled plant is left in a training image, which would teach the model to
ignore plants (the synthetic forward views are cut the same way, :mod:`cropline.synth.forward_dataset`).

One label file per frame, in a folder that mirrors the source folder::

    # comment
    v_cut 440        # optional: label rows >= 440 only; the image is cut there (default 0)
    snap off         # optional: keep the boxes as drawn (default: snap to the vegetation inside each box)
    split test       # optional: train (default), val or test; every crop of a frame stays in one split
    120 455 265 525  # one plant: x0 y0 x1 y1, pixels of the full frame (a box cut by v_cut keeps its visible part)

``labels/frames/548.txt`` labels ``SRC/frames/548.jpg`` (any image suffix); ``labels/clip.mp4@12.txt`` labels
frame 12 (from 0) of the video ``SRC/clip.mp4``. A training frame gives three images: the cut frame, and its
left and right halves (the plants twice as large after the resize to the training size); a val/test frame
gives the cut frame only.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cropline.errors import InputError

SPLITS = ("train", "val", "test")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".JPG", ".JPEG", ".PNG")
#: Boxes clipped by ``v_cut`` or by a half's edge to less than this (px) are dropped: a sliver of leaf.
MIN_BOX_PX = (10.0, 20.0)


@dataclass(frozen=True)
class EyeLabels:
    """One frame's eye labels.

    Attributes:
        xyxy_px: ``(N, 4)`` plant boxes in full-frame pixels, as drawn.
        v_cut_px: the first labelled image row.
        snap: snap each box to the vegetation inside it.
        split: ``train``, ``val`` or ``test``.
    """

    xyxy_px: np.ndarray
    v_cut_px: int = 0
    snap: bool = True
    split: str = "train"


def read_eye_labels(path: str | Path) -> EyeLabels:
    """Parse one label file (module docstring); a malformed line raises :class:`InputError` naming file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read eye labels: {exc}", path=path) from None
    v_cut, snap, split, boxes = 0, True, "train", []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        key, *rest = line.split()
        if key == "v_cut":
            if len(rest) != 1 or not rest[0].isdigit():
                raise InputError(f"expected 'v_cut ROW' (a whole number of pixels), got {line!r}", path=path, line=n)
            v_cut = int(rest[0])
        elif key == "snap":
            if rest not in (["on"], ["off"]):
                raise InputError(f"expected 'snap on' or 'snap off', got {line!r}", path=path, line=n)
            snap = rest == ["on"]
        elif key == "split":
            if len(rest) != 1 or rest[0] not in SPLITS:
                raise InputError(f"expected 'split' and one of {', '.join(SPLITS)}, got {line!r}", path=path, line=n)
            split = rest[0]
        else:
            try:
                box = [float(t) for t in line.split()]
            except ValueError:
                raise InputError(f"expected a box 'x0 y0 x1 y1' (pixels) or a v_cut/snap/split line, got {line!r}",
                                 path=path, line=n) from None
            if len(box) != 4 or not all(math.isfinite(b) for b in box):
                raise InputError(f"expected four finite numbers 'x0 y0 x1 y1', got {line!r}", path=path, line=n)
            if not (box[0] < box[2] and box[1] < box[3]):
                raise InputError(f"box corners out of order (need x0 < x1 and y0 < y1): {line!r}", path=path, line=n)
            boxes.append(box)
    xyxy = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return EyeLabels(xyxy, v_cut, snap, split)


def snap_to_vegetation(image_bgr: np.ndarray, labels: EyeLabels, *, pad_px: int = 4,
                       min_pixels: int = 30) -> np.ndarray:
    """The frame's boxes clipped to the labelled region and the image, each shrunk to the vegetation inside it.

    A box with fewer than ``min_pixels`` vegetation pixels keeps its drawn extent (a plant the mask misses);
    boxes left smaller than :data:`MIN_BOX_PX` are dropped. Returns ``(M, 4)`` full-frame pixels.
    """
    from cropline.detect.classical import vegetation_mask

    h, w = image_bgr.shape[:2]
    mask = None
    if labels.snap:
        mask = cv2.morphologyEx(vegetation_mask(image_bgr).astype(np.uint8), cv2.MORPH_OPEN,
                                np.ones((3, 3), np.uint8))
    out = []
    for x0, y0, x1, y1 in labels.xyxy_px:
        b = np.array([max(x0, 0.0), max(y0, float(labels.v_cut_px)), min(x1, float(w)), min(y1, float(h))])
        if mask is not None and b[2] > b[0] and b[3] > b[1]:
            c0, r0, c1, r1 = (int(math.floor(b[0])), int(math.floor(b[1])), int(math.ceil(b[2])), int(math.ceil(b[3])))
            rows, cols = np.nonzero(mask[r0:r1, c0:c1])
            if len(rows) >= min_pixels:
                b = np.array([c0 + cols.min() - pad_px, r0 + rows.min() - pad_px,
                              c0 + cols.max() + 1 + pad_px, r0 + rows.max() + 1 + pad_px], dtype=np.float64)
                b = np.maximum(b, [0.0, labels.v_cut_px, 0.0, labels.v_cut_px])
                b = np.minimum(b, [w, h, w, h])
        if b[2] - b[0] >= MIN_BOX_PX[0] and b[3] - b[1] >= MIN_BOX_PX[1]:
            out.append(b)
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def crops(image_bgr: np.ndarray, boxes_xyxy_px: np.ndarray, v_cut_px: int, *,
          halves: bool) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """``(tag, image, boxes)`` for the frame cut at ``v_cut_px`` and, with ``halves``, its left and right halves.

    Boxes are in the crop's pixels; a box cut by a half's edge keeps its visible part, slivers are dropped.
    """
    cut = image_bgr[v_cut_px:]
    h, w = cut.shape[:2]
    boxes = np.asarray(boxes_xyxy_px, dtype=np.float64).reshape(-1, 4) - [0.0, v_cut_px, 0.0, v_cut_px]
    parts = [("full", 0, w)] + ([("left", 0, w // 2), ("right", w // 2, w)] if halves else [])
    for tag, a, b in parts:
        bb = boxes.copy()
        bb[:, [0, 2]] = np.clip(bb[:, [0, 2]] - a, 0, b - a)
        bb = bb[(bb[:, 2] - bb[:, 0]) >= MIN_BOX_PX[0]]
        yield tag, np.ascontiguousarray(cut[:, a:b]), bb


def _source_image(src: Path, rel: Path, label_path: Path) -> np.ndarray:
    """The frame a label file names (module docstring): an image beside the mirrored path or a video frame."""
    from cropline.sources import read_video_frame

    name = rel.name[: -len(".txt")]
    if "@" in name and name.rsplit("@", 1)[1].isdigit():
        video, index = name.rsplit("@", 1)
        vpath = src / rel.parent / video
        if not vpath.is_file():
            raise InputError(f"the video {vpath} it labels does not exist", path=label_path)
        frame = read_video_frame(vpath, int(index))
        if frame is None:
            raise InputError(f"{vpath} has no frame {index}", path=label_path)
        return frame
    for suffix in IMAGE_SUFFIXES:
        ipath = src / rel.parent / (name + suffix)
        if ipath.is_file():
            image = cv2.imread(str(ipath), cv2.IMREAD_COLOR)
            if image is None:
                raise InputError(f"{ipath} is not a readable image", path=label_path)
            return image
    raise InputError(f"no image {src / rel.parent / name}.* for it", path=label_path)


@dataclass(frozen=True)
class LabelledFrame:
    """One labelled frame, ready to score or to cut: the frame, its labels and the snapped plant boxes.

    Attributes:
        name: the label file's path under the labels folder (``frames/548.txt``).
        image_bgr: the full frame.
        labels: the label file as written.
        plants_xyxy_px: ``(M, 4)`` the plants, snapped and clipped (:func:`snap_to_vegetation`), full-frame pixels.
    """

    name: str
    image_bgr: np.ndarray
    labels: EyeLabels
    plants_xyxy_px: np.ndarray


def label_files(labels_dir: str | Path) -> list[Path]:
    """The label files under ``labels_dir``, sorted; :class:`InputError` when there are none."""
    labels_dir = Path(labels_dir)
    files = sorted(p for p in labels_dir.rglob("*.txt") if p.name != "README.txt")
    if not files:
        raise InputError("no label files (*.txt) in it", path=labels_dir)
    return files


def labelled_frames(src: str | Path, labels_dir: str | Path, *, split: str | None = None) -> Iterator[LabelledFrame]:
    """Every labelled frame under ``labels_dir`` (or those of one ``split``), its image read from ``src``."""
    src, labels_dir = Path(src), Path(labels_dir)
    for path in label_files(labels_dir):
        labels = read_eye_labels(path)
        if split is not None and labels.split != split:
            continue
        rel = path.relative_to(labels_dir)
        image = _source_image(src, rel, path)
        if not 0 <= labels.v_cut_px < image.shape[0] - 1:
            raise InputError(f"v_cut {labels.v_cut_px} is outside the image's {image.shape[0]} rows", path=path)
        yield LabelledFrame(rel.as_posix(), image, labels, snap_to_vegetation(image, labels))


def centre_hits(det_xyxy_px: np.ndarray, plants_xyxy_px: np.ndarray, *, v_min_px: float = 0.0) -> dict[str, int]:
    """Detections against eye-labelled plants by box centre (the eye boxes are too rough for an IoU test).

    Only detections whose centre lies at or below image row ``v_min_px`` count (the labelled rows). Returns
    ``plants``, ``boxes``, ``plants_found`` (plants holding a detection's centre: recall's numerator) and
    ``boxes_on_plants`` (detections whose centre lies in a plant: precision's numerator).
    """
    det = np.asarray(det_xyxy_px, dtype=np.float64).reshape(-1, 4)
    plants = np.asarray(plants_xyxy_px, dtype=np.float64).reshape(-1, 4)
    c = (det[:, :2] + det[:, 2:]) / 2
    c = c[c[:, 1] >= v_min_px]
    inside = ((c[:, None, 0] >= plants[None, :, 0]) & (c[:, None, 0] <= plants[None, :, 2])
              & (c[:, None, 1] >= plants[None, :, 1]) & (c[:, None, 1] <= plants[None, :, 3]))
    return {"plants": len(plants), "boxes": len(c), "plants_found": int(inside.any(axis=0).sum()),
            "boxes_on_plants": int(inside.any(axis=1).sum())}


@dataclass(frozen=True)
class EyeBuildReport:
    """What :func:`build_eye_labelled` wrote: frames, images and boxes per split."""

    frames: dict[str, int]
    images: dict[str, int]
    boxes: dict[str, int]
    plants_drawn: int
    yaml_path: Path

    def summary(self) -> str:
        parts = [f"{s}: {self.frames[s]} frames, {self.images[s]} images, {self.boxes[s]} boxes"
                 for s in SPLITS if self.frames.get(s)]
        return (f"{self.plants_drawn} plants drawn by eye; " + "; ".join(parts) + f"\ndataset YAML: {self.yaml_path}")


def build_eye_labelled(src: str | Path, labels_dir: str | Path, out: str | Path, *, force: bool = False,
                       progress: bool = True) -> EyeBuildReport:
    """Cut, snap and write every labelled frame under ``labels_dir`` into a new YOLO dataset ``out`` (atomically)."""
    from tqdm import tqdm

    from cropline.datasets.boxes import xyxy_px_to_xywhn
    from cropline.datasets.formats import write_yolo_labels
    from cropline.datasets.layout import write_dataset_yaml
    from cropline.fileio import atomic_dir, check_output

    src, labels_dir, out = Path(src), Path(labels_dir), Path(out)
    check_output(out, inputs=[src, labels_dir], force=force)  # never inside, over or around the frames or labels
    n_files = len(label_files(labels_dir))
    frames = dict.fromkeys(SPLITS, 0)
    images = dict.fromkeys(SPLITS, 0)
    boxes = dict.fromkeys(SPLITS, 0)
    drawn = 0
    with atomic_dir(out, force=force) as tmp:
        for frame in tqdm(labelled_frames(src, labels_dir), total=n_files, desc="eye labels", unit="frame",
                          disable=not progress):
            labels = frame.labels
            drawn += len(labels.xyxy_px)
            stem = "_".join(Path(frame.name).with_suffix("").parts).replace("@", "_f")
            for folder in ("images", "labels"):
                (tmp / folder / labels.split).mkdir(parents=True, exist_ok=True)
            frames[labels.split] += 1
            for tag, crop, bb in crops(frame.image_bgr, frame.plants_xyxy_px, labels.v_cut_px,
                                       halves=labels.split == "train"):
                name = f"{stem}_{tag}"
                if not cv2.imwrite(str(tmp / "images" / labels.split / f"{name}.png"), crop):
                    raise InputError("could not write a crop", path=tmp / "images" / labels.split / f"{name}.png")
                wh = (crop.shape[1], crop.shape[0])
                write_yolo_labels(tmp / "labels" / labels.split / f"{name}.txt",
                                  (np.zeros(len(bb), np.int64), xyxy_px_to_xywhn(bb, wh)), atomic=False)
                images[labels.split] += 1
                boxes[labels.split] += len(bb)
        splits = {s: f"images/{s}" for s in SPLITS if frames[s]}
        write_dataset_yaml(tmp / "dataset.yaml", names=["maize"], splits=splits, image_kind="frames",
                           counts={s: {"images": images[s], "boxes": boxes[s]} for s in splits},
                           comment=f"plants boxed by eye on real frames of {src.resolve()} "
                                   f"(labels: {labels_dir.resolve()}), snapped to the ExG mask; "
                                   "cropline.datasets.eye_labels")
    return EyeBuildReport(frames, images, boxes, drawn, out / "dataset.yaml")
