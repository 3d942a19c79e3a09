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
        confidence: in ``[0, 1]``, from the evidence behind the offset (see :func:`evidence_confidence`).
        n_points: plants on the target row; n_rows: rows fitted.
        rms_mm: residual of the target row's points.
    """

    offset_mm: float
    heading_deg: float
    confidence: float
    n_points: int
    n_rows: int
    rms_mm: float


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


def measure_offset(fit: RowFit, implement_xy_tractor_mm: tuple[float, float], cfg: RowFitConfig) -> OffsetMeasurement | None:
    """The implement's offset from the target row (row 0); ``None`` when the fit has no target row."""
    centre = fit.centre
    if centre is None:
        return None
    return OffsetMeasurement(
        offset_mm=offset_from_row_line(centre.line, implement_xy_tractor_mm),
        heading_deg=centre.line.heading_deg,
        confidence=fit_confidence(fit, cfg, float(implement_xy_tractor_mm[1])),
        n_points=centre.n_points,
        n_rows=fit.n_rows,
        rms_mm=centre.rms_mm,
    )
