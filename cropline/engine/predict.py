"""``cropline predict`` as a library call: run a detector over images, folders and videos and save results.

Outputs in ``out_dir``: per image ``labels/<stem>.txt`` (YOLO ``class cx cy w h conf``, normalised),
``images/<name>`` annotated copies, one ``detections.json`` for the whole run (boxes in original pixels), and for
a video ``<stem>.mp4`` annotated (``mp4v``) with one labels file per frame (``<stem>_<frame>.txt``).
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
from cropline.errors import InputError
from cropline.fileio import atomic_dir, atomic_open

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
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield frame, fps, total
    finally:
        cap.release()


def predict_sources(detector: Detector, sources: Sequence[str | Path], out_dir: str | Path, *,
                    save_txt: bool = True, save_json: bool = True, save_images: bool = True,
                    force: bool = False, progress: bool = True) -> PredictSummary:
    """Run ``detector`` on every image and video frame of ``sources``; write the outputs atomically."""
    files = expand_sources(sources)
    records: list[dict] = []
    n_images = n_frames = n_boxes = 0
    with atomic_dir(out_dir, force=force) as tmp:
        (tmp / "labels").mkdir()
        if save_images:
            (tmp / "images").mkdir()
        for path in tqdm(files, desc="predict", disable=not progress):
            if _is_video(path):
                writer = None
                for index, (frame, fps, _) in enumerate(_frames(path)):
                    det = detector(frame)
                    n_frames += 1
                    n_boxes += len(det)
                    if save_txt:
                        (tmp / "labels" / f"{path.stem}_{index:06d}.txt").write_text(yolo_lines(det, frame.shape[:2]))
                    if save_json:
                        records.append(_record(path.name, det, frame.shape[:2], index))
                    if save_images:
                        if writer is None:
                            h, w = frame.shape[:2]
                            writer = cv2.VideoWriter(str(tmp / f"{path.stem}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                                                     fps, (w, h))
                        writer.write(draw_detections(frame, det))
                if writer is not None:
                    writer.release()
                continue
            image = read_image_bgr(path)
            det = detector(image)
            n_images += 1
            n_boxes += len(det)
            if save_txt:
                (tmp / "labels" / f"{path.stem}.txt").write_text(yolo_lines(det, image.shape[:2]))
            if save_json:
                records.append(_record(path.name, det, image.shape[:2]))
            if save_images:
                cv2.imwrite(str(tmp / "images" / path.name), draw_detections(image, det))
        if save_json:
            with atomic_open(tmp / "detections.json", "w", encoding="utf-8") as fh:
                json.dump({"names": list(detector.names), "results": records}, fh, indent=1)
    return PredictSummary(Path(out_dir), n_images, n_frames, n_boxes)
