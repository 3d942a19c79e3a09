"""Coordinate frames and the sign convention — defined once, here.

**Image frame** (``uv_px``): pixels, origin at the top-left corner of the top-left pixel (so pixel ``(i, j)``'s
centre is ``(j + 0.5, i + 0.5)`` and the image spans ``[0, W] × [0, H]``), ``u`` to the right, ``v`` down. Shape
``(N, 2)`` arrays hold ``(u, v)``. OpenCV's camera matrices count from pixel centres; the half-pixel conversion
happens in :class:`cropline.geometry.camera.CameraModel` and nowhere else.

**Camera frame** (``xyz_camera_mm``): OpenCV's — origin at the optical centre, ``x`` right, ``y`` down, ``z`` along
the optical axis (forward), millimetres.

**Tractor frame** (``xyz_tractor_mm``, on the ground ``xy_tractor_mm``): right-handed, millimetres, origin on the
ground plane on the tractor's centre line, directly below the tractor's reference point (the paper's "bottom
centre"; the camera mount's ``forward_mm`` and ``lateral_mm`` are measured from it):

* ``X`` — lateral, positive to the **right** (driver's view, facing forward);
* ``Y`` — forward, positive in the direction of travel;
* ``Z`` — up; the ground is ``Z = 0``.

**Field frame**: the centre crop row is the line ``x_field = 0``, running along ``+y_field``; ``x_field`` positive
to the right of the row. A tractor pose in the field is its origin's ``lateral_mm`` (``x_field``) and its
``heading_deg``, positive when the tractor points to the right of the row direction (clockwise seen from above).

**Lateral offset** (the paper's convention): ``offset_mm`` of a point on the tractor (the implement's reference
point) is its signed distance along the tractor's ``X`` axis from the centre row line, measured at that point's
forward position: **positive means the implement is right of the row and must shift left**; negative, left of the
row, shift right. **Heading** ``heading_deg`` is the tractor's heading relative to the row, positive clockwise:
then the row, seen in the tractor frame, runs toward ``-X`` as ``Y`` grows.

A row line in the tractor frame is written ``X = x0_mm + slope * Y`` (``slope = dX/dY``): well conditioned for the
near-``Y``-parallel rows a row-following tractor sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RowLineTractor:
    """A straight row on the ground in the tractor frame: ``X = x0_mm + slope * Y`` (both mm)."""

    x0_mm: float
    slope: float

    def x_at(self, y_mm: float | np.ndarray) -> float | np.ndarray:
        return self.x0_mm + self.slope * np.asarray(y_mm, dtype=np.float64)

    @property
    def heading_deg(self) -> float:
        """The tractor's heading relative to this row (positive clockwise), degrees."""
        return -math.degrees(math.atan(self.slope))


def offset_from_row_line(row: RowLineTractor, point_xy_tractor_mm: tuple[float, float]) -> float:
    """Lateral offset (mm) of a tractor-frame point from a row line, along ``X`` at the point's ``Y``.

    Positive: the point (implement) is right of the row.
    """
    x_p, y_p = point_xy_tractor_mm
    return float(x_p - row.x_at(y_p))


def row_line_from_field_pose(lateral_mm: float, heading_deg: float) -> RowLineTractor:
    """The centre row (field ``x = 0``) seen in the tractor frame, for a tractor pose in the field.

    A tractor point ``(X, Y)`` lies at ``x_field = lateral_mm + X cos(psi) + Y sin(psi)`` with
    ``psi = heading_deg``; the row ``x_field = 0`` is therefore ``X = -(lateral_mm + Y sin psi) / cos psi``.
    """
    psi = math.radians(heading_deg)
    c = math.cos(psi)
    return RowLineTractor(x0_mm=-lateral_mm / c, slope=-math.tan(psi))


def offset_from_field_pose(lateral_mm: float, heading_deg: float,
                           point_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)) -> float:
    """Ground-truth offset (mm) of a tractor-frame point for a known tractor pose in the field."""
    return offset_from_row_line(row_line_from_field_pose(lateral_mm, heading_deg), point_xy_tractor_mm)


def field_from_tractor_xy(xy_tractor_mm: np.ndarray, lateral_mm: float, forward_mm: float,
                          heading_deg: float) -> np.ndarray:
    """Tractor-frame ground points ``(N, 2)`` → field frame ``(N, 2)``, for a tractor at ``(lateral_mm, forward_mm)``."""
    psi = math.radians(heading_deg)
    c, s = math.cos(psi), math.sin(psi)
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    x_f = lateral_mm + xy[:, 0] * c + xy[:, 1] * s
    y_f = forward_mm - xy[:, 0] * s + xy[:, 1] * c
    return np.column_stack((x_f, y_f))


def tractor_from_field_xy(xy_field_mm: np.ndarray, lateral_mm: float, forward_mm: float,
                          heading_deg: float) -> np.ndarray:
    """Field-frame ground points ``(N, 2)`` → tractor frame ``(N, 2)``; the inverse of :func:`field_from_tractor_xy`."""
    psi = math.radians(heading_deg)
    c, s = math.cos(psi), math.sin(psi)
    xy = np.asarray(xy_field_mm, dtype=np.float64).reshape(-1, 2)
    dx = xy[:, 0] - lateral_mm
    dy = xy[:, 1] - forward_mm
    return np.column_stack((dx * c - dy * s, dx * s + dy * c))
