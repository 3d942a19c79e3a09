"""A run back from its MCAP log: what it holds, and ``annotated.mp4`` + ``offsets.csv`` rebuilt from it.

The video is drawn from the log alone: each logged camera frame (JPEG) with its ``foxglove.ImageAnnotations``
(boxes, plant points, rows, as logged) and a gauge of that frame's ``/cropline/offset`` record. A log written with
``--log-every N`` has every N-th frame in the video; ``offsets.csv`` always has every frame. Works on a log whose
writer never finished (a killed run): everything up to the last complete record is used.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cropline.fileio import open_video_writer
from cropline.offset.run import CSV_COLUMNS
from cropline.record.mcap_log import McapContents, iter_messages, write_offsets_csv
from cropline.record.messages import (
    STATE_COLOURS,
    TOPIC_ANNOTATIONS,
    TOPIC_IMAGE,
    TOPIC_OFFSET,
    csv_row_from_record,
)

RED, WHITE, GREY = (40, 40, 230), (255, 255, 255), (140, 140, 140)


@dataclass
class ReplayResult:
    contents: McapContents
    frames_drawn: int = 0
    rows: int = 0
    outputs: dict[str, str] = field(default_factory=dict)


def _bgr(color: dict) -> tuple[int, int, int]:
    return (int(round(255 * color["b"])), int(round(255 * color["g"])), int(round(255 * color["r"])))


def draw_annotations(image_bgr: np.ndarray, ann: dict) -> None:
    """Draw a ``foxglove.ImageAnnotations`` message onto ``image_bgr`` in place (points, lines, polygons, texts)."""
    for p in ann.get("points", []):
        pts = np.array([[q["x"], q["y"]] for q in p["points"]], dtype=np.float64)
        if not len(pts):
            continue
        colour, thick = _bgr(p["outline_color"]), max(int(round(p.get("thickness", 1))), 1)
        if p["type"] == 1:  # POINTS
            colours = p.get("outline_colors") or []
            for i, (u, v) in enumerate(pts):
                c = _bgr(colours[i]) if i < len(colours) else colour
                cv2.circle(image_bgr, (int(round(u)), int(round(v))), max(thick // 2, 2), c, -1, cv2.LINE_AA)
        elif p["type"] in (2, 3):  # LINE_LOOP, LINE_STRIP
            cv2.polylines(image_bgr, [np.round(pts).astype(np.int32)], p["type"] == 2, colour, thick, cv2.LINE_AA)
        elif p["type"] == 4:  # LINE_LIST
            for a, b in zip(pts[0::2], pts[1::2], strict=False):
                cv2.line(image_bgr, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), colour, thick,
                         cv2.LINE_AA)
    for t in ann.get("texts", []):
        pos = (int(t["position"]["x"]), int(t["position"]["y"]))
        scale = t.get("font_size", 16) / 30.0
        cv2.putText(image_bgr, t["text"], pos, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image_bgr, t["text"], pos, cv2.FONT_HERSHEY_SIMPLEX, scale, _bgr(t["text_color"]), 1, cv2.LINE_AA)


def draw_gauge(image_bgr: np.ndarray, record: dict | None, gauge_range_mm: float = 300.0) -> None:
    """The offset gauge of ``annotated.mp4`` from a ``cropline.Offset`` record."""
    h, w = image_bgr.shape[:2]
    bar_y, half, cx = h - 22, int(w * 0.35), w // 2
    cv2.rectangle(image_bgr, (cx - half - 4, bar_y - 12), (cx + half + 4, bar_y + 12), (30, 30, 30), -1)
    cv2.line(image_bgr, (cx - half, bar_y), (cx + half, bar_y), GREY, 1)
    for tick in (-1.0, -0.5, 0.0, 0.5, 1.0):
        x = int(cx + tick * half)
        cv2.line(image_bgr, (x, bar_y - 6), (x, bar_y + 6), WHITE if tick == 0 else GREY, 1)
    offset = None if record is None else record.get("offset_mm")
    if offset is not None and math.isfinite(offset):
        x = int(cx + np.clip(offset / gauge_range_mm, -1.05, 1.05) * half)
        cv2.circle(image_bgr, (x, bar_y), 7, STATE_COLOURS.get(record.get("state"), RED), -1, cv2.LINE_AA)


def replay_mcap(path: str | Path, out_dir: str | Path | None = None, *, force: bool = False,
                fps: float | None = None) -> ReplayResult:
    """Read a log through; with ``out_dir``, write ``annotated.mp4`` and ``offsets.csv`` there (complete or not at all).

    ``fps``: the video's frame rate (default: from the log's run metadata and ``log_every``).
    """
    from cropline.fileio import atomic_dir, check_writable

    contents = McapContents(Path(path))
    result = ReplayResult(contents)
    if out_dir is None:
        for _msg in iter_messages(path, topics=(TOPIC_OFFSET,), contents=contents):
            result.rows += 1
        return result
    check_writable(out_dir, force=force)
    rows: list[dict[str, str]] = []
    with atomic_dir(out_dir, force=force) as tmp:
        video = None
        pending: dict | None = None  # {"t": ns, "image": bgr, "ann": dict | None}

        def emit(record: dict | None) -> None:
            nonlocal video, pending
            if pending is None:
                return
            img = pending["image"]
            if pending["ann"] is not None:
                draw_annotations(img, pending["ann"])
            draw_gauge(img, record)
            if video is None:
                meta = contents.metadata.get("cropline.run", {})
                rate = fps or (float(meta.get("fps") or 30.0) / max(int(meta.get("log_every") or 1), 1))
                video = open_video_writer(Path(tmp) / "annotated.mp4", "mp4v", max(min(rate, 240.0), 1.0),
                                          (img.shape[1], img.shape[0]))
            video.write(img)
            result.frames_drawn += 1
            pending = None

        try:
            for msg in iter_messages(path, contents=contents):
                if msg.topic == TOPIC_IMAGE:
                    emit(None)  # an image whose offset record never came (cut log)
                    m = msg.json()
                    buf = np.frombuffer(base64.b64decode(m["data"]), np.uint8)
                    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                    if img is not None:
                        pending = {"t": msg.log_time_ns, "image": img, "ann": None}
                elif msg.topic == TOPIC_ANNOTATIONS and pending is not None and msg.log_time_ns == pending["t"]:
                    pending["ann"] = msg.json()
                elif msg.topic == TOPIC_OFFSET:
                    record = msg.json()
                    rows.append(csv_row_from_record(record, CSV_COLUMNS))
                    if pending is not None and msg.log_time_ns == pending["t"]:
                        emit(record)
            emit(None)
        finally:
            if video is not None:
                video.release()
        write_offsets_csv(rows, Path(tmp) / "offsets.csv")
    result.rows = len(rows)
    result.outputs = {"csv": str(Path(out_dir) / "offsets.csv")}
    if result.frames_drawn:
        result.outputs["video"] = str(Path(out_dir) / "annotated.mp4")
    elif (Path(out_dir) / "annotated.mp4").exists():
        (Path(out_dir) / "annotated.mp4").unlink()
    return result
