"""Per-frame offset measurement from a row fit, evaluated at the implement.

The camera looks ahead; the implement may sit metres behind it. The fitted target row — a line, or the curve
``X = x0 + slope·Y + ½·κ·Y²`` when the fit chose one (:mod:`cropline.rows.fit`) — is evaluated at the implement's
forward position (``implement_xy_tractor_mm``): that is the offset the hydraulics must remove *there*. Straight
rows extend exactly; a curve is extrapolated backwards from its nearest plant at most ``max_extrapolation_mm``
(the row fit's config) and as its tangent beyond that; the distance extrapolated is reported
(``extrapolation_mm``), and the heading is the tangent's at the same point. Delay compensation (when the implement reaches the ground the camera saw) is the
hand-off's job (:mod:`cropline.control.delay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cropline.geometry.frames import RowLineTractor
from cropline.rows.fit import FittedRow, RowCurveTractor, RowFit, RowFitConfig


@dataclass(frozen=True)
class OffsetMeasurement:
    """One frame's raw measurement (before filtering).

    Attributes:
        offset_mm: lateral offset of the implement from the target row (positive: implement right of the row).
        heading_deg: tractor heading relative to the row (positive: pointing right of it).
        confidence: in ``[0, 1]``, from the evidence behind the offset (see :func:`evidence_confidence`).
        n_points: plants on the target row; n_rows: rows fitted.
        rms_mm: residual of the target row's points.
        curvature_1pm: the rows' curvature ``κ`` (1/m, positive: the row bends to the right ahead; 0 for a line).
        extrapolation_mm: how far behind the target row's nearest plant the offset was taken (0 when inside).
        curvature_data_1pm, curvature_data_std_1pm: this frame's own curvature estimate (whether or not the fit
            chose the curve; NaN when not tried), for the filter's curvature tracker.
    """

    offset_mm: float
    heading_deg: float
    confidence: float
    n_points: int
    n_rows: int
    rms_mm: float
    curvature_1pm: float = 0.0
    extrapolation_mm: float = 0.0
    curvature_data_1pm: float = math.nan
    curvature_data_std_1pm: float = math.nan


#: Plants at which the support terms of :func:`evidence_confidence` reach 1 − 1/e (63 %).
SUPPORT_SCALE = 6.0


def evidence_confidence(quality: float, n_target: int, n_neighbours: int, agreement: float = 1.0) -> float:
    """Confidence in ``[0, 1]`` from the evidence behind one frame's offset (both pipelines use it)::

        confidence = quality · (1 − e^(−n_target/6)) · (0.5 + 0.5 · agreement · (1 − e^(−n_neighbours/6)))

    * ``quality`` in ``[0, 1]``: how well the plants fit the row model — ground plane: ``exp(−(rms/(0.15·s))²)``
      of the target row's residual (``s`` the row spacing; a residual of 15 % of the spacing gives e⁻¹); image
      space: the comb contrast of the rows found (:attr:`cropline.rows.image_rows.ImageRows.confidence`).
    * ``n_target``: plants on the target row; the support term is 0.15 for one plant, 0.39 for three, 0.63 for six.
    * ``n_neighbours``: plants on the rows either side (±1). Without neighbours the frame keeps at most half its
      confidence: a single line of points might be a weed line or a tram line as well as the crop row.
    * ``agreement`` in ``[0, 1]``: do the rows agree with the known spacing — ground plane: the neighbours' distance
      from the target row against the configured spacing (``exp(−((Δ − s)/(0.15·s))²)``, averaged; 1 by
      construction for the joint fit); image space: the fraction of plants that lie on a row of the fitted comb.

    So one plant can never reach 0.2 (the hand-off's ``min_confidence``) and three plants alone on one row give
    0.20 · quality; a normal frame (25 plants on the row, 50 on its neighbours, a clean fit) gives about 0.95 ·
    quality. Any non-finite input gives 0. It is a ranking, not a probability; the filter scales its measurement
    noise with it and the hand-off flags frames below its ``min_confidence`` as ``LOW_CONFIDENCE``.
    """
    try:
        values = [float(v) for v in (quality, n_target, n_neighbours, agreement)]
    except (TypeError, ValueError):
        return 0.0
    if not all(math.isfinite(v) for v in values):
        return 0.0
    quality, n_target, n_neighbours, agreement = values
    quality, agreement = min(max(quality, 0.0), 1.0), min(max(agreement, 0.0), 1.0)
    support = 1.0 - math.exp(-max(n_target, 0) / SUPPORT_SCALE)
    neighbours = 1.0 - math.exp(-max(n_neighbours, 0) / SUPPORT_SCALE)
    return float(quality * support * (0.5 + 0.5 * agreement * neighbours))


def fit_confidence(fit: RowFit, cfg: RowFitConfig, eval_y_mm: float = 0.0) -> float:
    """:func:`evidence_confidence` of a ground-plane row fit (0 without a target row).

    ``quality`` is the target row's residual term ``exp(−(rms/(0.15·spacing))²)`` (0 for an unknown residual),
    neighbours are the rows ±1, and their spacing agreement is measured at ``eval_y_mm`` (the implement's forward
    position, where the offset is taken).
    """
    centre = fit.centre
    if centre is None:
        return 0.0
    s = cfg.row_spacing_mm
    rms = float(centre.rms_mm)
    quality = math.exp(-((rms / (0.15 * s)) ** 2)) if math.isfinite(rms) else 0.0
    neighbours = [r for r in fit.rows if abs(r.index) == 1]
    n_nb = sum(int(r.n_points) for r in neighbours)
    agreement = 1.0
    if neighbours:
        x0 = float(centre.line.x_at(eval_y_mm))
        terms = [math.exp(-(((float(r.line.x_at(eval_y_mm)) - x0) * r.index - s) / (0.15 * s)) ** 2)
                 for r in neighbours]
        agreement = sum(terms) / len(terms)
    return evidence_confidence(quality, int(centre.n_points), n_nb, agreement)


def row_at(row: FittedRow, y_mm: float, max_extrapolation_mm: float) -> tuple[float, float, float]:
    """``(X_mm, slope, extrapolation_mm)`` of a fitted row at forward position ``y_mm``.

    A line is exact everywhere. A curve is followed down to ``max_extrapolation_mm`` before its nearest plant
    (``y_min_mm``), then continued as its tangent there; ``extrapolation_mm`` is how far before the nearest plant
    ``y_mm`` lies (0 inside the plants, or for a row whose extent is unknown).
    """
    line: RowLineTractor = row.line
    y_near = row.y_min_mm
    extra = max(0.0, y_near - y_mm) if math.isfinite(y_near) else 0.0
    if not isinstance(line, RowCurveTractor) or line.curvature_per_mm == 0.0:
        return float(line.x_at(y_mm)), float(line.slope), extra
    y_b = y_near - max_extrapolation_mm if math.isfinite(y_near) else -math.inf
    if y_mm >= y_b:
        return float(line.x_at(y_mm)), line.slope_at(y_mm), extra
    slope_b = line.slope_at(y_b)
    return float(line.x_at(y_b)) + slope_b * (y_mm - y_b), slope_b, extra


def measure_offset(fit: RowFit, implement_xy_tractor_mm: tuple[float, float], cfg: RowFitConfig) -> OffsetMeasurement | None:
    """The implement's offset from the target row (row 0), along the row's curve; ``None`` without a target row."""
    centre = fit.centre
    if centre is None:
        return None
    x_imp, y_imp = (float(v) for v in implement_xy_tractor_mm)
    x_row, slope, extra = row_at(centre, y_imp, cfg.max_extrapolation_mm)
    return OffsetMeasurement(
        offset_mm=x_imp - x_row,
        heading_deg=-math.degrees(math.atan(slope)),
        confidence=fit_confidence(fit, cfg, y_imp),
        n_points=centre.n_points,
        n_rows=fit.n_rows,
        rms_mm=centre.rms_mm,
        curvature_1pm=float(fit.curvature_1pm),
        extrapolation_mm=extra,
        curvature_data_1pm=float(fit.curvature_data_1pm),
        curvature_data_std_1pm=float(fit.curvature_data_std_1pm),
    )
