"""The patch of ground a mounted camera sees: exact (through the camera model) and the paper's Eq. 1–3.

The paper estimates the view as a rectangle, ``W = 2h·tan(θh/2)`` and ``H = 2h·tan((θv − α)/2)`` (its 4.6 m ×
1.25 m). A pitched camera actually sees a trapezoid that starts some way ahead of the mount and, when the horizon
is in view, runs off to infinity; :func:`exact_footprint` traces the image border onto the ground and cuts the
far side at ``max_range_mm`` ahead of the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.geometry.camera import CameraModel

DEFAULT_MAX_RANGE_MM = 20_000.0


@dataclass(frozen=True)
class Footprint:
    """Ground footprint of the view in the tractor frame (mm).

    Attributes:
        polygon_xy_tractor_mm: shape ``(M, 2)``, the outline, image border order (bottom edge first).
        near_mm, far_mm: forward distance ``Y`` of the view's centre column at the image bottom and top
            (``far_mm`` capped at the range limit when the horizon is in view, then ``far_clipped`` is True).
        width_near_mm, width_centre_mm, width_far_mm: lateral extent of the polygon at ``near``, midway, ``far``.
        horizon_v_px: image row of the horizon at the centre column (negative: above the image).
    """

    polygon_xy_tractor_mm: np.ndarray
    near_mm: float
    far_mm: float
    far_clipped: bool
    width_near_mm: float
    width_centre_mm: float
    width_far_mm: float
    horizon_v_px: float
    max_range_mm: float

    @property
    def length_mm(self) -> float:
        return self.far_mm - self.near_mm


@dataclass(frozen=True)
class PaperFootprint:
    """The paper's approximation (Eq. 1–3): ``W = 2h tan(θh/2)``, ``H = 2h tan((θv − α)/2)``, in mm."""

    width_mm: float
    length_mm: float
    fov_h_deg: float
    fov_v_deg: float


def paper_footprint(height_mm: float, pitch_deg: float, fov_h_deg: float, fov_v_deg: float) -> PaperFootprint:
    """The paper's Eq. 1–3 as printed (its 85°×58°, 30°, 2.5 m give 4.58 m × 1.25 m)."""
    w = 2 * height_mm * math.tan(math.radians(fov_h_deg) / 2)
    h = 2 * height_mm * math.tan(math.radians(fov_v_deg - pitch_deg) / 2)
    return PaperFootprint(width_mm=w, length_mm=h, fov_h_deg=fov_h_deg, fov_v_deg=fov_v_deg)


def _clip_down(model: CameraModel, u: float, v: float, max_range_mm: float) -> np.ndarray:
    """Ground point of pixel ``(u, v)``; if it misses the ground or lies beyond range, walk down its column."""
    y_cam = model.mount.forward_mm

    def ok(vv: float) -> bool:
        g = model.pixel_to_ground(np.array([[u, vv]]))[0]
        return bool(np.isfinite(g[0])) and (g[1] - y_cam) <= max_range_mm

    h = float(model.intrinsics.height_px)
    if ok(v):
        return model.pixel_to_ground(np.array([[u, v]]))[0]
    if not ok(h):
        return np.array([np.nan, np.nan])
    lo, hi = v, h  # lo fails, hi ok
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return model.pixel_to_ground(np.array([[u, hi]]))[0]


def width_at(polygon: np.ndarray, y_mm: float) -> float:
    """Lateral extent of a closed polygon's intersection with the line ``Y = y_mm``."""
    xs = []
    p = np.vstack((polygon, polygon[:1]))
    for (x1, y1), (x2, y2) in zip(p[:-1], p[1:], strict=True):
        if (y1 - y_mm) * (y2 - y_mm) <= 0 and y1 != y2:
            xs.append(x1 + (y_mm - y1) * (x2 - x1) / (y2 - y1))
    return float(max(xs) - min(xs)) if len(xs) >= 2 else float("nan")


def exact_footprint(model: CameraModel, *, max_range_mm: float = DEFAULT_MAX_RANGE_MM,
                    samples_per_edge: int = 64) -> Footprint:
    """Trace the image border onto the ground (undistorting each border pixel)."""
    w, h = float(model.intrinsics.width_px), float(model.intrinsics.height_px)
    n = samples_per_edge
    # bottom edge left→right, right edge bottom→top, top edge right→left, left edge top→bottom
    border = np.vstack((
        np.column_stack((np.linspace(0, w, n), np.full(n, h))),
        np.column_stack((np.full(n, w), np.linspace(h, 0, n))),
        np.column_stack((np.linspace(w, 0, n), np.zeros(n))),
        np.column_stack((np.zeros(n), np.linspace(0, h, n))),
    ))
    pts = np.array([_clip_down(model, u, v, max_range_mm) for u, v in border])
    pts = pts[np.isfinite(pts[:, 0])]
    if len(pts) < 3:
        from cropline.errors import InputError

        bottom = model.pixel_to_ground(np.array([[w / 2, h - 0.5]]))[0]
        if np.isfinite(bottom[0]) and np.hypot(*(bottom - model.mount.forward_mm * np.array([0, 1]))) > max_range_mm:
            raise InputError(f"no ground lies within the range limit {max_range_mm:g} mm (the nearest ground in "
                             f"view is {bottom[1] / 1000:.2f} m ahead)", field="max_range_mm")
        raise InputError("the camera does not see the ground: the horizon lies below the image bottom",
                         field="mount_pitch_deg")
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-6, axis=1)
    polygon = pts[keep]

    cx = model.intrinsics.cx
    near = model.pixel_to_ground(np.array([[cx, h]]))[0]
    far = _clip_down(model, cx, 0.0, max_range_mm)
    far_direct = model.pixel_to_ground(np.array([[cx, 0.0]]))[0]
    clipped = not (np.isfinite(far_direct[0]) and abs(far_direct[1] - far[1]) < 1e-6)
    near_y, far_y = float(near[1]), float(far[1])
    return Footprint(
        polygon_xy_tractor_mm=polygon,
        near_mm=near_y,
        far_mm=far_y,
        far_clipped=clipped,
        width_near_mm=width_at(polygon, near_y + 1e-6),
        width_centre_mm=width_at(polygon, 0.5 * (near_y + far_y)),
        width_far_mm=width_at(polygon, far_y - 1e-6),
        horizon_v_px=model.horizon_v_px(),
        max_range_mm=max_range_mm,
    )
