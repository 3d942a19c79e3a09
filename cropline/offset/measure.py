"""Per-frame offset measurement from a row fit, evaluated at the implement.

The camera looks ahead; the implement may sit metres behind it. Straight rows extend exactly, so the fitted
target row is evaluated at the implement's forward position (``implement_xy_tractor_mm``): that is the offset the
hydraulics must remove *there*. Delay compensation (when the implement reaches the ground the camera saw) is the
hand-off's job (:mod:`cropline.control.delay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cropline.geometry.frames import offset_from_row_line
from cropline.rows.fit import RowFit, RowFitConfig


@dataclass(frozen=True)
class OffsetMeasurement:
    """One frame's raw measurement (before filtering).

    Attributes:
        offset_mm: lateral offset of the implement from the target row (positive: implement right of the row).
        heading_deg: tractor heading relative to the row (positive: pointing right of it).
        confidence: in ``[0, 1]``, from the support and residual of the fit (see :func:`measure_offset`).
        n_points: plants on the target row; n_rows: rows fitted.
        rms_mm: residual of the target row's points.
    """

    offset_mm: float
    heading_deg: float
    confidence: float
    n_points: int
    n_rows: int
    rms_mm: float


def fit_confidence(fit: RowFit, cfg: RowFitConfig) -> float:
    """A [0, 1] score: saturating in the target row's support, falling with its residual, rising with rows seen.

    ``(1 − e^(−n/6)) · exp(−(rms / (0.15·spacing))²) · (0.6 + 0.4·min(rows, 3)/3)``: six well-aligned plants on the
    target row and three rows in view give about 0.63; a residual of 15 % of the spacing halves it. It is a
    ranking, not a probability; the filter uses it to scale its measurement noise.
    """
    centre = fit.centre
    if centre is None:
        return 0.0
    support = 1 - math.exp(-centre.n_points / 6)
    residual = math.exp(-((centre.rms_mm / (0.15 * cfg.row_spacing_mm)) ** 2))
    rows = 0.6 + 0.4 * min(fit.n_rows, 3) / 3
    return float(support * residual * rows)


def measure_offset(fit: RowFit, implement_xy_tractor_mm: tuple[float, float], cfg: RowFitConfig) -> OffsetMeasurement | None:
    """The implement's offset from the target row (row 0); ``None`` when the fit has no target row."""
    centre = fit.centre
    if centre is None:
        return None
    return OffsetMeasurement(
        offset_mm=offset_from_row_line(centre.line, implement_xy_tractor_mm),
        heading_deg=centre.line.heading_deg,
        confidence=fit_confidence(fit, cfg),
        n_points=centre.n_points,
        n_rows=fit.n_rows,
        rms_mm=centre.rms_mm,
    )
