"""Tractor trajectories over the field: lateral offset and heading as functions of the distance along the rows.

Why along the rows: plants stand at fixed ``y_field``, so parametrising the path by the tractor origin's
``y_field`` (``distance_mm``) makes the pose at any plant position a direct lookup. The lateral offset is a sum of
components (any subset of :data:`TRAJECTORY_KINDS`; the initial offset always applies)::

    lateral(y) = initial_mm
               + step_mm * S((y - step_at) / step_ramp)                  # "step": a smooth ramp S over step_ramp
               + amplitude_mm * sin(2 pi y / period + phase)             # "sine"
               + W(y)                                                    # "random_walk": Gaussian-smoothed Brownian

Heading, ``heading="follow"`` (default): the tractor points along its path, ``tan(heading) = d lateral / d y``,
which is the same as ``d lateral / d s = sin(heading)`` with ``s`` the arc length travelled; a real tractor
cannot move sideways. ``heading="fixed"``: a constant ``heading_deg`` whatever the lateral motion (a crabbing
tractor or a yawed camera; useful to test heading and offset separately). Positive heading turns to the right of
the row direction, positive lateral is right of the centre row (:mod:`cropline.geometry.frames`).

The random walk is drawn on a fixed grid from ``y = 0`` in blocks with their own seeds, so it is the same function
of ``y`` for a seed whatever range or samples are asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

TRAJECTORY_KINDS = ("constant", "step", "sine", "random_walk")
HEADING_MODES = ("follow", "fixed")
# Random-walk grid step and block length (samples); a cubic spline joins the grid points.
_WALK_STEP_MM = 50.0
_WALK_BLOCK = 1024
_WALK_STREAM = 7


@dataclass(frozen=True)
class TrajectorySpec:
    """A lateral-offset / heading trajectory (mm, m, degrees).

    Attributes:
        kinds: components to add, from :data:`TRAJECTORY_KINDS` (``"constant"`` alone is just ``initial_mm``).
        initial_mm: constant lateral offset of the tractor origin from the centre row.
        step_mm, step_at_m, step_ramp_m: a step of ``step_mm`` starting at ``step_at_m`` along the rows, completed
            over ``step_ramp_m`` with a raised-cosine ramp (0: instantaneous; only with ``heading="fixed"``).
        amplitude_mm, period_m, phase_deg: the sine.
        walk_mm_per_sqrt_m, walk_smooth_m: random-walk strength (standard deviation after 1 m) and the length of the
            Gaussian smoothing that keeps it steerable.
        heading: ``"follow"`` (along the path) or ``"fixed"``.
        heading_deg: the heading for ``"fixed"``.
    """

    kinds: tuple[str, ...] = ("constant",)
    initial_mm: float = 0.0
    step_mm: float = 40.0
    step_at_m: float = 3.0
    step_ramp_m: float = 1.0
    amplitude_mm: float = 80.0
    period_m: float = 8.0
    phase_deg: float = 0.0
    walk_mm_per_sqrt_m: float = 30.0
    walk_smooth_m: float = 1.0
    heading: str = "follow"
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        kinds = tuple(self.kinds)
        bad = [k for k in kinds if k not in TRAJECTORY_KINDS]
        if bad:
            raise ValueError(f"unknown trajectory kind {bad[0]!r}; expected any of {', '.join(TRAJECTORY_KINDS)}")
        object.__setattr__(self, "kinds", kinds)
        if self.heading not in HEADING_MODES:
            raise ValueError(f"heading must be one of {', '.join(HEADING_MODES)}, got {self.heading!r}")
        if "sine" in kinds and self.period_m <= 0:
            raise ValueError(f"period_m must be positive, got {self.period_m}")
        if "step" in kinds and self.step_ramp_m < 0:
            raise ValueError(f"step_ramp_m must be >= 0, got {self.step_ramp_m}")
        if "step" in kinds and self.step_ramp_m == 0 and self.heading == "follow":
            raise ValueError("an instantaneous step (step_ramp_m = 0) has no heading to follow; "
                             "give step_ramp_m > 0 or heading='fixed'")
        if "random_walk" in kinds and (self.walk_smooth_m <= 0 or self.walk_mm_per_sqrt_m < 0):
            raise ValueError("walk_smooth_m must be positive and walk_mm_per_sqrt_m >= 0, got "
                             f"{self.walk_smooth_m}, {self.walk_mm_per_sqrt_m}")
        if abs(self.heading_deg) >= 45.0:
            raise ValueError(f"heading_deg must be within ±45° of the rows, got {self.heading_deg}")


@dataclass(frozen=True)
class PoseTrack:
    """Tractor poses along the rows, all shape ``(n,)`` float64.

    Attributes:
        distance_mm: ``y_field`` of the tractor origin (distance along the rows).
        lateral_mm: ``x_field`` of the tractor origin (positive right of the centre row).
        heading_deg: heading relative to the rows, positive clockwise (to the right).
    """

    distance_mm: np.ndarray
    lateral_mm: np.ndarray
    heading_deg: np.ndarray


def _walk(y_mm: np.ndarray, spec: TrajectorySpec, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random walk and its slope (mm per mm) at ``y_mm``; zero at ``y = 0``, defined for both signs of ``y``."""
    lo, hi = float(np.min(y_mm)), float(np.max(y_mm))
    smooth_px = spec.walk_smooth_m * 1000.0 / _WALK_STEP_MM
    pad = int(math.ceil(4 * smooth_px)) + 2
    sigma_step = spec.walk_mm_per_sqrt_m * math.sqrt(_WALK_STEP_MM / 1000.0)
    out = np.zeros_like(y_mm, dtype=np.float64)
    slope = np.zeros_like(out)
    for sign in (1.0, -1.0):
        extent = hi if sign > 0 else -lo
        if extent <= 0:
            continue
        n = int(math.ceil(extent / _WALK_STEP_MM)) + pad + 1
        blocks = int(math.ceil(n / _WALK_BLOCK))
        steps = np.concatenate([np.random.default_rng([int(seed), _WALK_STREAM, int(sign > 0), b])
                                .standard_normal(_WALK_BLOCK) for b in range(blocks)])[:n]
        raw = np.concatenate(([0.0], np.cumsum(steps * sigma_step)))
        smooth = gaussian_filter1d(raw, smooth_px, mode="nearest")
        smooth -= smooth[0]
        # A cubic spline through the grid: the walk and its slope (the followed heading) stay consistent.
        spline = CubicSpline(np.arange(len(smooth)) * _WALK_STEP_MM, smooth)
        sel = (y_mm >= 0) if sign > 0 else (y_mm < 0)
        yy = np.abs(y_mm[sel])
        out[sel] = spline(yy)
        slope[sel] = sign * spline(yy, 1)
    return out, slope


def trajectory(spec: TrajectorySpec, distance_mm: np.ndarray, *, seed: int = 0) -> PoseTrack:
    """Evaluate the trajectory at distances along the rows (``y_field`` of the tractor origin, mm).

    Deterministic for ``spec`` and ``seed``; the random walk does not depend on which distances are asked for.
    """
    y = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    lateral = np.full_like(y, float(spec.initial_mm))
    slope = np.zeros_like(y)
    if "step" in spec.kinds:
        y0 = spec.step_at_m * 1000.0
        ramp = spec.step_ramp_m * 1000.0
        if ramp > 0:
            t = np.clip((y - y0) / ramp, 0.0, 1.0)
            lateral += spec.step_mm * 0.5 * (1 - np.cos(math.pi * t))
            inside = (y > y0) & (y < y0 + ramp)
            slope += np.where(inside, spec.step_mm * 0.5 * math.pi / ramp * np.sin(math.pi * t), 0.0)
        else:
            lateral += np.where(y >= y0, spec.step_mm, 0.0)
    if "sine" in spec.kinds:
        k = 2 * math.pi / (spec.period_m * 1000.0)
        phase = math.radians(spec.phase_deg)
        lateral += spec.amplitude_mm * np.sin(k * y + phase)
        slope += spec.amplitude_mm * k * np.cos(k * y + phase)
    if "random_walk" in spec.kinds and len(y):
        walk, walk_slope = _walk(y, spec, seed)
        lateral += walk
        slope += walk_slope
    if spec.heading == "follow":
        heading = np.degrees(np.arctan(slope))
    else:
        heading = np.full_like(y, float(spec.heading_deg))
    return PoseTrack(y, lateral, heading)
