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

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from cropline.geometry.frames import RowLineTractor
from cropline.rows.fit import UNASSIGNED, FittedRow, RowCurveTractor, RowFit, RowFitConfig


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
        offset_std_mm, heading_std_deg, offset_heading_corr: the row fit's own error of ``offset_mm`` and
            ``heading_deg`` and their correlation (:func:`offset_covariance`; NaN when the points were not given).
            The offset at an implement behind the view is an extrapolation of the fitted row: a slope error
            ``δ`` moves it by ``L·δ`` (``L`` from the points' centre to the implement, metres), so the two errors
            are strongly anti-correlated (−0.8 … −0.99 on rendered drives) and a filter that treats them as
            independent mistakes the heading's error for the offset's.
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
    offset_std_mm: float = math.nan
    heading_std_deg: float = math.nan
    offset_heading_corr: float = math.nan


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


#: A fit whose rows gather no more of the points than this above chance (:attr:`RowFit.row_contrast`) is a pattern
#: laid over noise: confidence 0. From ``ROWS_CONTRAST`` on the rows are believed in full; linear between.
#: Per frame on rendered drives (docs/rows.md, "Rows that are not there"): 0.43 and more on 32 benchmark drives
#: (straight and curved, flat to 300 mm plants) and 0.42 with 8 weeds/m²; 0.10–0.72 at growth stage V6, whose
#: leaves fill the rows; 0.00–0.29 (median 0.11) at stage V1, seedlings of a few pixels among specks and weeds of
#: their size, whose offsets were off by 300 mm at the median; 0.00–0.2 for 450 mm rows fitted as 600 mm.
NO_ROWS_CONTRAST = 0.10
ROWS_CONTRAST = 0.25


def structure_factor(row_contrast: float) -> float:
    """``0 … 1`` from a fit's :attr:`~cropline.rows.fit.RowFit.row_contrast` (see :data:`NO_ROWS_CONTRAST`);
    1 when it is unknown (NaN)."""
    if not math.isfinite(row_contrast):
        return 1.0
    return float(min(max((row_contrast - NO_ROWS_CONTRAST) / (ROWS_CONTRAST - NO_ROWS_CONTRAST), 0.0), 1.0))


def fit_confidence(fit: RowFit, cfg: RowFitConfig, eval_y_mm: float = 0.0, centre: FittedRow | None = None) -> float:
    """:func:`evidence_confidence` of a ground-plane row fit (0 without a target row), times its
    :func:`structure_factor`.

    ``quality`` is the target row's residual term ``exp(−(rms/(0.15·spacing))²)`` (0 for an unknown residual),
    neighbours are the rows ±1, and their spacing agreement is measured at ``eval_y_mm`` (the implement's forward
    position, where the offset is taken). ``centre``: the target row when it is not among the fit's rows (a gap
    in it, :func:`gap_centre`): its neighbours then stand in for its plants at half weight, and without plants of
    its own it keeps at most half the confidence, as a row without neighbours does.

    The structure factor is why a fit over points without rows gets no confidence. The residual and support
    terms cannot see it: a comb laid over random points keeps a residual of about ``inlier_mm/√3`` (quality 0.86
    at the defaults) and as many plants as there are points. Only the share of the points that gathers on the rows
    tells them apart (:func:`cropline.rows.fit.row_contrast`). Without the factor such fits reported 0.2–0.6, the
    filter acquired them and, fed back its own heading as the fit's slope prior, tracked a drifting phantom.
    """
    centre = fit.centre if centre is None else centre
    if centre is None:
        return 0.0
    s = cfg.row_spacing_mm
    rms = float(centre.rms_mm)
    quality = math.exp(-((rms / (0.15 * s)) ** 2)) if math.isfinite(rms) else 0.0
    neighbours = [r for r in fit.rows if abs(r.index) == 1]
    n_nb = sum(int(r.n_points) for r in neighbours)
    structure = structure_factor(fit.row_contrast)
    if centre.n_points == 0:
        return evidence_confidence(quality, n_nb / 2, 0) * structure
    agreement = 1.0
    if neighbours:
        x0 = float(centre.line.x_at(eval_y_mm))
        terms = [math.exp(-(((float(r.line.x_at(eval_y_mm)) - x0) * r.index - s) / (0.15 * s)) ** 2)
                 for r in neighbours]
        agreement = sum(terms) / len(terms)
    return evidence_confidence(quality, int(centre.n_points), n_nb, agreement) * structure


def gap_centre(fit: RowFit) -> FittedRow | None:
    """Row 0 of a joint fit whose target row shows no plants (an emergence gap, plants the detector missed), placed
    by its neighbours; ``None`` unless fitted rows lie on both sides of it (never outwards, past a field's edge).

    The joint fit's rows share one slope, curvature and spacing (``X_k = x0 + k·s + b·Y + ½κY²``), so the rows'
    ``x0_k`` against ``k`` is a line whose value at ``k = 0`` is the target row's (a weighted least-squares line
    over the rows, by their plants). It has no plants of its own (``n_points`` 0); its residual and extent are its
    nearest neighbours'. Without it a gap stopped the offset ("no target row found") while two rows either side
    were in view; before the fix of ``_reindex_to_reference`` it made the neighbour the target (a jump of a row).
    """
    if fit.method != "joint" or fit.centre is not None:
        return None
    left = [r for r in fit.rows if r.index < 0]
    right = [r for r in fit.rows if r.index > 0]
    if not left or not right:
        return None
    k = np.array([r.index for r in fit.rows], dtype=np.float64)
    x0 = np.array([r.line.x0_mm for r in fit.rows], dtype=np.float64)
    w = np.array([max(int(r.n_points), 1) for r in fit.rows], dtype=np.float64)
    km, xm = float(np.average(k, weights=w)), float(np.average(x0, weights=w))
    spacing = float(np.sum(w * (k - km) * (x0 - xm)) / np.sum(w * (k - km) ** 2))
    near = (max(left, key=lambda r: r.index), min(right, key=lambda r: r.index))
    rms = [float(r.rms_mm) for r in near if math.isfinite(float(r.rms_mm))]
    y_min = [float(r.y_min_mm) for r in near if math.isfinite(float(r.y_min_mm))]
    y_max = [float(r.y_max_mm) for r in near if math.isfinite(float(r.y_max_mm))]
    return FittedRow(0, dataclasses.replace(near[1].line, x0_mm=xm - spacing * km), 0,
                     float(np.mean(rms)) if rms else math.nan, min(y_min, default=math.nan),
                     max(y_max, default=math.nan))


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


def offset_covariance(fit: RowFit, xy_mm: np.ndarray, weight: np.ndarray | None, y_mm: float,
                      cfg: RowFitConfig, centre: FittedRow | None = None) -> tuple[float, float, float] | None:
    """``(offset_std_mm, heading_std_deg, correlation)`` of the target row's offset and heading at forward position
    ``y_mm``, from the weighted least-squares error of the fit over its inlier points (``xy_mm``, ``weight``: the
    points the fit was given); ``None`` when it cannot be computed.

    The joint fit shares one slope (and curvature) over every row: all its inliers count, each against its own
    row; the other methods fit each row alone: the target row's. About the points' weighted centre ``y_c`` the
    lateral position and the slope are independent, with errors ``σ_c`` and ``σ_b``; at ``y`` (``L = y_c − y``)
    the offset's variance is ``σ_c² + L²·σ_b²`` and its covariance with the slope ``−L·σ_b²`` (the offset is
    ``x_imp − X(y)``). A curve adds its curvature's error (``fit.curvature_std_1pm``, which already holds the
    tracker's prior) through ``½·L²`` and ``L``; beyond ``max_extrapolation_mm`` the tangent's derivatives are
    used, as in :func:`row_at`. Residuals along a row are correlated (the same plant's bias, a detector's bias at
    a range), so these are lower bounds; the filter scales them online. ``centre``: the target row when it is not
    among the fit's rows (:func:`gap_centre`; the joint fit's points place it all the same).
    """
    centre = fit.centre if centre is None else centre
    if centre is None or xy_mm is None or len(xy_mm) != len(fit.row_index):
        return None
    xy = np.asarray(xy_mm, dtype=np.float64)
    w = np.ones(len(xy)) if weight is None else np.asarray(weight, dtype=np.float64)
    use = fit.inlier & (fit.row_index != UNASSIGNED) & np.isfinite(xy).all(axis=1) & (w > 0)
    if fit.method != "joint":
        use &= fit.row_index == 0
    # each point's row, as a position in fit.rows (-1: not a fitted row), through a table over the row indices
    ids = np.array([r.index for r in fit.rows], dtype=np.int64)
    if len(ids) == 0:
        return None
    lo = int(ids.min())
    table = np.full(int(ids.max()) - lo + 1, -1, dtype=np.int64)
    table[ids - lo] = np.arange(len(ids))
    rel = fit.row_index - lo
    pos = np.where((rel >= 0) & (rel < len(table)), table[np.clip(rel, 0, len(table) - 1)], -1)
    use &= pos >= 0
    n = int(np.count_nonzero(use))
    if n < 4:
        return None
    x, y, w, pos = xy[use, 0], xy[use, 1], w[use], pos[use]
    # the residual to each point's own row, as its x_at computes it (the same operations, all rows at once)
    lines = [r.line for r in fit.rows]
    x0 = np.array([ln.x0_mm for ln in lines], dtype=np.float64)[pos]
    slope = np.array([ln.slope for ln in lines], dtype=np.float64)[pos]
    row_x = x0 + slope * y
    half_k = 0.5 * np.array([getattr(ln, "curvature_per_mm", 0.0) for ln in lines], dtype=np.float64)
    if half_k.any():  # a line's term is an exact 0: the same values as its own x_at
        row_x += half_k[pos] * y * y
    res = x - row_x
    sw = float(w.sum())
    yc = float((w * y).sum() / sw)
    syy = float((w * (y - yc) ** 2).sum())
    if syy <= 0:
        return None
    sigma2 = float((w * res * res).sum()) / max(n - 2, 1) * n / sw  # per unit weight, as the fit's own
    var_c, var_b = sigma2 / sw, sigma2 / syy  # lateral at y_c (mm²) and slope (per mm², unitless²)
    line = centre.line
    kappa = float(getattr(line, "curvature_per_mm", 0.0))
    slope_e = float(line.slope) + kappa * y_mm if kappa else float(line.slope)
    y_near = centre.y_min_mm
    y_t = y_mm
    if kappa and math.isfinite(y_near) and y_mm < y_near - cfg.max_extrapolation_mm:
        y_t = y_near - cfg.max_extrapolation_mm  # the tangent's point: the curve is not followed beyond it
        slope_e = float(line.slope) + kappa * y_t
    lever = y_mm - yc  # the offset's derivatives: X(y) = X_c + b·(y − y_c) [+ ½κ·((y_t − y_c)² + 2(y_t − y_c)(y − y_t))]
    var_x = var_c + lever * lever * var_b
    cov_xb = lever * var_b
    var_s = var_b
    k_std = float(fit.curvature_std_1pm) / 1000.0 if kappa else math.nan
    if kappa and math.isfinite(k_std):
        jx = 0.5 * (y_t - yc) ** 2 + (y_t - yc) * (y_mm - y_t)
        js = y_t - yc
        var_k = k_std * k_std
        var_x += jx * jx * var_k
        cov_xb += jx * js * var_k
        var_s += js * js * var_k
    # heading = −atan(slope) in degrees; offset = x_imp − X(y)
    dh = math.degrees(1.0) / (1.0 + slope_e * slope_e)
    off_std = math.sqrt(var_x)
    head_std = dh * math.sqrt(var_s)
    if not (math.isfinite(off_std) and math.isfinite(head_std) and off_std > 0 and head_std > 0):
        return None
    corr = float(np.clip(cov_xb / math.sqrt(var_x * var_s), -1.0, 1.0))  # (−X)·(−atan b): same sign as cov(X, b)
    return off_std, head_std, corr


def measure_offset(fit: RowFit, implement_xy_tractor_mm: tuple[float, float], cfg: RowFitConfig,
                   xy_mm: np.ndarray | None = None, weight: np.ndarray | None = None) -> OffsetMeasurement | None:
    """The implement's offset from the target row (row 0), along the row's curve; ``None`` without a target row
    (a joint fit's target row without plants is placed by the rows either side: :func:`gap_centre`, ``n_points``
    0 and at most half the confidence).

    ``xy_mm``/``weight``: the points the fit was given; with them the measurement carries its own error
    (:func:`offset_covariance`)."""
    centre = fit.centre or gap_centre(fit)
    if centre is None:
        return None
    x_imp, y_imp = (float(v) for v in implement_xy_tractor_mm)
    x_row, slope, extra = row_at(centre, y_imp, cfg.max_extrapolation_mm)
    cov = offset_covariance(fit, xy_mm, weight, y_imp, cfg, centre) if xy_mm is not None else None
    off_std, head_std, corr = cov if cov is not None else (math.nan, math.nan, math.nan)
    return OffsetMeasurement(
        offset_mm=x_imp - x_row,
        heading_deg=-math.degrees(math.atan(slope)),
        confidence=fit_confidence(fit, cfg, y_imp, centre),
        n_points=centre.n_points,
        n_rows=fit.n_rows,
        rms_mm=centre.rms_mm,
        curvature_1pm=float(fit.curvature_1pm),
        extrapolation_mm=extra,
        curvature_data_1pm=float(fit.curvature_data_1pm),
        curvature_data_std_1pm=float(fit.curvature_data_std_1pm),
        offset_std_mm=off_std,
        heading_std_deg=head_std,
        offset_heading_corr=corr,
    )
