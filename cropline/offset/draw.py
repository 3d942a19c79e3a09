"""Annotated frames: boxes, fitted rows projected back into the image, and an offset gauge."""

from __future__ import annotations

import math

import cv2
import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.offset.pipeline import FrameResult

GREEN, YELLOW, RED, CYAN, WHITE, GREY = (60, 220, 60), (0, 220, 255), (40, 40, 230), (230, 200, 0), (255, 255, 255), (140, 140, 140)
STATE_COLOURS = {"tracking": GREEN, "coasting": YELLOW, "lost": RED}


def _row_polyline(model: CameraModel, x0_mm: float, slope: float, y_range_mm: tuple[float, float]) -> np.ndarray:
    ys = np.linspace(*y_range_mm, 40)
    uv = model.ground_to_pixel(np.column_stack((x0_mm + slope * ys, ys)))
    return uv[np.isfinite(uv[:, 0])]


def _draw_image_rows(img: np.ndarray, rows) -> None:
    """Rows found in image space (no calibration): row 0 red, its neighbours yellow."""
    v = np.arange(img.shape[0]) + 0.5
    for j, k in enumerate(rows.k):
        u = rows.u_px[:, j]
        ok = np.isfinite(u)
        if ok.sum() >= 2:
            pts = np.column_stack((u[ok], v[ok])).astype(np.int32)
            cv2.polylines(img, [pts], False, RED if k == 0 else YELLOW, 2 if k == 0 else 1, cv2.LINE_AA)


def annotate(image_bgr: np.ndarray, result: FrameResult, model: CameraModel | None, *, gauge_range_mm: float = 300.0,
             implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A copy of the frame with detections, rows and a gauge of the filtered offset (±``gauge_range_mm``)."""
    img = image_bgr.copy()
    h, w = img.shape[:2]
    for box in result.detections.xyxy_px.astype(int):
        cv2.rectangle(img, (box[0], box[1]), (box[2], box[3]), GREEN, 1, cv2.LINE_AA)
    if result.points is not None:
        for (u, v), k in zip(result.points.uv_px, result.fit.row_index if result.fit is not None else
                             np.full(len(result.points), -1), strict=True):
            cv2.circle(img, (int(round(u)), int(round(v))), 3, CYAN if k == 0 else WHITE, -1, cv2.LINE_AA)
    if model is None:
        if result.image_rows is not None:
            _draw_image_rows(img, result.image_rows)
        _draw_gauge(img, result, gauge_range_mm)
        return img
    near = model.pixel_to_ground(np.array([[model.intrinsics.cx, h - 1.0]]))[0]
    y0 = float(near[1]) if np.isfinite(near[1]) else model.mount.forward_mm + 1000
    y_range = (y0, y0 + 8000.0)
    if result.fit is not None:
        for row in result.fit.rows:
            line = _row_polyline(model, row.line.x0_mm, row.line.slope, y_range)
            if len(line) >= 2:
                cv2.polylines(img, [np.round(line).astype(np.int32)], False, RED if row.index == 0 else YELLOW,
                              2 if row.index == 0 else 1, cv2.LINE_AA)
    out = result.output
    # the filtered target row, drawn thin in the state colour
    if math.isfinite(out.offset_mm):
        imp_x, imp_y = implement_xy_tractor_mm
        slope = -math.tan(math.radians(out.heading_deg))
        x_row_at_imp = imp_x - out.offset_mm
        line = _row_polyline(model, x_row_at_imp - slope * imp_y, slope, y_range)
        if len(line) >= 2:
            cv2.polylines(img, [np.round(line).astype(np.int32)], False, STATE_COLOURS[out.state], 1, cv2.LINE_AA)
    _draw_gauge(img, result, gauge_range_mm)
    return img


def _draw_gauge(img: np.ndarray, result: FrameResult, gauge_range_mm: float) -> None:
    h, w = img.shape[:2]
    out = result.output
    # gauge: a bar across the bottom, the marker where the implement sits relative to the row
    bar_y, half = h - 22, int(w * 0.35)
    cx = w // 2
    cv2.rectangle(img, (cx - half - 4, bar_y - 12), (cx + half + 4, bar_y + 12), (30, 30, 30), -1)
    cv2.line(img, (cx - half, bar_y), (cx + half, bar_y), GREY, 1)
    for tick in (-1.0, -0.5, 0.0, 0.5, 1.0):
        x = int(cx + tick * half)
        cv2.line(img, (x, bar_y - 6), (x, bar_y + 6), WHITE if tick == 0 else GREY, 1)
    colour = STATE_COLOURS.get(out.state, RED)
    if math.isfinite(out.offset_mm):
        x = int(cx + np.clip(out.offset_mm / gauge_range_mm, -1.05, 1.05) * half)
        cv2.circle(img, (x, bar_y), 7, colour, -1, cv2.LINE_AA)
        heading = f"{out.heading_deg:+5.1f} deg" if math.isfinite(out.heading_deg) else "heading n/a"
        text = f"{out.offset_mm:+6.0f} mm  {heading}  {out.state}"
    else:
        text = f"ROW LOST ({result.status})"
    cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, colour, 1, cv2.LINE_AA)
    sub = f"frame {result.index}  t={result.time_s:6.2f}s  plants {len(result.detections)}  " \
          f"rows {0 if result.measurement is None else result.measurement.n_rows}"
    cv2.putText(img, sub, (8, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, sub, (8, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.45, WHITE, 1, cv2.LINE_AA)
    cv2.putText(img, f"+-{gauge_range_mm:.0f} mm  (+ = implement right of row)", (cx - half, bar_y - 15),
                cv2.FONT_HERSHEY_SIMPLEX, 0.35, WHITE, 1, cv2.LINE_AA)
