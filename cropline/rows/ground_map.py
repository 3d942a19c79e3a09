"""A short map of the ground the camera has already passed: plant points carried along by odometry and a gyro.

A forward camera sees the rows only from some way ahead of it (the bottom image row) to a few metres beyond, while
the implement works behind or below it. Fitted on one frame, the rows are extrapolated back over that gap, and
the slope error at the plants times the lever arm is most of the offset error at the implement. A curve cannot
be told from a line over a short view either: a 45°-pitched camera at 1.2 m sees 0.4–3.4 m ahead, where a
200 m radius bends a row by 6 mm, within the plant points' scatter (its per-frame curvature error measured
0.013–0.022 /m against 0.005 /m of curvature).

The tractor's own motion fills the gap. Once a plant has left the view it can still be placed in the current
tractor frame if the motion since then is known. The forward distance comes from the wheel speed or GNSS, and the
turn from a yaw gyro. The vision cannot supply the turn: a tractor steering along a curved row and a straight
tractor on a straight row give the same sequence of relative headings. So the map needs a yaw rate, like the
``world`` mode of the simulated hand-off (:mod:`cropline.sim.sim`).

**No plant is counted twice.** Each frame adds to the map only the points in the strip that leaves the view
before the next frame, ``Y ∈ [near, near + ds)``, where ``near`` is the view's near edge on the points' plane and
``ds`` the distance travelled per frame. After the next move those points lie behind ``near`` and out of the
current view. The strips of successive frames tile the ground, and each plant is taken from the last frame that
saw it, at its closest (best resolved) range. Points more than ``length_mm`` behind the near edge are dropped.

**Motion between frames.** Frames: :mod:`cropline.geometry.frames`; the heading is positive clockwise, so a yaw
rate is positive turning right. Over ``ds`` along the mean heading and a turn ``dθ``, a point ``(X, Y)`` of the
previous frame moves to

    X' = Dx·cos dθ − Dy·sin dθ,   Y' = Dx·sin dθ + Dy·cos dθ,   (Dx, Dy) = (X − ds·sin(dθ/2), Y − ds·cos(dθ/2)).

**Point height.** Plant points are projected onto the plane of the current point height (the row-based estimate
moves over frames). Each map point keeps the height it was projected at and the camera centre it was seen from,
moved along with it, so :meth:`GroundMap.behind` can slide it along its own ray to the current height
(:func:`cropline.rows.height.shift_points_to_height`, with the camera where it was).

Errors: a speed error ``ε`` shifts a map point ``ε·s`` along the tractor, which moves it sideways by
``ε·s·sin ψ`` at a relative heading ``ψ``. At 5 % over 3 m and 3° that is 8 mm. A gyro bias ``b`` turns the map
by ``b·t``: 0.002 °/s (7 °/h) over 10 s is 0.02°, or 1 mm at 3 m.
"""

from __future__ import annotations

import math

import numpy as np

#: The map's length that ``cropline offset`` keeps by default (mm behind the view's near edge). Measured on the
#: 8-s rendered drives (4 cameras × 4 row shapes × 5 and 15 km/h, plants turning the map): 3 m gave 5.44 / 6.03 mm
#: mean filtered RMSE (tuning / untuned cameras; second half 4.35 / 4.60), 6 m 4.60 / 5.40 (2.80 / 3.02), 10 m
#: 4.50 / 5.24 (2.73 / 2.83), at the same per-frame cost (1.17–1.19× the map-less pipeline at each length). With
#: the speed 10 % high, 3 / 6 / 10 m gave 5.72 / 5.29 / 5.30 mm in the second half on the tuning cameras. 6 m takes
#: most of the gain while its oldest points have seen half the odometry of 10 m's (docs/rows.md).
DEFAULT_LENGTH_MM = 6000.0


def move_points(xy_tractor_mm: np.ndarray, ds_mm: float, dtheta_rad: float) -> np.ndarray:
    """Points ``(N, 2)`` of the previous tractor frame in the current one, after driving ``ds_mm`` forward while
    turning ``dtheta_rad`` (positive: clockwise, to the right); see the module docstring."""
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    half = 0.5 * dtheta_rad
    dx = xy[:, 0] - ds_mm * math.sin(half)
    dy = xy[:, 1] - ds_mm * math.cos(half)
    c, s = math.cos(dtheta_rad), math.sin(dtheta_rad)
    return np.column_stack((dx * c - dy * s, dx * s + dy * c))


class GroundMap:
    """Plant points that have left the view, kept in the current tractor frame (see the module docstring).

    Args:
        length_mm: how far behind the view's near edge points are kept.
        max_gap_s: a pause between frames longer than this (or a frame without speed or yaw rate) clears the map:
            the motion over it is not known well enough.
    """

    def __init__(self, length_mm: float, *, max_gap_s: float = 0.5, strip_margin_mm: float = 0.0) -> None:
        if not (math.isfinite(length_mm) and length_mm > 0):
            raise ValueError(f"length_mm must be positive and finite, got {length_mm}")
        self.length_mm = float(length_mm)
        self.max_gap_s = float(max_gap_s)
        self.strip_margin_mm = float(strip_margin_mm)
        self.xy_mm = np.zeros((0, 2))
        self.weight = np.zeros(0)
        self.z_mm = np.zeros(0)  # the plane each point was projected onto
        self.camera_xy_mm = np.zeros((0, 2))  # the camera's ground point when it was seen, moved along
        self.camera_z_mm = math.nan
        self._time_s: float | None = None
        self._ds_per_frame_mm = 0.0

    def __len__(self) -> int:
        return len(self.weight)

    def clear(self) -> None:
        self.xy_mm, self.weight, self.z_mm, self.camera_xy_mm = np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 2))
        self._time_s = None

    def advance(self, time_s: float, speed_mps: float | None, yaw_rate_dps: float | None) -> bool:
        """Move the map to the tractor frame at ``time_s``; ``False`` (and the map cleared) when the motion since
        the last frame is unknown: no speed or yaw rate, a non-finite one, time not increasing, or a long gap."""
        ok = (speed_mps is not None and yaw_rate_dps is not None and math.isfinite(speed_mps)
              and math.isfinite(yaw_rate_dps) and speed_mps >= 0)
        last, self._time_s = self._time_s, time_s
        if not ok:
            self.clear()
            return False
        if last is None:
            return True
        dt = time_s - last
        if not (0 < dt <= self.max_gap_s):
            self.clear()
            self._time_s = time_s
            return False
        ds = speed_mps * 1000.0 * dt
        self._ds_per_frame_mm = ds
        if len(self.weight):
            turn = math.radians(yaw_rate_dps * dt)
            self.xy_mm = move_points(self.xy_mm, ds, turn)
            self.camera_xy_mm = move_points(self.camera_xy_mm, ds, turn)
        return True

    def add(self, xy_tractor_mm: np.ndarray, weight: np.ndarray, near_mm: float, z_mm: float,
            camera_xyz_mm: np.ndarray) -> None:
        """Keep the points of this frame (projected onto ``Z = z_mm`` from the camera at ``camera_xyz_mm``, tractor
        frame) in the strip ``[near_mm + strip_margin_mm, … + ds)`` that leaves the view before the next frame
        (``ds``: the last frame's travel), and drop map points over ``length_mm`` behind ``near_mm``."""
        if self._time_s is None:
            return
        xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
        w = np.asarray(weight, dtype=np.float64).reshape(-1)
        lo = near_mm + self.strip_margin_mm
        strip = (xy[:, 1] >= lo) & (xy[:, 1] < lo + self._ds_per_frame_mm) & np.isfinite(xy).all(axis=1)
        keep = self.xy_mm[:, 1] >= near_mm - self.length_mm
        cam = np.asarray(camera_xyz_mm, dtype=np.float64).reshape(3)
        n = int(np.count_nonzero(strip))
        self.camera_z_mm = float(cam[2])
        self.xy_mm = np.concatenate((self.xy_mm[keep], xy[strip]))
        self.weight = np.concatenate((self.weight[keep], w[strip]))
        self.z_mm = np.concatenate((self.z_mm[keep], np.full(n, float(z_mm))))
        self.camera_xy_mm = np.concatenate((self.camera_xy_mm[keep], np.repeat(cam[None, :2], n, axis=0)))

    def behind(self, near_mm: float, z_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(xy_mm, weight)`` of the map points behind ``near_mm`` (out of the current view), each moved along its
        ray onto ``Z = z_mm`` when given (see the module docstring)."""
        use = self.xy_mm[:, 1] < near_mm
        xy = self.xy_mm[use]
        if z_mm is not None and len(xy) and math.isfinite(self.camera_z_mm):
            z = self.z_mm[use]
            f = (float(z_mm) - z) / (self.camera_z_mm - z)  # the fraction of the way to the camera
            xy = xy + f[:, None] * (self.camera_xy_mm[use] - xy)
        return xy, self.weight[use]
