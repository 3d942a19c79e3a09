"""Crop rows on the ground plane: assign plant points to rows of known spacing and fit lines.

All fits work in the tractor frame and write a row as ``X = x0_mm + slope·Y`` (see
:mod:`cropline.geometry.frames`): crop rows run roughly along ``Y``, so ``X(Y)`` stays well conditioned where the
paper's ``y = m·x + c`` (its Eq. 7) blows up for near-vertical rows.

Methods (``fit_rows(..., method=...)``):

* ``"lstsq"`` — each row on its own, ordinary least squares of ``X`` on ``Y`` (the paper's Eq. 7, well posed);
* ``"ransac"`` — each row on its own, RANSAC over point pairs then least squares on the inliers: rejects weeds
  and stray detections between rows;
* ``"hough"`` — OpenCV's point-set Hough transform (``cv2.HoughLinesPointSet``) over all points, strongest lines
  near the row direction, one per row slot;
* ``"joint"`` (default) — all rows at once with one heading and the known spacing,
  ``X_i = x0 + k_i·s + slope·Y_i``, iteratively re-weighted (Tukey) so weeds get zero weight.

Every method starts from the same row assignment: a search over headings for the phase of the points modulo the
row spacing (a weighted circular mean; the heading whose phases concentrate best wins). Row ``k = 0`` — the target
— is the row nearest to ``reference_x_mm`` at ``reference_y_mm`` (the implement, or where the tracker expects
the row), so a neighbouring row never silently becomes the target.

**Curved rows** (``joint`` only): after the line, the same rows are fitted as one low-order curve,
``X_i = x0 + k_i·s + slope·Y_i + ½·κ·Y_i²`` — one curvature ``κ`` for the whole set, spacing kept. Parallel rows of a
curved field are *offset* curves (a circle of radius ``R`` and its neighbour at ``R − s``), whose curvatures differ
by ``κ²·s`` and whose lateral positions differ from a common quadratic by ``O(κ²·s·Y²)``: for ``κ·Y`` small (R 200 m,
Y 12 m: ``κ·Y`` = 0.06, ``κ·s`` = 0.003) one shared ``κ`` is exact to first order, well under a millimetre at the
target row. The curve starts from a grid search over ``κ`` (a tight curve leaves the line's band far ahead, so it
cannot be grown from the line's inliers), is refined by the same IRLS, and is **chosen over the line only when the data support it**: the AIC test of one
extra parameter in its Wald form, ``(κ/σ_κ)² > 2 + curve_margin`` (AIC, ``curve_criterion="aic"``; ``"bic"``:
``ln n`` for the 2) with ``σ_κ`` from the robust fit, ``curve_margin`` 4 (measured on the rendered drives: 0
chose noise curves on straight and flat-plant drives, up to +24 mm; 4 kept them out and halved the error of a
500 m bend seen by the untuned 1280×720 camera), and
``|κ| < max_curvature_1pm``; otherwise the line is kept (``κ = 0``). One frame rarely sees a gentle curve (the
plants a forward camera resolves span a few metres: R 200 m bends them by ~4 mm about their best line), so a
``curvature_prior`` — a tracker's prediction from earlier frames — is combined with the frame's own estimate
(inverse variances) before the test; the frame's own estimate is reported separately for the tracker.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from cropline.geometry.frames import RowLineTractor

FitMethod = Literal["lstsq", "ransac", "hough", "joint"]
FIT_METHODS: tuple[str, ...] = ("joint", "lstsq", "ransac", "hough")
UNASSIGNED = -9999


@dataclass(frozen=True)
class RowFitConfig:
    """Parameters of the row fit.

    Attributes:
        row_spacing_mm: distance between adjacent crop rows (paper: 600 mm).
        max_heading_deg: largest heading searched for (rows vs. tractor).
        heading_step_deg: grid step of the heading search before refinement.
        band_fraction: a point belongs to a row when within ``band_fraction · spacing`` of it (assignment).
        inlier_mm: residual beyond which a point is an outlier (RANSAC threshold; Tukey scale ≈ 1.5× this).
        min_points_per_row: fewer points than this → the row is not reported.
        ransac_iterations: RANSAC samples per row.
        max_rows: how many rows either side of the centre row to fit at most.
        tracking_window_deg: with a slope prior (a tracker's prediction), search only this far either side of it.
        fit_curvature: let the joint fit try the curved model (it is still *chosen* only by the data, see the
            module docstring); ``False`` keeps straight lines.
        max_curvature_1pm: a curvature beyond this (1/m; 0.02 is a 50 m radius) is not believed; the line is kept.
        curve_criterion: ``"aic"`` (default: penalty 2, the criterion of prediction error — what matters at the
            implement, where a curvature left out costs its whole bias) or ``"bic"`` (penalty ``ln n``, the
            criterion of the true model: keeps a real but gentle curve out for longer).
        curve_margin: extra evidence (in units of ``Δχ²``) the curve needs beyond the criterion's penalty.
        min_curve_span_mm: the target row's points must span at least this much forward distance for a curve.
        curvature_error_factor: the curvature's least-squares standard error times this is the one reported (and
            tested): residuals along a row are correlated (a detector's bias at a range, a run of missing plants),
            and the least-squares error understated the frame-to-frame scatter of ``κ`` by 2–3× on rendered
            straight drives (5–10 km/h).
        max_extrapolation_mm: a curve is followed at most this far beyond (behind) its nearest plant; past that
            it continues as its tangent there (:func:`cropline.offset.measure.measure_offset`): a quadratic's error
            grows with the square of the distance, a tangent's only linearly.
    """

    row_spacing_mm: float = 600.0
    max_heading_deg: float = 20.0
    heading_step_deg: float = 0.5
    band_fraction: float = 0.35
    inlier_mm: float = 60.0
    min_points_per_row: int = 3
    ransac_iterations: int = 200
    max_rows: int = 3
    tracking_window_deg: float = 4.0
    fit_curvature: bool = True
    max_curvature_1pm: float = 0.02
    curve_criterion: str = "aic"
    curve_margin: float = 4.0
    min_curve_span_mm: float = 2500.0
    curvature_error_factor: float = 2.5
    max_extrapolation_mm: float = 4000.0

    def __post_init__(self) -> None:
        if self.row_spacing_mm <= 0:
            raise ValueError(f"row_spacing_mm must be positive, got {self.row_spacing_mm}")
        if self.curve_criterion not in ("aic", "bic"):
            raise ValueError(f"curve_criterion must be 'aic' or 'bic', got {self.curve_criterion!r}")
        if not 0 < self.band_fraction <= 0.5:
            raise ValueError(f"band_fraction must be in (0, 0.5], got {self.band_fraction}")


@dataclass(frozen=True)
class RowCurveTractor(RowLineTractor):
    """A row on the ground, tractor frame: ``X = x0_mm + slope·Y + ½·curvature_per_mm·Y²`` (mm).

    A :class:`~cropline.geometry.frames.RowLineTractor` whose ``x_at`` follows the curve; ``slope`` and
    ``heading_deg`` are the tangent's at ``Y = 0`` (the tractor origin), :meth:`slope_at` / :meth:`heading_deg_at`
    anywhere else. ``curvature_per_mm`` is ``d²X/dY²``: positive bends the row to the right (``+X``) ahead.
    """

    curvature_per_mm: float = 0.0

    def x_at(self, y_mm: float | np.ndarray) -> float | np.ndarray:
        y = np.asarray(y_mm, dtype=np.float64)
        return self.x0_mm + self.slope * y + 0.5 * self.curvature_per_mm * y * y

    def slope_at(self, y_mm: float) -> float:
        return float(self.slope + self.curvature_per_mm * y_mm)

    def heading_deg_at(self, y_mm: float) -> float:
        """The tractor's heading relative to the row's tangent at forward position ``y_mm`` (positive clockwise)."""
        return -math.degrees(math.atan(self.slope_at(y_mm)))

    @property
    def curvature_1pm(self) -> float:
        return 1000.0 * self.curvature_per_mm


@dataclass(frozen=True)
class FittedRow:
    """One fitted row: its index ``k`` (0 = target, negative = left), line (or curve), support and residual.

    ``y_min_mm``/``y_max_mm``: the forward extent of the row's points (the curve is data-backed only there).
    """

    index: int
    line: RowLineTractor
    n_points: int
    rms_mm: float
    y_min_mm: float = math.nan
    y_max_mm: float = math.nan


@dataclass(frozen=True)
class RowFit:
    """Result of a row fit.

    Attributes:
        method: the fit method.
        rows: fitted rows, sorted by index.
        row_index: shape ``(N,)`` int, each point's row (``UNASSIGNED`` for outliers).
        inlier: shape ``(N,)`` bool.
        curvature_1pm: the rows' shared curvature ``κ`` (1/m; 0 when the line was chosen), this frame's estimate
            combined with the ``curvature_prior`` when one was given.
        curvature_std_1pm: its standard error (NaN when no curve was chosen).
        curve_evidence: ``z² − penalty`` of the combined curvature (``z = κ/σ``, the Wald form of the AIC/BIC
            test of the curve against the line; NaN when not tried); the curve is chosen when this exceeds
            ``curve_margin``.
        curvature_data_1pm, curvature_data_std_1pm: this frame's own curvature estimate and its standard error,
            whether or not the curve was chosen (NaN when not tried): what a tracker over frames should fold in.
        row_contrast: in ``[0, 1]``, how much more the points gather on the fitted rows than points scattered at
            random would (:func:`row_contrast`; NaN without rows): about 0 when the "rows" are a pattern laid over
            noise, which a fit always finds.
    """

    method: str
    rows: tuple[FittedRow, ...]
    row_index: np.ndarray
    inlier: np.ndarray
    curvature_1pm: float = 0.0
    curvature_std_1pm: float = math.nan
    curve_evidence: float = math.nan
    curvature_data_1pm: float = math.nan
    curvature_data_std_1pm: float = math.nan
    row_contrast: float = math.nan

    @property
    def curved(self) -> bool:
        return self.curvature_1pm != 0.0

    @property
    def centre(self) -> FittedRow | None:
        for row in self.rows:
            if row.index == 0:
                return row
        return None

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def ok(self) -> bool:
        return self.centre is not None


def _empty(method: str, n: int) -> RowFit:
    return RowFit(method, (), np.full(n, UNASSIGNED, dtype=np.int64), np.zeros(n, dtype=bool))


def estimate_row_pattern(xy_mm: np.ndarray, weight: np.ndarray, cfg: RowFitConfig,
                         slope_prior: float | None = None) -> tuple[float, float, float]:
    """Coarse ``(phase_x0_mm, slope, concentration)`` of a set of parallel rows of known spacing.

    For each candidate slope the points' lateral positions ``X − slope·Y`` are wrapped by the spacing; the slope
    whose wrapped positions concentrate best (largest weighted resultant length, in [0, 1]) wins.
    """
    s = cfg.row_spacing_mm
    x, y = xy_mm[:, 0], xy_mm[:, 1]
    w = weight / max(weight.sum(), 1e-12)
    lim = math.tan(math.radians(cfg.max_heading_deg))
    # candidate slopes in equal steps (tan of the heading step), so that their phasors are powers of one step's
    step = math.tan(math.radians(cfg.heading_step_deg))
    if slope_prior is None:
        centre, lo, hi = 0.0, -lim, lim
    else:
        # while tracking, the heading moves little between frames: search a window around the prediction
        centre = float(np.clip(slope_prior, -lim, lim))
        c_deg = math.degrees(math.atan(centre))
        lo = math.tan(math.radians(max(c_deg - cfg.tracking_window_deg, -cfg.max_heading_deg)))
        hi = math.tan(math.radians(min(c_deg + cfg.tracking_window_deg, cfg.max_heading_deg)))
    below, above = math.floor((centre - lo) / step + 1e-9), math.floor((hi - centre) / step + 1e-9)
    first = centre - below * step
    # the phasor of X − b·Y is that of X times that of −b·Y: the X part (with the weights) once for every slope
    wx = w * np.exp((2j * np.pi / s) * x)
    ky = (-2j * np.pi / s) * y
    resultant = _phasor_powers(first * ky, step * ky, below + above + 1) @ wx
    conc = np.abs(resultant)
    best = int(np.argmax(conc))
    # the peak between grid slopes: the vertex of the parabola through the best and its neighbours (the
    # concentration is smooth over a grid step; the joint fit refines the slope from here on). A golden-section
    # search to 1e-7 of a step cost 32 more resultants, 0.16 ms a frame, for the same fit to its stop tolerance.
    slope = first + best * step
    if 0 < best < len(conc) - 1:
        y0, y1, y2 = conc[best - 1], conc[best], conc[best + 1]
        curv = y0 - 2 * y1 + y2
        if curv < 0:
            slope += step * float(np.clip(0.5 * (y0 - y2) / curv, -1.0, 1.0))
    r = np.exp(slope * ky) @ wx
    phase_x0 = float(np.angle(r) / (2 * np.pi) * s)
    return phase_x0, float(slope), float(abs(r))


def _assign(xy: np.ndarray, x0: float, slope: float, cfg: RowFitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Row index of each point relative to the row ``X = x0 + slope·Y`` and whether it falls inside its band."""
    s = cfg.row_spacing_mm
    rel = (xy[:, 0] - slope * xy[:, 1] - x0) / s
    k = np.rint(rel).astype(np.int64)
    inside = (np.abs(rel - k) <= cfg.band_fraction) & (np.abs(k) <= cfg.max_rows)
    return k, inside


def _centre_x0(phase_x0: float, slope: float, cfg: RowFitConfig, ref_x: float, ref_y: float) -> float:
    """Shift the pattern's phase by whole spacings so the row through ``x0`` is the one nearest the reference."""
    s = cfg.row_spacing_mm
    x_at_ref = phase_x0 + slope * ref_y
    n = round((ref_x - x_at_ref) / s)
    return phase_x0 + n * s


def _lstsq_line(xy: np.ndarray, w: np.ndarray) -> tuple[float, float] | None:
    """Weighted least squares ``X = a + b·Y``; ``None`` when the points span too little ``Y``."""
    if len(xy) < 2:
        return None
    y, x = xy[:, 1], xy[:, 0]
    sw = w.sum()
    ym, xm = (w * y).sum() / sw, (w * x).sum() / sw
    syy = (w * (y - ym) ** 2).sum()
    if syy < 1e-6 * max(sw, 1e-12) or syy / sw < 50.0**2:  # rows need at least ~decimetres of extent
        return None
    b = (w * (y - ym) * (x - xm)).sum() / syy
    return float(xm - b * ym), float(b)


def _row_result(method: str, xy: np.ndarray, lines: dict[int, tuple[float, ...]], members: dict[int, np.ndarray],
                n: int, cfg: RowFitConfig, **curve) -> RowFit:
    """Rows from ``{k: (x0, slope)}`` or ``{k: (x0, slope, curvature_per_mm)}`` and their member points."""
    rows = []
    row_index = np.full(n, UNASSIGNED, dtype=np.int64)
    inlier = np.zeros(n, dtype=bool)
    for k in sorted(lines):
        params = lines[k]
        idx = members[k]
        if len(idx) < cfg.min_points_per_row:
            continue
        line = RowLineTractor(*params) if len(params) == 2 else RowCurveTractor(*params)
        res = xy[idx, 0] - line.x_at(xy[idx, 1])
        rows.append(FittedRow(k, line, len(idx), float(np.sqrt(np.mean(res**2))),
                              float(xy[idx, 1].min()), float(xy[idx, 1].max())))
        row_index[idx] = k
        inlier[idx] = True
    return RowFit(method, tuple(rows), row_index, inlier, **curve)


def _fit_independent(method: str, xy: np.ndarray, w: np.ndarray, k: np.ndarray, inside: np.ndarray,
                     cfg: RowFitConfig, rng: np.random.Generator) -> RowFit:
    lines, members = {}, {}
    for row in np.unique(k[inside]):
        idx = np.flatnonzero(inside & (k == row))
        if len(idx) < cfg.min_points_per_row:
            continue
        if method == "ransac":
            idx = _ransac_inliers(xy, idx, cfg, rng)
            if idx is None:
                continue
        line = _lstsq_line(xy[idx], w[idx])
        if line is not None:
            lines[int(row)], members[int(row)] = line, idx
    return _row_result(method, xy, lines, members, len(xy), cfg)


def _ransac_inliers(xy: np.ndarray, idx: np.ndarray, cfg: RowFitConfig, rng: np.random.Generator) -> np.ndarray | None:
    """MSAC (truncated-quadratic cost) over point pairs, then two least-squares re-fits on the inliers."""
    pts = xy[idx]
    t2 = cfg.inlier_mm**2
    best_line, best_cost = None, np.inf
    lim = math.tan(math.radians(cfg.max_heading_deg))
    for _ in range(cfg.ransac_iterations):
        i, j = rng.choice(len(pts), 2, replace=False)
        dy = pts[j, 1] - pts[i, 1]
        if abs(dy) < 100.0:
            continue
        b = (pts[j, 0] - pts[i, 0]) / dy
        if abs(b) > lim:
            continue
        a = pts[i, 0] - b * pts[i, 1]
        cost = float(np.minimum((pts[:, 0] - (a + b * pts[:, 1])) ** 2, t2).sum())
        if cost < best_cost:
            best_line, best_cost = (a, b), cost
    if best_line is None:
        return None
    a, b = best_line
    ok = np.abs(pts[:, 0] - (a + b * pts[:, 1])) < cfg.inlier_mm
    for _ in range(2):
        if ok.sum() < cfg.min_points_per_row:
            return None
        line = _lstsq_line(pts[ok], np.ones(int(ok.sum())))
        if line is None:
            return None
        a, b = line
        ok = np.abs(pts[:, 0] - (a + b * pts[:, 1])) < cfg.inlier_mm
    return idx[ok] if ok.sum() >= cfg.min_points_per_row else None


def _poly_x(p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``x0 + slope·Y + ½·κ·Y²`` for coefficients ``p = (x0, slope[, κ])`` (mm, per-mm units)."""
    out = p[0] + p[1] * y
    return out + 0.5 * p[2] * y * y if len(p) > 2 else out


def _assign_poly(xy: np.ndarray, p: np.ndarray, cfg: RowFitConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row index, inside-band flag and residual to the assigned row, for the row set ``p`` (line or curve)."""
    s = cfg.row_spacing_mm
    rel = (xy[:, 0] - _poly_x(p, xy[:, 1])) / s
    k = np.rint(rel).astype(np.int64)
    inside = (np.abs(rel - k) <= cfg.band_fraction) & (np.abs(k) <= cfg.max_rows)
    return k, inside, (rel - k) * s


@dataclass(frozen=True)
class _JointSolution:
    p: np.ndarray  # (x0, slope) or (x0, slope, κ per mm)
    cov: np.ndarray  # covariance of p (robust scale), same units
    k: np.ndarray
    inside: np.ndarray
    tukey_weight: np.ndarray


def _joint_irls(xy: np.ndarray, w: np.ndarray, p0: np.ndarray, cfg: RowFitConfig, degree: int,
                y_limit_mm: float = math.inf, iterations: int = 10) -> _JointSolution | None:
    """Parallel rows of known spacing sharing ``p`` (a line, or a curve with one ``κ``); Tukey-biweight IRLS with
    re-assignment each iteration. Only points with ``Y ≤ y_limit_mm`` are used.

    Each iteration solves for ``q``, the rows about the points' mean ``Y₀`` in metres (``X = q₀ + q₁·t + ½q₂·t²``,
    ``t = (Y − Y₀)/1000``: a well-conditioned basis), from weighted power sums ``Σw·tᵐ`` and ``Σw·x·tᵐ`` — two
    matrix products over a table of powers made once per call. An iteration is ~20 array operations on a few
    hundred points, where their per-call overhead, not the arithmetic, is the cost."""
    s = cfg.row_spacing_mm
    c = 1.5 * cfg.inlier_mm  # Tukey scale
    n_q = degree + 1
    p = np.array(p0[:n_q], dtype=np.float64)
    if len(p) < n_q:
        p = np.concatenate((p, np.zeros(n_q - len(p))))
    x, y = xy[:, 0], xy[:, 1]
    near = None if y_limit_mm == math.inf else y <= y_limit_mm
    # a residual under the Tukey scale is inside its row's band already when the scale is below the band
    band_implied = near is None and c < cfg.band_fraction * s * (1 - 1e-9) and cfg.max_rows >= 0
    cov = np.full((n_q, n_q), np.nan)
    if len(xy) == 0:
        return None
    y0 = float(y.mean())
    powers = np.empty((len(xy), 2 * degree + 1))  # 1, t, t², (t³, t⁴)
    powers[:, 0] = 1.0
    np.multiply(y - y0, 1e-3, out=powers[:, 1])
    for m in range(2, 2 * degree + 1):
        np.multiply(powers[:, m - 1], powers[:, 1], out=powers[:, m])
    basis = powers[:, :n_q]
    x_s = x / s
    tukey_k = s / c
    # the start, in q
    q = [float(p[0] + p[1] * y0 + (0.5 * p[2] * y0 * y0 if degree > 1 else 0.0)),
         float(p[1] + (p[2] * y0 if degree > 1 else 0.0)) * 1000.0] + ([float(p[2]) * 1e6] if degree > 1 else [])
    def coef(q: list[float]) -> np.ndarray:  # the row through q as coefficients of the basis (1, t, t²)
        return np.array(q[:2] + ([0.5 * q[2]] if degree > 1 else []))

    last = None  # what the covariance of the last iteration's solution needs (computed once, after the loop)
    tw = np.zeros(len(xy))
    for _ in range(iterations):
        # row k, residual r to it (in spacings), inside the band, Tukey weight (1 − (r·s/c)²)² under the scale
        rel = x_s - basis @ (coef(q) / s)
        k = np.rint(rel)
        r = rel - k
        u = r * tukey_k
        u *= u
        np.subtract(1.0, u, out=u)
        np.maximum(u, 0.0, out=u)
        u *= u
        bound = np.abs(k) <= cfg.max_rows
        if not band_implied:
            bound &= np.abs(r) <= cfg.band_fraction
            if near is not None:
                bound &= near
        u *= bound
        np.multiply(u, w, out=u)
        tw = u
        nnz = int(np.count_nonzero(tw))
        sums = (tw @ powers).tolist()  # Σw·tᵐ
        sw = sums[0]
        if sw <= 0 or nnz < degree + 2:
            return None
        mean_t = sums[1] / sw
        if sums[2] / sw - mean_t * mean_t < 0.05**2:  # rows need at least ~decimetres of extent
            return None
        target = x - k * s
        rhs = ((tw * target) @ basis).tolist()
        if degree > 1:
            m0, m1, m2, m3, m4 = sums
            ata = [[m0, m1, 0.5 * m2], [m1, m2, 0.5 * m3], [0.5 * m2, 0.5 * m3, 0.25 * m4]]
            rhs[2] *= 0.5
        else:
            m0, m1, m2 = sums
            ata = [[m0, m1], [m1, m2]]
        sol = _solve_small(ata, rhs)
        if sol is None:
            return None
        q = sol
        # back to X = x0 + slope·Y + ½κY² (Y in mm)
        b_m = q[1] / 1000.0
        kap = q[2] / 1e6 if degree > 1 else 0.0
        new = np.array([q[0] - b_m * y0 + 0.5 * kap * y0 * y0, b_m - kap * y0] + ([kap] if degree > 1 else []))
        last = (ata, target, tw, sw, nnz)
        # converged when a step moves the offset at the implement by well under 0.1 mm: 0.01 mm at the points,
        # a slope of 1e-6 (0.007 mm at a 7 m lever), a curvature of 1e-9 /mm (0.025 mm there); tighter bounds
        # cost ~2 more iterations per call (the re-assigned IRLS converges linearly) for a thousandth of that
        converged = abs(new[0] - p[0]) < 1e-2 and abs(new[1] - p[1]) < 1e-6 and (
            degree < 2 or abs(new[2] - p[2]) < 1e-9)
        p = new
        if converged:
            break
    if last is not None:
        ata, target, tw_last, sw, nnz = last
        resid = target - basis @ coef(q)
        dof = max(nnz - n_q, 1)
        sigma2 = float((tw_last @ (resid * resid)) / max(sw, 1e-12) * nnz / dof)
        cov_q = inverse_normal_matrix(np.array(ata)) * sigma2 * sw / max(nnz, 1)
        # Jacobian of p w.r.t. q
        jac = np.zeros((n_q, n_q))
        jac[0, 0] = 1.0
        jac[0, 1], jac[1, 1] = -y0 / 1000.0, 1 / 1000.0
        if degree > 1:
            jac[0, 2], jac[1, 2], jac[2, 2] = 0.5 * y0 * y0 / 1e6, -y0 / 1e6, 1 / 1e6
        cov = jac @ cov_q @ jac.T
    k, inside, _ = _assign_poly(xy, p, cfg)
    return _JointSolution(p, cov, k, inside, tw)


def inverse_normal_matrix(m: np.ndarray) -> np.ndarray:
    """The inverse of a small normal matrix ``AᵀWA`` (for a covariance): the plain inverse when it is well
    conditioned, else the pseudo-inverse. (``pinv`` is an SVD: 4–5× the time of ``inv`` for these 2×2–4×4
    matrices, a few are made per frame; 2×2 and 3×3 are inverted by their adjugate in Python floats, a third of
    ``np.linalg.inv``'s per-call time.) Well conditioned means every ``m_ii·(m⁻¹)_ii`` (≥ 1 for a positive
    definite matrix, and at most its condition number) is below 1e8; there the two agree within 1e-9
    (relative, measured on 6,000 random matrices)."""
    m = np.asarray(m, dtype=np.float64)
    d = np.diag(m)
    if np.all(d > 0):
        inv = _adjugate_inverse(m.tolist()) if len(m) in (2, 3) else None
        if inv is None:
            try:
                inv = np.linalg.inv(m)
            except np.linalg.LinAlgError:
                inv = None
        if inv is not None and np.all(np.isfinite(inv)) and float(np.max(d * np.diag(inv))) < 1e8:
            return inv
    return np.linalg.pinv(m)


def _adjugate_inverse(m: list[list[float]]) -> np.ndarray | None:
    """``m⁻¹`` of a 2×2 or 3×3 matrix by its adjugate; ``None`` when the determinant is 0 or not finite."""
    if len(m) == 2:
        (a, b), (c, d) = m
        det = a * d - b * c
        if det == 0.0 or not math.isfinite(det):
            return None
        return np.array([[d, -b], [-c, a]]) / det
    (a, b, c), (d, e, f), (g, h, i) = m
    adj = [[e * i - f * h, c * h - b * i, b * f - c * e],
           [f * g - d * i, a * i - c * g, c * d - a * f],
           [d * h - e * g, b * g - a * h, a * e - b * d]]
    det = a * adj[0][0] + b * adj[1][0] + c * adj[2][0]
    if det == 0.0 or not math.isfinite(det):
        return None
    return np.array(adj) / det


def _solve_small(m: list[list[float]], rhs: list[float]) -> list[float] | None:
    """``m⁻¹·rhs`` for a small (2×2, 3×3) system, Gaussian elimination with partial pivoting in Python floats
    (what ``np.linalg.solve`` does, without its per-call overhead, which dominated an IRLS iteration); ``None`` for
    a singular or non-finite system. 2×2 and 3×3 by Cramer's rule (a fifth of the time; the IRLS solves ~20 a
    frame), the same solution to rounding for the well-conditioned normal equations of the fits here."""
    n = len(rhs)
    if n == 2:
        (a, b), (c, d) = m
        det = a * d - b * c
        if det == 0.0 or not math.isfinite(det):
            return None
        out = [(d * rhs[0] - b * rhs[1]) / det, (a * rhs[1] - c * rhs[0]) / det]
        return out if all(math.isfinite(v) for v in out) else None
    if n == 3:
        (a, b, c), (d, e, f), (g, h, i) = m
        c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors of the first row
        det = a * c0 + b * c1 + c * c2
        if det == 0.0 or not math.isfinite(det):
            return None
        r0, r1, r2 = rhs
        out = [(r0 * c0 + b * (f * r2 - r1 * i) + c * (r1 * h - e * r2)) / det,
               (a * (r1 * i - f * r2) + r0 * c1 + c * (d * r2 - r1 * g)) / det,
               (a * (e * r2 - r1 * h) + b * (r1 * g - d * r2) + r0 * c2) / det]
        return out if all(math.isfinite(v) for v in out) else None
    m = [row[:] + [rhs[i]] for i, row in enumerate(m)]
    for col in range(n):
        piv = max(range(col, n), key=lambda i: abs(m[i][col]))
        if not m[piv][col] != 0.0 or not math.isfinite(m[piv][col]):
            return None
        m[col], m[piv] = m[piv], m[col]
        pr = m[col]
        inv = 1.0 / pr[col]
        for i in range(col + 1, n):
            f = m[i][col] * inv
            if f != 0.0:
                row = m[i]
                for j in range(col, n + 1):
                    row[j] -= f * pr[j]
    out = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = m[i][n]
        for j in range(i + 1, n):
            acc -= m[i][j] * out[j]
        out[i] = acc / m[i][i]
    return out if all(math.isfinite(v) for v in out) else None


def _curve_start(xy: np.ndarray, w: np.ndarray, line: _JointSolution, cfg: RowFitConfig) -> np.ndarray:
    """A starting curve ``(x0, slope, κ)``: a grid search over ``κ`` (and the slope near the line's, corrected for
    the curve's tilt about the points' centre) for the best-concentrated phase of ``X − slope·Y − ½κY²`` modulo the
    spacing — the heading search of :func:`estimate_row_pattern` with one more dimension. A tight curve leaves the
    line's band far ahead, so the curve cannot be grown from the line's inliers alone."""
    s = cfg.row_spacing_mm
    x, y = xy[:, 0], xy[:, 1]
    wn = w / max(float(w.sum()), 1e-12)
    y_mean = float((wn * y).sum())
    kmax = cfg.max_curvature_1pm / 1000.0
    span = _quantile(y, 0.95) if len(y) else 1.0
    # a step that moves the far points by a tenth of the spacing
    k_step = max(0.2 * s / max(span, 1000.0) ** 2, kmax / 60.0)
    n_k = int(np.floor(2 * kmax / k_step + 1e-9)) + 1
    kappas = -kmax + k_step * np.arange(n_k)
    # slope offsets δ: ±tan 2° in 16 equal steps (≈ 0.25° each)
    d_step = math.tan(math.radians(2.0)) / 8
    d_slope = d_step * np.arange(-8, 9)
    # the phasor of X − slope·Y − ½κY², slope = p₁ − κ·ȳ + δ, factorises into one of X − p₁·Y, one of
    # κ·(ȳ·Y − ½Y²) and one of −δ·Y: the (κ, δ) grid of resultants is one matrix product. Both grids are
    # uniform, so their phasors are powers of one step's (a running product: a tenth of the exponentials)
    k2 = 2j * np.pi / s
    base = wn * np.exp(k2 * (x - line.p[1] * y))
    bent = y_mean * y - 0.5 * y * y
    bend = _phasor_powers(kappas[0] * k2 * bent, k_step * k2 * bent, n_k)
    tilt = _phasor_powers(d_slope[0] * -k2 * y, d_step * -k2 * y, len(d_slope)).T
    r = (bend * base) @ tilt
    # the first best (κ, then δ), as a scan over κ keeping a strictly better one would find
    i, j = divmod(int(np.argmax(np.abs(r))), len(d_slope))
    kap = float(kappas[i])
    best = (float(np.angle(r[i, j]) / (2 * np.pi) * s), float(line.p[1] - kap * y_mean + d_slope[j]), kap)
    phase, slope, kap = best
    # the row through x0 nearest the line's target row (at the points' centre, where both agree best)
    x_line = line.p[0] + line.p[1] * y_mean
    x_curve = phase + slope * y_mean + 0.5 * kap * y_mean**2
    return np.array([phase + round((x_line - x_curve) / s) * s, slope, kap])


def _quantile(values: np.ndarray, q: float) -> float:
    """``np.quantile(values, q)`` (its default "linear" method, the same value) from one partition: a third of its
    per-call time on the few hundred values here."""
    n = len(values)
    virtual = (n - 1) * q
    lo = int(math.floor(virtual))
    hi = min(lo + 1, n - 1)
    part = np.partition(values, [lo, hi] if hi != lo else [lo])
    a, b = float(part[lo]), float(part[hi])
    t = virtual - lo
    return b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t


def _phasor_powers(first: np.ndarray, step: np.ndarray, count: int) -> np.ndarray:
    """``exp(first + k·step)`` for ``k = 0 … count − 1``, shape ``(count, len(first))``, as a running product of
    ``exp(step)``: two complex exponentials per column instead of ``count`` (a quarter of the time for 17 rows;
    ~1e-15 relative error per step)."""
    out = np.empty((count, len(first)), dtype=np.complex128)
    out[0] = np.exp(first)
    z = np.exp(step)
    for k in range(1, count):
        np.multiply(out[k - 1], z, out=out[k])
    return out


def _fit_curve(xy: np.ndarray, w: np.ndarray, line: _JointSolution, cfg: RowFitConfig,
               prior: tuple[float, float] | None) -> tuple[_JointSolution | None, dict]:
    """Try the curved model. Returns the chosen curve (``None``: keep the line) and the report fields:
    ``curvature_data_1pm``/``curvature_data_std_1pm`` (this frame's own estimate, for a tracker),
    ``curvature_1pm``/``curvature_std_1pm`` (with the prior) and ``curve_evidence``."""
    report: dict = {}
    y_in = xy[line.inside, 1]
    if len(y_in) < 3 * cfg.min_points_per_row or np.ptp(y_in) < cfg.min_curve_span_mm:
        return None, report
    data = _joint_irls(xy, w, _curve_start(xy, w, line, cfg), cfg, 2)
    if data is None or not np.isfinite(data.cov[2, 2]) or data.cov[2, 2] <= 0:
        return None, report
    k_d, var_d = float(data.p[2]) * 1000.0, float(data.cov[2, 2]) * 1e6 * cfg.curvature_error_factor**2
    report.update(curvature_data_1pm=k_d, curvature_data_std_1pm=math.sqrt(var_d))
    # this frame's evidence, combined with what earlier frames said (the prior: a tracker's prediction)
    k_post, var_post = k_d, var_d
    if prior is not None and all(math.isfinite(v) for v in prior) and prior[1] > 0:
        info = 1.0 / var_d + 1.0 / prior[1] ** 2
        k_post, var_post = (k_d / var_d + prior[0] / prior[1] ** 2) / info, 1.0 / info
    n = int(np.count_nonzero(data.tukey_weight > 0))
    penalty = 2.0 if cfg.curve_criterion == "aic" else math.log(max(n, 2))
    evidence = k_post * k_post / var_post - penalty
    report["curve_evidence"] = evidence
    if evidence <= cfg.curve_margin or abs(k_post) > cfg.max_curvature_1pm:
        return None, report
    sol = data
    if k_post != k_d:  # re-fit offset and slope with the combined curvature held
        kap = k_post / 1000.0
        bent = xy.copy()
        bent[:, 0] -= 0.5 * kap * xy[:, 1] ** 2
        held = _joint_irls(bent, w, data.p[:2], cfg, 1)
        if held is None:
            return None, report
        sol = _JointSolution(np.array([held.p[0], held.p[1], kap]), data.cov, held.k, held.inside, held.tukey_weight)
    report.update(curvature_1pm=k_post, curvature_std_1pm=math.sqrt(var_post))
    return sol, report


def _fit_joint(xy: np.ndarray, w: np.ndarray, x0: float, slope: float, cfg: RowFitConfig,
               curvature_prior: tuple[float, float] | None = None) -> RowFit:
    """Parallel rows, one slope, known spacing; Tukey-biweight IRLS with re-assignment each iteration; then the
    curved model, kept only when the data support it (see the module docstring)."""
    line = _joint_irls(xy, w, np.array([x0, slope]), cfg, 1)
    if line is None:
        return _empty("joint", len(xy))
    sol, curve = line, {}
    if cfg.fit_curvature:
        curved, curve = _fit_curve(xy, w, line, cfg, curvature_prior)
        if curved is not None:
            sol = curved
    p = sol.p
    k, inside, res = _assign_poly(xy, p, cfg)
    return _joint_rows(xy, p, k, inside & (np.abs(res) < cfg.inlier_mm), cfg, **curve)


def _joint_rows(xy: np.ndarray, p: np.ndarray, k: np.ndarray, ok: np.ndarray, cfg: RowFitConfig, **curve) -> RowFit:
    """:func:`_row_result` for a joint fit (row ``k`` is ``p`` shifted by ``k·s``; members: ``ok`` points of
    row ``k``), every row at once: the same rows, residuals (the row's own ``x_at``, in its operation order) and
    extents, without a Python pass over each row's points."""
    n, s = len(xy), cfg.row_spacing_mm
    row_index = np.full(n, UNASSIGNED, dtype=np.int64)
    inlier = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return RowFit("joint", (), row_index, inlier, **curve)
    kk = k[idx]
    order = np.argsort(kk, kind="stable")
    idx, kk = idx[order], kk[order]
    ids, first, counts = np.unique(kk, return_index=True, return_counts=True)
    x, y = xy[idx, 0], xy[idx, 1]
    x0 = p[0] + kk * s  # = float(p[0] + row·s), each row's x0_mm
    res = x - (x0 + p[1] * y + 0.5 * p[2] * y * y if len(p) > 2 else x0 + p[1] * y)
    mean_sq = np.add.reduceat(res * res, first) / counts
    y_lo, y_hi = np.minimum.reduceat(y, first), np.maximum.reduceat(y, first)
    rows = []
    good = counts >= cfg.min_points_per_row
    for j in np.flatnonzero(good):
        row = int(ids[j])
        params = (float(p[0] + row * s), *(float(v) for v in p[1:]))
        line = RowLineTractor(*params) if len(params) == 2 else RowCurveTractor(*params)
        rows.append(FittedRow(row, line, int(counts[j]), float(np.sqrt(mean_sq[j])), float(y_lo[j]),
                              float(y_hi[j])))
    member = np.repeat(good, counts)
    row_index[idx[member]] = kk[member]
    inlier[idx[member]] = True
    return RowFit("joint", tuple(rows), row_index, inlier, **curve)


def _fit_hough(xy: np.ndarray, w: np.ndarray, x0: float, slope: float, cfg: RowFitConfig) -> RowFit:
    """Point-set Hough transform (OpenCV) in a frame centred on the points; rows near the expected direction."""
    s = cfg.row_spacing_mm
    centre = xy.mean(axis=0)
    pts = (xy - centre).astype(np.float32)
    rho_max = float(np.abs(pts).max() * 1.5 + s)
    rho_step = 10.0  # mm
    # a row X = a + bY has normal angle theta with cos(theta)·X + sin(theta)·Y = rho, theta ≈ −atan(b) near 0
    th = math.radians(cfg.max_heading_deg)
    theta_step = math.radians(0.25)
    lines = cv2.HoughLinesPointSet(pts.reshape(-1, 1, 2), 4 * (2 * cfg.max_rows + 1), cfg.min_points_per_row,
                                   -rho_max, rho_max, rho_step, -th, th, theta_step)
    lines_out, members = {}, {}
    if lines is None:
        return _row_result("hough", xy, {}, {}, len(xy), cfg)
    taken: list[float] = []
    for votes, rho, theta in lines.reshape(-1, 3):
        if votes < cfg.min_points_per_row or abs(math.cos(theta)) < 1e-9:
            continue
        # X' = (rho − sin θ · Y') / cos θ in centred coordinates → back to tractor coordinates
        b = -math.tan(theta)
        a = rho / math.cos(theta) + centre[0] - b * centre[1]
        row = round((a - x0 + (b - slope) * 0.0) / s)
        if abs(row) > cfg.max_rows or row in lines_out or any(abs(a - t) < s / 2 for t in taken):
            continue
        res = xy[:, 0] - (a + b * xy[:, 1])
        idx = np.flatnonzero(np.abs(res) < cfg.inlier_mm)
        if len(idx) < cfg.min_points_per_row:
            continue
        refined = _lstsq_line(xy[idx], w[idx])  # Hough finds the line; least squares on its support places it
        if refined is not None:
            a, b = refined
        lines_out[row], members[row] = (a, b), idx
        taken.append(a)
    return _row_result("hough", xy, lines_out, members, len(xy), cfg)


#: With a slope prior (tracking), the full heading search overrules the window around the prediction when its
#: best heading lies outside the window and its rows concentrate the points this much more (the resultant length
#: of :func:`estimate_row_pattern`). A filter that feeds its heading back as the prior otherwise tracks a phantom
#: where the points show no rows: tiny seedlings among weeds were followed at a 10–20° heading while the truth
#: was ±3°. Per fit on rendered drives, the full search beat the window by this margin in 83 of 176 tracked fits
#: at stage V1 (the D435) and 220 of 349 (a steep 800×600 camera), and in none of 1,284 on the default field,
#: 8 weeds/m² and stage V6 (three cameras): by 1.1×, still 3 of 323 (stage V6, 1280×720).
TRACK_CONTRADICTION = 1.25
#: The check costs a full heading search (0.7–1.4 ms for 250 points); rows that gather the points well are not
#: checked (the default field's fits: 0.6–0.9; 0.43 and more on the benchmark drives; stage V1: 0.0–0.3).
CHECK_PRIOR_BELOW_CONTRAST = 0.5

#: Points farther than this from the tractor (mm, either coordinate) are not plants but overflow (the Hough fit
#: works in float32): ``fit_rows`` leaves them out, as it does points that are not finite.
_MAX_ABS_MM = 1e9


def fit_rows(xy_tractor_mm: np.ndarray, weight: np.ndarray | None = None, *, method: FitMethod = "joint",
             config: RowFitConfig | None = None, reference_xy_mm: tuple[float, float] = (0.0, 0.0),
             slope_prior: float | None = None, seed: int = 0,
             curvature_prior: tuple[float, float] | None = None) -> RowFit:
    """Assign ground points ``(N, 2)`` to rows and fit them; row 0 is the one nearest ``reference_xy_mm``.

    Args:
        xy_tractor_mm: plant points on the ground, tractor frame, mm.
        weight: per-point weights (detection confidences), default 1.
        method: one of :data:`FIT_METHODS`.
        reference_xy_mm: ``(X, Y)`` where the target row is expected: the implement, or the tracker's prediction.
        slope_prior: the tracker's predicted slope, added to the heading search.
        curvature_prior: ``(κ, σ)`` in 1/m, what earlier frames said about the rows' curvature (a tracker's
            prediction); combined with this frame's estimate for the model choice and the curve (``joint`` only).
        seed: RANSAC's random seed (fits are deterministic for a seed).
    """
    cfg = config or RowFitConfig()
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    w = np.ones(n) if weight is None else np.clip(np.asarray(weight, dtype=np.float64).reshape(-1), 1e-3, None)
    if method not in FIT_METHODS:
        raise ValueError(f"unknown fit method {method!r}; expected one of {', '.join(FIT_METHODS)}")
    if len(w) != n:
        raise ValueError(f"fit_rows: {n} points but {len(w)} weights")
    if slope_prior is not None and not math.isfinite(slope_prior):
        slope_prior = None  # no prediction rather than a NaN in the heading search
    if curvature_prior is not None and not all(math.isfinite(x) for x in curvature_prior):
        curvature_prior = None
    finite = (np.abs(xy) <= _MAX_ABS_MM).all(axis=1) & np.isfinite(w)  # NaN compares False
    if not finite.all():  # a point that is not finite (or 1000 km off) is nobody's row: fit the others without it
        fit = fit_rows(xy[finite], w[finite], method=method, config=cfg, reference_xy_mm=reference_xy_mm,
                       slope_prior=slope_prior, seed=seed, curvature_prior=curvature_prior)
        row_index = np.full(n, UNASSIGNED, dtype=np.int64)
        inlier = np.zeros(n, dtype=bool)
        row_index[finite], inlier[finite] = fit.row_index, fit.inlier
        return dataclasses.replace(fit, row_index=row_index, inlier=inlier)
    if n < cfg.min_points_per_row:
        return _empty(method, n)
    pattern = estimate_row_pattern(xy, w, cfg, slope_prior)
    fit = _fit_from_pattern(xy, w, pattern, method, cfg, reference_xy_mm, seed, curvature_prior)
    if slope_prior is not None and not fit.row_contrast >= CHECK_PRIOR_BELOW_CONTRAST:
        # a tracker's prediction narrows the heading search to a window around it, so a wrong prediction is
        # confirmed by whatever comb fits best in the window; where the rows are weak the data may overrule it
        free = estimate_row_pattern(xy, w, cfg, None)
        if (free[2] > TRACK_CONTRADICTION * pattern[2]
                and abs(math.degrees(math.atan(free[1]) - math.atan(pattern[1]))) > cfg.tracking_window_deg):
            fit = _fit_from_pattern(xy, w, free, method, cfg, reference_xy_mm, seed, curvature_prior)
    return fit


def _fit_from_pattern(xy: np.ndarray, w: np.ndarray, pattern: tuple[float, float, float], method: FitMethod,
                      cfg: RowFitConfig, reference_xy_mm: tuple[float, float], seed: int,
                      curvature_prior: tuple[float, float] | None) -> RowFit:
    """The fit of ``method`` started from :func:`estimate_row_pattern`'s ``(phase_x0, slope, _)``, row 0 the
    pattern's row nearest the reference, with its :func:`row_contrast`."""
    phase_x0, slope, _ = pattern
    x0 = _centre_x0(phase_x0, slope, cfg, *reference_xy_mm)
    if method == "joint":
        fit = _fit_joint(xy, w, x0, slope, cfg, curvature_prior)
    elif method == "hough":
        fit = _fit_hough(xy, w, x0, slope, cfg)
    else:
        k, inside = _assign(xy, x0, slope, cfg)
        fit = _fit_independent(method, xy, w, k, inside, cfg, np.random.default_rng(seed))
    fit = _reindex_to_reference(fit, cfg, reference_xy_mm)
    return dataclasses.replace(fit, row_contrast=row_contrast(xy, w, fit, cfg))


def row_contrast(xy_tractor_mm: np.ndarray, weight: np.ndarray, fit: RowFit, cfg: RowFitConfig) -> float:
    """How much more the points gather on the fitted rows than points scattered at random would, in ``[0, 1]``.

    Every fit finds rows: a search over offsets and headings lays a comb of the known spacing over any points and
    keeps the placement with the most of them near its teeth. Over points with no row structure (seedlings too
    small to tell from the soil's specks, a bare field, a camera on the headland) that still gives rows, with a
    residual (≈ ``inlier_mm/√3``) and a support not far from a real fit's. What random points cannot give is a
    large share near the teeth: within ``±inlier_mm`` of a comb of spacing ``s`` lie ``f₀ = 2·inlier_mm/s`` of
    them (0.2 by default). So, over the points within the rows' forward extent, each counted at its distance
    from the nearest row of the fitted pattern (the rows' ``x(Y)`` repeated every spacing, so plants of rows
    beyond those fitted count too), weighted as in the fit::

        contrast = (f − f₀) / (1 − f₀),   f = the weighted share within ±inlier_mm

    clipped to ``[0, 1]``: 1 when every point is on a row, about 0 for points with no rows. Medians per frame on
    rendered drives (the paper's D435, 4 s): 0.80 on the default field, 0.57 with 8 weeds/m², 0.58 at growth stage
    V6, 0.11 at V1 (seedlings of a few pixels among weeds of the same size, where the offsets were off by 300 mm).
    NaN without rows or points, or when ``2·inlier_mm`` is not less than the spacing.
    """
    s = cfg.row_spacing_mm
    f0 = 2.0 * cfg.inlier_mm / s
    if not fit.rows or not 0.0 < f0 < 1.0:
        return math.nan
    ref = fit.centre if fit.centre is not None else fit.rows[0]
    y_lo = min(r.y_min_mm for r in fit.rows)
    y_hi = max(r.y_max_mm for r in fit.rows)
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(weight, dtype=np.float64).reshape(-1)
    inside = (xy[:, 1] >= y_lo) & (xy[:, 1] <= y_hi) if math.isfinite(y_lo) and math.isfinite(y_hi) \
        else np.ones(len(xy), bool)
    if not inside.any() or not np.sum(w[inside]) > 0:
        return math.nan
    x, y, w = xy[inside, 0], xy[inside, 1], w[inside]
    res = x - (np.asarray(ref.line.x_at(y), dtype=np.float64) - ref.index * s)
    res = res - s * np.round(res / s)  # to the nearest row of the pattern
    on = np.abs(res) < cfg.inlier_mm
    return above_chance(float(np.sum(w * on) / np.sum(w)), f0)


def above_chance(share: float, chance: float) -> float:
    """``(share − chance)/(1 − chance)`` clipped to ``[0, 1]``: how far a share of points on the rows stands above
    the ``chance`` share random points give (the row contrast, here and in image space)."""
    return float(min(max((share - chance) / (1.0 - chance), 0.0), 1.0))


def _reindex_to_reference(fit: RowFit, cfg: RowFitConfig, reference_xy_mm: tuple[float, float]) -> RowFit:
    """Renumber rows so that index 0 is the fitted row nearest the reference point (fits may drift the phase)."""
    if not fit.rows:
        return fit
    ref_x, ref_y = reference_xy_mm
    nearest = min(fit.rows, key=lambda r: abs(float(r.line.x_at(ref_y)) - ref_x))
    dist = abs(float(nearest.line.x_at(ref_y)) - ref_x)
    if fit.method == "joint" or dist > cfg.row_spacing_mm * (0.5 + cfg.band_fraction):
        # the nearest row keeps its place in the pattern, as many rows from the target as it lies spacings from the
        # reference, so row 0 may have no row this frame. Always for the joint fit, whose rows are one pattern
        # (X_k = x0 + k·s, one slope and curvature): a gap in the target row must not make a neighbour within 0.85
        # spacing of the reference the target. The per-row fits take the nearest row within 0.85 spacing.
        shift = nearest.index - round((float(nearest.line.x_at(ref_y)) - ref_x) / cfg.row_spacing_mm)
    else:
        shift = nearest.index
    if shift == 0:
        return fit
    rows = tuple(dataclasses.replace(r, index=r.index - shift) for r in fit.rows)
    idx = np.where(fit.row_index == UNASSIGNED, UNASSIGNED, fit.row_index - shift)
    return dataclasses.replace(fit, rows=rows, row_index=idx)
