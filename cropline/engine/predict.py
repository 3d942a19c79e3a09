"""``cropline predict`` as a library call: run a detector over images, folders and videos and save results.

Outputs in ``out_dir`` (written as the run goes; see :func:`predict_sources`): per image ``labels/<name>.txt``
(YOLO ``class cx cy w h conf``, normalised), ``images/<name>.<ext>`` annotated copies, ``detections.json`` in the
COCO results format, ``predictions.json`` (own richer format: source, size, boxes in pixels; ``.jsonl`` streamed),
and for a video ``<name>.mp4`` annotated (``mp4v``) with one labels file per frame (``<name>_<frame>.txt``).
``<name>`` is the source's stem, made unique when two sources share one (:func:`output_names`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from cropline.datasets.images import is_image, read_image_bgr
from cropline.detect.base import Detections, Detector
from cropline.detect.nms import xyxy_to_cxcywh
from cropline.errors import CroplineError, InputError
from cropline.fileio import atomic_open, open_video_writer, stream_dir

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
#: Box colour (BGR) and line width of annotated outputs.
BOX_BGR = (0, 0, 255)
BOX_THICKNESS_PX = 2


@dataclass(frozen=True)
class PredictSummary:
    """What a prediction run produced."""

    out_dir: Path
    images: int
    frames: int
    detections: int


def expand_sources(sources: Sequence[str | Path]) -> list[Path]:
    """Images and videos named directly or found (recursively, sorted) in the given folders."""
    found: list[Path] = []
    for src in sources:
        p = Path(src)
        if p.is_dir():
            found += sorted(f for f in p.rglob("*") if f.is_file() and (is_image(f) or _is_video(f)))
        elif p.is_file():
            if not (is_image(p) or _is_video(p)):
                raise InputError("not an image or video file", path=p)
            found.append(p)
        else:
            raise InputError("no such file or folder", path=p)
    if not found:
        raise InputError("no images or videos found", path=", ".join(str(s) for s in sources))
    return found


def _is_video(path: Path) -> bool:
    return path.suffix.lower() in VIDEO_SUFFIXES


def draw_detections(image_bgr: np.ndarray, detections: Detections) -> np.ndarray:
    """A copy of the image with boxes and ``name conf`` labels drawn."""
    out = image_bgr.copy()
    for (u1, v1, u2, v2), conf, cls in zip(detections.xyxy_px, detections.confidence, detections.class_id,
                                           strict=True):
        p1, p2 = (int(round(u1)), int(round(v1))), (int(round(u2)), int(round(v2)))
        cv2.rectangle(out, p1, p2, BOX_BGR, BOX_THICKNESS_PX)
        name = detections.names[cls] if cls < len(detections.names) else str(cls)
        cv2.putText(out, f"{name} {conf:.2f}", (p1[0], max(p1[1] - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    BOX_BGR, 1, cv2.LINE_AA)
    return out


def yolo_lines(detections: Detections, image_hw: tuple[int, int]) -> str:
    """YOLO txt with a confidence column: ``class cx cy w h conf``, normalised by the image size."""
    h, w = image_hw
    cxcywh = xyxy_to_cxcywh(detections.xyxy_px) / [w, h, w, h]
    return "".join(f"{c} {x:.6f} {y:.6f} {bw:.6f} {bh:.6f} {p:.4f}\n"
                   for c, (x, y, bw, bh), p in zip(detections.class_id, cxcywh, detections.confidence, strict=True))


def _record(name: str, detections: Detections, image_hw: tuple[int, int], frame: int | None = None) -> dict:
    rec: dict = {"source": name, "height_px": image_hw[0], "width_px": image_hw[1],
                 "boxes": [{"xyxy_px": [round(float(v), 2) for v in box], "confidence": round(float(conf), 4),
                            "class_id": int(cls), "class_name": detections.names[cls]}
                           for box, conf, cls in zip(detections.xyxy_px, detections.confidence,
                                                     detections.class_id, strict=True)]}
    if frame is not None:
        rec["frame"] = frame
    return rec


def _frames(path: Path) -> Iterator[tuple[np.ndarray, float, int]]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError("cannot open video", path=path)
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if 1.0 <= fps <= 1000.0 else 30.0  # absurd container rates (0, 1e-10, 1e5) → a sane default
    total = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0), 0)
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield frame, fps, total
    finally:
        cap.release()


def output_names(files: Sequence[Path]) -> list[str]:
    """A unique output stem per source: the file's stem, prefixed by its parent folders where stems collide.

    ``a/plot.jpg`` and ``b/plot.jpg`` become ``a__plot`` and ``b__plot`` (never one overwriting the other).
    """
    stems = [f.stem for f in files]
    names = []
    for f in files:
        if stems.count(f.stem) == 1:
            names.append(f.stem)
            continue
        parts = f.resolve().parts[:-1]
        depth = 1
        while True:
            key = "__".join([*parts[-depth:], f.stem])
            others = ["__".join([*o.resolve().parts[:-1][-depth:], o.stem]) for o in files
                      if o is not f and o.stem == f.stem]
            if key not in others or depth >= len(parts):
                break
            depth += 1
        names.append(key)
    seen: dict[str, int] = {}
    unique = []
    for n in names:  # the same file given twice
        seen[n] = seen.get(n, 0) + 1
        unique.append(n if seen[n] == 1 else f"{n}__{seen[n]}")
    return unique


def coco_results(records: Sequence[dict]) -> list[dict]:
    """Detections in the COCO results format (``image_id``, ``category_id``, ``bbox`` [x, y, w, h], ``score``).

    ``image_id`` is the record's index in ``predictions.json`` (which maps it to the source file and frame);
    ``category_id`` is the class id.
    """
    out = []
    for rec in records:
        for b in rec["boxes"]:
            x1, y1, x2, y2 = b["xyxy_px"]
            out.append({"image_id": rec["image_id"], "category_id": b["class_id"],
                        "bbox": [round(x1, 3), round(y1, 3), round(x2 - x1, 3), round(y2 - y1, 3)],
                        "score": round(b["confidence"], 5)})
    return out


def predict_sources(detector: Detector, sources: Sequence[str | Path], out_dir: str | Path, *,
                    save_txt: bool = True, save_json: bool = True, save_images: bool = True,
                    force: bool = False, progress: bool = True) -> PredictSummary:
    """Run ``detector`` on every image and video frame of ``sources``, writing as it goes.

    Labels and annotated images are written per image (a killed run keeps them, and ``predictions.jsonl`` gets
    a line per image or frame); ``detections.json`` (COCO results) and ``predictions.json`` (the richer own
    format: source, size, boxes in pixels, class names) are written at the end. Output names are unique per
    source (:func:`output_names`).
    """
    files = expand_sources(sources)
    names = output_names(files)
    records: list[dict] = []
    n_images = n_frames = n_boxes = 0
    with stream_dir(out_dir, force=force, command="cropline predict") as folder:
        (folder / "labels").mkdir()
        if save_images:
            (folder / "images").mkdir()
        lines = open(folder / "predictions.jsonl", "w", encoding="utf-8") if save_json else None
        bar = tqdm(total=len(files), desc="predict", unit="file", disable=not progress, leave=False)

        def keep(rec: dict) -> None:
            rec["image_id"] = len(records)
            records.append(rec)
            if lines is not None:
                lines.write(json.dumps(rec) + "\n")
                lines.flush()

        try:
            for path, name in zip(files, names, strict=True):
                if _is_video(path):
                    writer = None
                    frames = tqdm(desc=path.name, unit="frame", disable=not progress, leave=False)
                    for index, (frame, fps, total) in enumerate(_frames(path)):
                        if frames.total is None and total:
                            frames.total = total
                            frames.refresh()
                        det = detector(frame)
                        n_frames += 1
                        n_boxes += len(det)
                        if save_txt:
                            (folder / "labels" / f"{name}_{index:06d}.txt").write_text(
                                yolo_lines(det, frame.shape[:2]))
                        if save_json:
                            keep(_record(str(path), det, frame.shape[:2], index))
                        if save_images:
                            if writer is None:
                                h, w = frame.shape[:2]
                                try:
                                    writer = open_video_writer(folder / f"{name}.partial.mp4", "mp4v", fps, (w, h))
                                except CroplineError as exc:
                                    hint = "; ".join(h for h in (exc.hint, "--no-save-images writes the boxes "
                                                                 "without it") if h)
                                    raise type(exc)(exc.detail, path=exc.path, hint=hint) from None
                            writer.write(draw_detections(frame, det))
                        frames.update(1)
                    frames.close()
                    if writer is not None:
                        writer.release()
                        (folder / f"{name}.partial.mp4").replace(folder / f"{name}.mp4")
                    bar.update(1)
                    continue
                image = read_image_bgr(path)
                det = detector(image)
                n_images += 1
                n_boxes += len(det)
                if save_txt:
                    (folder / "labels" / f"{name}.txt").write_text(yolo_lines(det, image.shape[:2]))
                if save_json:
                    keep(_record(str(path), det, image.shape[:2]))
                if save_images:
                    cv2.imwrite(str(folder / "images" / f"{name}{path.suffix.lower()}"), draw_detections(image, det))
                bar.update(1)
        finally:
            bar.close()
            if lines is not None:
                lines.close()
        if save_json:
            with atomic_open(folder / "predictions.json", "w", encoding="utf-8") as fh:
                json.dump({"names": list(detector.names), "results": records}, fh, indent=1)
            with atomic_open(folder / "detections.json", "w", encoding="utf-8") as fh:
                json.dump(coco_results(records), fh)
    return PredictSummary(Path(out_dir), n_images, n_frames, n_boxes)
