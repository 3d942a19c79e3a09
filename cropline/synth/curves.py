"""Curved crop rows for the synthetic field: a centre-row curve ``x = c(y)`` and exact poses and truth along it.

The field is drawn in *row coordinates* ``(x_row, y)`` in which every row is straight (:mod:`cropline.synth.field`),
and the world is that field sheared along ``x``: a world point is ``x_world = x_row + c(y)``, ``y_world = y``. So
every row is the centre row's curve moved sideways by a multiple of the spacing: the rows' *lateral* spacing is
exact, their normal spacing is ``s·cos(atan c'(y))`` (0.1 % less at 2.6°, an S-curve's steepest point at
300 mm / 60 m). Plants, their meshes and the ground texture are sheared once when the scene is built; nothing in
the renderer changes.

Shapes (:class:`RowShape`):

* ``"straight"`` — ``c = 0`` (the default; nothing is sheared);
* ``"arc"`` — a circle of signed radius ``R`` tangent to ``+y`` at ``y = arc_start_m`` (the tractor's start):
  ``c(y) = sign(R)·(|R| − √(R² − (y − y0)²))``, curvature ``1/R`` everywhere, positive to the right;
* ``"s_curve"`` — ``c(y) = A·sin(2π·y/λ)``: curvature ``−A·(2π/λ)²·sin(2π·y/λ)``, changing sign every half wave.

A trajectory's ``lateral_mm`` / ``heading_deg`` (:mod:`cropline.synth.trajectory`) are *relative to the rows*
(``x_row``, the angle from the row's tangent); :func:`world_poses` turns them into the world pose the renderer
needs, and :func:`offsets_along_curve` gives the exact ground-truth offset of a tractor point: the distance along
the tractor's ``X`` axis to where that axis crosses the centre row (Newton on the exact curve), the heading relative
to the row's tangent at that crossing, and the curvature there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROW_SHAPES = ("straight", "arc", "s_curve")


@dataclass(frozen=True)
class RowShape:
    """The centre row's curve (field lengths in mm unless named).

    Attributes:
        kind: one of :data:`ROW_SHAPES`.
        radius_m: the arc's signed radius (positive bends to the right, ``+x``); ``|R|`` ≥ 20 m.
        arc_start_m: where the circle is tangent to ``+y`` (``y_field``, m).
        amplitude_mm, wavelength_m: the S-curve's ``A`` and ``λ``.
    """

    kind: str = "straight"
    radius_m: float = 500.0
    arc_start_m: float = 0.0
    amplitude_mm: float = 300.0
    wavelength_m: float = 60.0

    def __post_init__(self) -> None:
        if self.kind not in ROW_SHAPES:
            raise ValueError(f"row shape must be one of {', '.join(ROW_SHAPES)}, got {self.kind!r}")
        if self.kind == "arc" and not (math.isfinite(self.radius_m) and abs(self.radius_m) >= 20.0):
            raise ValueError(f"radius_m must be a finite number with |R| >= 20 m, got {self.radius_m}")
        if self.kind == "s_curve" and not (math.isfinite(self.wavelength_m) and self.wavelength_m >= 5.0
                                           and math.isfinite(self.amplitude_mm)):
            raise ValueError(f"wavelength_m must be >= 5 m and amplitude_mm finite, got {self.wavelength_m}, "
                             f"{self.amplitude_mm}")

    @property
    def is_straight(self) -> bool:
        return self.kind == "straight" or (self.kind == "s_curve" and self.amplitude_mm == 0.0)

    def c(self, y_mm: np.ndarray, derivative: int = 0) -> np.ndarray:
        """The centre row's ``x`` at ``y_mm`` (``derivative`` 0), its slope (1) or second derivative (2)."""
        y = np.asarray(y_mm, dtype=np.float64)
        if self.is_straight:
            return np.zeros_like(y)
        if self.kind == "s_curve":
            k = 2 * math.pi / (self.wavelength_m * 1000.0)
            a = self.amplitude_mm
            return (a * np.sin(k * y), a * k * np.cos(k * y), -a * k * k * np.sin(k * y))[derivative]
        r = self.radius_m * 1000.0
        sgn = math.copysign(1.0, r)
        ra = abs(r)
        d = y - self.arc_start_m * 1000.0
        root = np.sqrt(np.maximum(ra * ra - d * d, 1.0))
        if derivative == 0:
            return sgn * (ra - root)
        if derivative == 1:
            return sgn * d / root
        return sgn * ra * ra / root**3

    def curvature_per_mm(self, y_mm: np.ndarray) -> np.ndarray:
        """Signed curvature of the centre row at ``y_mm`` (1/mm, positive bending to ``+x``)."""
        d1, d2 = self.c(y_mm, 1), self.c(y_mm, 2)
        return d2 / (1.0 + d1 * d1) ** 1.5


def world_poses(shape: RowShape, distance_mm: np.ndarray, lateral_row_mm: np.ndarray,
                heading_row_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lateral_world_mm, heading_world_deg)`` of tractor poses given relative to the rows at ``distance_mm``.

    The tractor origin is ``lateral_row_mm`` right of the centre row (along ``x``) and points ``heading_row_deg``
    right of the row's tangent there.
    """
    y = np.asarray(distance_mm, dtype=np.float64)
    lat = np.asarray(lateral_row_mm, dtype=np.float64) + shape.c(y)
    head = np.asarray(heading_row_deg, dtype=np.float64) + np.degrees(np.arctan(shape.c(y, 1)))
    return lat, head


def offsets_along_curve(shape: RowShape, lateral_world_mm: np.ndarray, distance_mm: np.ndarray,
                        heading_world_deg: np.ndarray, point_xy_tractor_mm: tuple[float, float]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ``(offset_mm, heading_deg, curvature_1pm)`` of a tractor point from the curved centre row.

    For a straight row this is :func:`cropline.geometry.frames.offset_from_field_pose` (the tractor's ``X`` axis
    through the point meets the row ``x = 0``); for a curve the crossing is found by Newton iteration on
    ``x(t) − c(y(t)) = 0`` along that axis, to 1e-9 mm.
    """
    psi = np.radians(np.asarray(heading_world_deg, dtype=np.float64))
    cs, sn = np.cos(psi), np.sin(psi)
    xp, yp = (float(v) for v in point_xy_tractor_mm)
    px = np.asarray(lateral_world_mm, dtype=np.float64) + xp * cs + yp * sn
    py = np.asarray(distance_mm, dtype=np.float64) - xp * sn + yp * cs
    t = -px / cs  # the straight-row answer as the start
    for _ in range(50):
        qx, qy = px + t * cs, py - t * sn
        g = qx - shape.c(qy)
        dg = cs + shape.c(qy, 1) * sn
        step = g / dg
        t = t - step
        if np.all(np.abs(step) < 1e-9):
            break
    qy = py - t * sn
    heading = np.degrees(psi - np.arctan(shape.c(qy, 1)))
    return -t, heading, 1000.0 * shape.curvature_per_mm(qy)
