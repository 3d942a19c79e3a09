"""Image-space crop-row detection for views without a calibration (CRBD, the real maize video).

A camera looking forward along parallel, equally spaced rows on flat ground sees them as lines that meet at a
vanishing point on the horizon. Without roll, every image row ``v`` is the image of a ground line at constant
depth, so the rows cross it at *equally spaced* ``u``: row ``k`` lies at ``u_k(v) = c(v) + k·d(v)``, with the
spacing ``d(v)`` linear in ``v`` (zero on the horizon) and, for straight rows, the centre row ``c(v)`` linear too
— and then all rows meet in one vanishing point ``(c(v_h), v_h)`` by construction. (This is how the Crop Row
Benchmark Dataset parameterises its ground truth.) Curved rows bend ``c(v)``; lens distortion and uneven ground
bend ``d(v)`` a little. So the final model is ``c(v)`` a polynomial of degree
:attr:`ImageRowDetector.center_degree` (3) and ``d(v)`` one of degree :attr:`ImageRowDetector.spacing_degree`
(2), reached from the straight, single-vanishing-point model.

How it is found, on a vegetation mask (or rasterised plant points) reduced to ``work_width_px``:

1. **Bands.** The mask is cut into horizontal bands; each band's column profile ``p(u)`` (vegetation fraction)
   is a periodic signal with period ``d(v)``.
2. **Comb score.** For every candidate period ``d`` (a geometric grid), the phase of the profile's Fourier
   component at ``1/d`` places a comb of rows ``φ + k·d``; its contrast is the mean profile on the teeth minus the
   mean halfway between them, and the score is that contrast × √(teeth in the image), like a t-score. Unlike the
   Fourier magnitude, the contrast separates the true period from its harmonics: at ``d/2`` half the teeth fall in
   gaps (half the contrast), at ``2·d`` the "gaps" fall on rows (≈ 0).
3. **Spacing line.** ``d(v) = d_b·(1 − q·(v_b − v))`` over a grid of the bottom spacing ``d_b`` and the
   inverse horizon distance ``q`` (parallel rows are ``q = 0``), maximising the summed band scores: one global
   choice, so a band full of weeds cannot pick its own period.
4. **Straight centre row.** With ``d(v)`` fixed, each band's Fourier phase says where the rows are modulo
   ``d(v)``. A Hough-like search over the slope and the bottom position of a straight ``c(v)`` maximises the
   bands' phase agreement ``Σ w_b cos(2π (c(v_b) − φ_b) / d_b)``.
5. **Curves.** Each band's phase is unwrapped to the comb tooth nearest the current ``c(v)``, bands further than
   ``inlier_frac·d`` are dropped, and ``c(v)`` is refitted (degree 1, then ``center_degree``). Finally ``c(v)``
   and ``d(v)`` are polished together (:func:`_refine_joint`); the polish is kept only if its rows sit on more
   vegetation (comb contrast) than the unpolished ones.

Above the highest band that supported the fit, ``c(v)`` and ``d(v)`` continue along their tangents (a polynomial
extrapolates badly); above the horizon (``d < min_spacing_px``) there are no rows and ``u`` is NaN. Row 0 is the
row nearest the image centre at the bottom of the image.

Confidence, in ``[0, 1]``: the Michelson contrast ``(rows − gaps) / (rows + gaps)`` of the band profiles sampled
on the fitted rows, clipped at 0, summed over the bands that agree with the fit and divided by the number of bands
that hold vegetation. Bare gaps between clean rows, found all the way up, give ≈ 1; weeds everywhere or no rows,
≈ 0. :meth:`ImageRowDetector.__call__` returns ``None`` when no band shows rows at all (no silent guessing).

All coordinates are image pixels in the frame of :mod:`cropline.detect.base`: ``u`` right, ``v`` down, origin at
the top-left corner of the top-left pixel; a value for image row ``v`` (0-based) is taken at ``v + 0.5``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.polynomial import Polynomial
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import minimize

from cropline.errors import InputError


@dataclass(frozen=True)
class ImageRows:
    """Crop rows found in one image, as ``u`` per image row.

    Attributes:
        u_px: shape ``(H, K)`` float64: ``u`` of row ``k[j]`` in image row ``v`` (at ``v + 0.5``); NaN above
            the horizon. Rows ``k`` from the leftmost to the rightmost one that is in the image anywhere in the
            observed range, always including ``−1, 0, 1``.
        k: shape ``(K,)`` int64, ascending; 0 is the centre row, the one nearest the image centre at the bottom.
        center_u_px: shape ``(H,)`` float64, ``c(v)``: ``u`` of row 0 (same as ``u_px[:, k == 0]``).
        spacing_px: shape ``(H,)`` float64, ``d(v)``: spacing between adjacent rows (NaN above the horizon).
        horizon_v_px: where ``d(v)`` reaches 0 (may lie above the image: ``< 0``); ``inf`` means no convergence
            (parallel rows, e.g. a top-down view).
        vanishing_point_uv_px: shape ``(2,)`` float64, ``(c(horizon), horizon)`` along the tangent continuation;
            where all rows meet for straight rows. NaN when ``horizon_v_px`` is infinite.
        observed_v_px: shape ``(2,)`` float64, ``(top, bottom)`` of the image rows whose bands supported the fit.
        confidence: in ``[0, 1]``, see the module docstring.
        image_size_wh: ``(W, H)`` pixels.
    """

    u_px: np.ndarray
    k: np.ndarray
    center_u_px: np.ndarray
    spacing_px: np.ndarray
    horizon_v_px: float
    vanishing_point_uv_px: np.ndarray
    observed_v_px: np.ndarray
    confidence: float
    image_size_wh: tuple[int, int]

    def row_u_px(self, k: int) -> np.ndarray:
        """``u`` of row ``k`` in every image row, shape ``(H,)``; computed from ``c`` and ``d`` for any ``k``."""
        return self.center_u_px + k * self.spacing_px

    def adjacent_u_px(self, m: int = 3) -> np.ndarray:
        """Shape ``(H, m)``: ``m`` adjacent rows centred on row 0 (``k = −(m−1)/2 … (m−1)/2``), left to right —
        the layout the CRBD metric scores."""
        if m < 1 or m % 2 == 0:
            raise ValueError(f"adjacent_u_px: m must be a positive odd number, got {m}")
        half = (m - 1) // 2
        return np.column_stack([self.row_u_px(k) for k in range(-half, half + 1)])


@dataclass(frozen=True)
class ImageRowDetector:
    """Finds perspective crop rows in a vegetation mask; see the module docstring for the method.

    Attributes:
        work_width_px: the mask is reduced (area averaging) to at most this width first; results are in the
            input's pixels. Keeps the cost fixed for any video size.
        band_frac: band height as a fraction of the (reduced) image height.
        min_period_frac, max_period_frac: candidate row spacings, as fractions of the image width.
        period_step: relative step of the geometric grid of candidate spacings.
        max_spacing_growth: the spacing at the top of the image may exceed the spacing at the bottom by at most
            this factor (1 = never wider at the top; a little more allows roll or a camera looking down steeply).
        min_horizon_gap_frac: the horizon lies at least this fraction of the image height above the lowest band
            with vegetation.
        horizon_steps: grid steps of the horizon search (see :meth:`_fit_spacing`).
        center_degree: polynomial degree of ``c(v)``: 1 straight rows; 3 (default) follows the curved rows of
            CRBD (2 leaves the median CRBD ground truth 0.14 row spacings away somewhere, 3 0.07).
        spacing_degree: polynomial degree of ``d(v)`` in the final polish (1 = exact perspective of flat ground;
            2 absorbs lens distortion and ground that is not flat).
        refine_joint: polish ``c(v)`` and ``d(v)`` together after the comb fit (see :func:`_refine_joint`).
        polish_check: keep the polish only if its rows sit on more vegetation than the unpolished ones.
        polish_iterations: at most this many BFGS iterations for the polish.
        inlier_frac: a band whose row phase lies further than this fraction of ``d`` from the fit is an outlier.
        min_band_vegetation: a band with less vegetation than this (mean of the mask) carries no row signal.
        smooth_px: Gaussian smoothing of each band profile before sampling (reduced pixels).
        min_spacing_px: rows where the fitted spacing is below this (input pixels) are "above the horizon".
        max_center_slope, slope_step: the straight-row search's range and step of ``du/dv`` of the centre row.
        offset_step_px: the straight-row search's step of the centre row's bottom position (reduced pixels).
        refine_iterations: re-wrap/refit rounds per polynomial degree.
    """

    work_width_px: int = 320
    band_frac: float = 1 / 30
    min_period_frac: float = 1 / 50
    max_period_frac: float = 0.7
    period_step: float = 0.015
    max_spacing_growth: float = 1.1
    min_horizon_gap_frac: float = 0.15
    horizon_steps: int = 160
    center_degree: int = 3
    inlier_frac: float = 0.25
    min_band_vegetation: float = 0.003
    smooth_px: float = 1.0
    min_spacing_px: float = 1.0
    max_center_slope: float = 3.0
    slope_step: float = 0.01
    offset_step_px: float = 0.5
    refine_iterations: int = 5
    refine_joint: bool = True
    polish_check: bool = True
    polish_iterations: int = 60
    spacing_degree: int = 2

    def __post_init__(self) -> None:
        if self.center_degree not in (1, 2, 3):
            raise InputError(f"center_degree must be 1, 2 or 3, got {self.center_degree}", field="center_degree")
        if not 0 < self.min_period_frac < self.max_period_frac <= 1:
            raise InputError("need 0 < min_period_frac < max_period_frac <= 1", field="min_period_frac")
        if self.work_width_px < 32:
            raise InputError(f"work_width_px must be at least 32, got {self.work_width_px}", field="work_width_px")

    def __call__(self, vegetation: np.ndarray) -> ImageRows | None:
        """Rows in a vegetation mask: bool ``(H, W)`` or float weights ``(H, W)`` in ``[0, 1]``.

        Returns ``None`` when no band of the image shows periodic rows.
        """
        weights = np.asarray(vegetation)
        if weights.ndim != 2 or min(weights.shape) < 8:
            raise InputError(f"expected a 2-D vegetation mask of at least 8×8, got shape {weights.shape}",
                             field="vegetation")
        height, width = weights.shape
        scale = min(1.0, self.work_width_px / width)
        work = weights.astype(np.float32)
        if scale < 1.0:
            work = cv2.resize(work, (max(32, round(width * scale)), max(8, round(height * scale))),
                              interpolation=cv2.INTER_AREA)
        sx, sy = work.shape[1] / width, work.shape[0] / height  # input px → work px
        fit = self._fit(work)
        if fit is None:
            return None
        return _to_image_rows(fit, width, height, sx, sy, self.min_spacing_px)

    def from_points(self, points_uv_px: np.ndarray, image_size_wh: tuple[int, int], *,
                    weights: np.ndarray | None = None, radius_px: float | None = None) -> ImageRows | None:
        """Rows through plant points (e.g. detection centres), by drawing them as discs and running the mask
        method. ``points_uv_px`` shape ``(N, 2)``; ``weights`` shape ``(N,)`` (e.g. confidences), default 1;
        ``radius_px`` defaults to 1 % of the image width."""
        width, height = int(image_size_wh[0]), int(image_size_wh[1])
        pts = np.asarray(points_uv_px, dtype=np.float64).reshape(-1, 2)
        w = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
        if len(w) != len(pts):
            raise ValueError(f"from_points: {len(pts)} points but {len(w)} weights")
        radius = max(1, round(radius_px if radius_px is not None else 0.01 * width))
        canvas = np.zeros((height, width), np.float32)
        for (u, v), wt in zip(pts, w, strict=True):
            if np.isfinite(u) and np.isfinite(v):
                cv2.circle(canvas, (int(u), int(v)), radius, float(np.clip(wt, 0, 1)), -1)
        return self(canvas)

    # -- the method ------------------------------------------------------------------------------------------

    def _fit(self, work: np.ndarray) -> _Fit | None:
        h, w = work.shape
        band = max(2, round(h * self.band_frac))
        n_bands = h // band
        bottoms = h - band * np.arange(n_bands)  # band b covers rows [bottom - band, bottom)
        profiles = np.stack([work[b - band:b].mean(axis=0) for b in bottoms])  # (B, w), bottom band first
        v_band = bottoms - band / 2.0  # band centres, work px
        mass = profiles.mean(axis=1)
        active = mass >= self.min_band_vegetation
        if not active.any():
            return None
        periods = np.exp(np.arange(np.log(self.min_period_frac * w), np.log(self.max_period_frac * w),
                                   np.log1p(self.period_step)))
        periods = periods[periods >= 2.0]
        smooth = gaussian_filter1d(profiles, self.smooth_px, axis=1, mode="nearest") if self.smooth_px else profiles
        centred = (profiles - mass[:, None]) * np.hanning(w)[None, :]
        u = np.arange(w) + 0.5
        # (B, P); einsum, not @: these products are small, and a threaded BLAS on a busy machine makes them 15× slower
        grid_coeff = np.einsum("bw,wp->bp", centred, np.exp(-2j * np.pi * u[:, None] / periods[None, :]))
        phase_grid = np.mod(-np.angle(grid_coeff) / (2 * np.pi) * periods[None, :], periods[None, :])
        diff, _, teeth = _comb_contrast(smooth, phase_grid, np.broadcast_to(periods, phase_grid.shape))
        score = diff * np.sqrt(teeth)  # a contrast over n teeth is √n-fold better evidence, as a t-score
        score[~active] = 0.0
        spacing = self._fit_spacing(score, periods, v_band, active, h)
        if spacing is None:
            return None
        d_band = np.polyval(spacing, v_band)
        resolved = d_band >= periods[0]  # above that the rows are closer than the finest comb (or past the horizon)
        active = active & resolved
        d_band = np.maximum(d_band, periods[0])
        coeff = _fourier(centred, u, d_band)
        phase = np.mod(-np.angle(coeff) / (2 * np.pi) * d_band, d_band)
        band_diff, _, teeth = (x[:, 0] for x in _comb_contrast(smooth, phase[:, None], d_band[:, None]))
        weight = np.where(active, np.clip(band_diff * np.sqrt(teeth), 0.0, None), 0.0)
        if not (weight > 0).any():
            return None
        straight = self._fit_straight(coeff, d_band, v_band, weight, w)
        coeffs, inliers = self._refine_center(straight, phase, d_band, v_band, weight)
        used = inliers & (weight > 0)
        if not used.any():
            return None
        top = float(v_band[used].min() - band / 2)
        bottom = float(v_band[used].max() + band / 2)
        domain = [top, bottom]
        center = Polynomial(coeffs[::-1]).convert(domain=domain)
        spacing_poly = Polynomial(spacing[::-1]).convert(domain=domain)
        if self.refine_joint:
            polished = _refine_joint(centred, u, v_band, active, center, spacing_poly, self.center_degree,
                                     self.spacing_degree, self.polish_iterations)
            # keep the polish only if its rows sit on more vegetation than before: a cosine fit can trade the
            # rows' alignment for a better match of a weedy band
            if not self.polish_check or (_rows_contrast(smooth[used], v_band[used], *polished)
                                         >= _rows_contrast(smooth[used], v_band[used], center, spacing_poly)):
                center, spacing_poly = polished
        # row 0 is the one nearest the image centre at the bottom
        shift = np.round((w / 2 - center(h)) / spacing_poly(h))
        center = center + shift * spacing_poly
        d_used = spacing_poly(v_band[used])
        if np.any(d_used <= 0):
            return None
        # contrast of the profiles sampled on the fitted rows themselves
        c_used = np.mod(center(v_band[used]), d_used)
        michelson = _comb_contrast(smooth[used], c_used[:, None], d_used[:, None])[1][:, 0]
        confidence = float(np.sum(np.clip(michelson, 0, 1)) / int(active.sum()))
        return _Fit(center, spacing_poly, (top, bottom), float(np.clip(confidence, 0.0, 1.0)))

    def _fit_spacing(self, score: np.ndarray, periods: np.ndarray, v_band: np.ndarray,
                     active: np.ndarray, height: int) -> np.ndarray | None:
        """``d(v)`` as ``np.polyval`` coefficients (work px): the line maximising the summed band scores.

        The line is ``d(v) = d_b · (1 − q·(v_b − v))`` with ``d_b`` the spacing in the lowest active band ``v_b``
        and ``q = 1 / (v_b − horizon)``, searched over the period grid × a grid of ``q`` from "wider at the top
        by ``max_spacing_growth``" through parallel (``q = 0``) to a horizon ``min_horizon_gap_frac`` of the
        image above ``v_b``. Bands above the horizon, or where the spacing leaves the period grid, add nothing.
        """
        v_lo = float(v_band[active].max())
        dv = v_lo - v_band[active]  # (B,) ≥ 0
        s_act = score[active]  # (B, P)
        rows = np.arange(len(dv))[None, :]
        log_p0 = float(np.log(periods[0]))
        step = float(np.log(periods[1] / periods[0])) if len(periods) > 1 else 1.0

        def total(d_b: np.ndarray, q: np.ndarray) -> np.ndarray:
            """Summed band scores of the lines ``(d_b[i], q[i])``, interpolated between grid periods."""
            d = d_b[:, None] * (1.0 - q[:, None] * dv[None, :])
            pos = (np.log(np.maximum(d, 1e-9)) - log_p0) / step
            i0 = np.floor(pos).astype(np.int64)
            inside = (d > 0) & (i0 >= 0) & (i0 < len(periods) - 1)
            i0 = np.clip(i0, 0, len(periods) - 2)
            f = pos - i0
            value = (1 - f) * s_act[rows, i0] + f * s_act[rows, i0 + 1]
            return np.where(inside, value, 0.0).sum(axis=1)

        q_min = -(self.max_spacing_growth - 1.0) / max(v_lo, 1.0)
        q_max = 1.0 / (self.min_horizon_gap_frac * height)
        # coarse grid (every other period, half the q steps), then the fine grid around its best
        q_coarse = np.linspace(q_min, q_max, max(2, self.horizon_steps // 2))
        db, qq = np.meshgrid(periods[::2], q_coarse, indexing="ij")
        best = int(np.argmax(total(db.ravel(), qq.ravel())))
        ip, iq = np.unravel_index(best, db.shape)
        ip *= 2
        dq = q_coarse[1] - q_coarse[0]
        db, qq = np.meshgrid(periods[max(0, ip - 2):ip + 3],
                             np.linspace(q_coarse[iq] - dq, q_coarse[iq] + dq, 9), indexing="ij")
        scores = total(db.ravel(), qq.ravel())
        best = int(np.argmax(scores))
        if scores[best] <= 0:
            return None
        d_b, q_best = float(db.ravel()[best]), float(qq.ravel()[best])
        return np.array([d_b * q_best, d_b * (1.0 - q_best * v_lo)])

    def _fit_straight(self, coeff: np.ndarray, d_band: np.ndarray, v_band: np.ndarray, weight: np.ndarray,
                      w: int) -> np.ndarray:
        """The straight centre row ``c(v) = c_b + a·(v − v_b)`` whose comb best agrees with every band's phase.

        A Hough-like search over the slope ``a`` and the bottom position ``c_b`` (one period around the image
        centre) of ``Σ_b weight_b · cos(2π (c(v_b) − φ_b) / d_b)``; with ``d(v)`` linear, all the rows it implies
        meet in one vanishing point.
        """
        good = weight > 0
        phasor = np.where(good, weight * coeff / np.maximum(np.abs(coeff), 1e-12), 0.0)  # e^{-2πiφ/d}, weighted
        v_ref = float(v_band[good].max())
        dv = v_band - v_ref
        d_ref = float(np.interp(v_ref, v_band[::-1], d_band[::-1]))
        slopes = np.arange(-self.max_center_slope, self.max_center_slope + 1e-9, self.slope_step)
        offsets = w / 2 + np.arange(-0.5, 0.5, 1.0 / max(8, int(np.ceil(d_ref / self.offset_step_px)))) * d_ref
        tilt = np.exp(2j * np.pi * slopes[:, None] * dv[None, :] / d_band[None, :])  # (A, B)
        shift = np.exp(2j * np.pi * offsets[None, :] / d_band[:, None])  # (B, C)
        agreement = np.real(np.einsum("ab,bc->ac", tilt * phasor[None, :], shift))  # (A, C)
        ia, ic = np.unravel_index(int(np.argmax(agreement)), agreement.shape)
        a, c_b = float(slopes[ia]), float(offsets[ic])
        return np.array([a, c_b - a * v_ref])

    def _refine_center(self, coeffs: np.ndarray, phase: np.ndarray, d_band: np.ndarray, v_band: np.ndarray,
                       weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-wrap each band's phase to the comb tooth nearest the current fit and refit ``c(v)`` on the bands
        within ``inlier_frac·d``, raising the degree to :attr:`center_degree`; returns ``(coeffs, inliers)``."""
        good = weight > 0
        inliers = np.zeros(len(phase), bool)
        for degree in sorted({1, self.center_degree}):
            for _ in range(self.refine_iterations):
                predicted = np.polyval(coeffs, v_band)
                c_band = phase + np.round((predicted - phase) / d_band) * d_band
                new = good & (np.abs(c_band - predicted) <= self.inlier_frac * d_band)
                if new.sum() <= degree:
                    break
                coeffs = np.polyfit(v_band[new], c_band[new], degree, w=np.sqrt(weight[new]))
                if np.array_equal(new, inliers):
                    break
                inliers = new
        if len(coeffs) < self.center_degree + 1:
            coeffs = np.concatenate([np.zeros(self.center_degree + 1 - len(coeffs)), coeffs])
        return coeffs, inliers


@dataclass(frozen=True)
class _Fit:
    """The fitted model in reduced ("work") pixels: ``c(v)`` and ``d(v)`` as polynomials in ``v``."""

    center: Polynomial
    spacing: Polynomial
    observed_v: tuple[float, float]
    confidence: float


def _fourier(centred: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Each band profile's complex Fourier coefficient at its own period: ``centred`` ``(B, w)``, ``d`` ``(B,)``."""
    return np.sum(centred * np.exp(-2j * np.pi * u[None, :] / d[:, None]), axis=1)


def _comb_contrast(profiles: np.ndarray, phase: np.ndarray, periods: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean profile on the comb ``phase + k·period`` minus the mean halfway between teeth.

    ``profiles`` ``(B, w)``; ``phase`` and ``periods`` ``(B, P)`` (P combs per band). Returns
    ``(difference, michelson, teeth)``, each ``(B, P)``: ``michelson = difference / (rows + gaps)``, ``teeth`` the
    number of comb teeth inside the image.
    """
    n_bands, w = profiles.shape
    d = np.broadcast_to(np.asarray(periods, dtype=np.float64), phase.shape)
    out = [np.empty(phase.shape), np.empty(phase.shape), np.empty(phase.shape, dtype=np.int64)]
    # combs of similar period together, each group with just enough teeth to cross the image
    order = np.argsort(d.min(axis=0))
    for group in np.array_split(order, max(1, phase.shape[1] // 24)):
        dg, pg = d[:, group], phase[:, group]
        n_teeth = int(np.ceil(w / dg.min())) + 2
        k = np.arange(-1, n_teeth - 1, dtype=np.float64)
        rows = pg[..., None] + k * dg[..., None]  # (B, G, K)
        on = _sample(profiles, rows)
        off = _sample(profiles, rows + dg[..., None] / 2)
        n_on, n_off = np.sum(~np.isnan(on), axis=-1), np.sum(~np.isnan(off), axis=-1)
        on_mean = np.nansum(on, axis=-1) / np.maximum(n_on, 1)
        off_mean = np.nansum(off, axis=-1) / np.maximum(n_off, 1)
        diff = np.where((n_on > 0) & (n_off > 0), on_mean - off_mean, 0.0)
        total = on_mean + off_mean
        out[0][:, group] = diff
        out[1][:, group] = np.where(total > 0, diff / np.where(total > 0, total, 1.0), 0.0)
        out[2][:, group] = n_on
    return out[0], out[1], out[2]


def _sample(profiles: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Linear interpolation of each band's profile at ``u`` (continuous px, pixel ``i`` centred at
    ``i + 0.5``); NaN outside the image. ``profiles`` ``(B, w)``, ``u`` ``(B, ...)``."""
    n_bands, w = profiles.shape
    x = u - 0.5
    i0 = np.floor(x).astype(np.int64)
    f = x - i0
    inside = (x >= 0) & (x <= w - 1)
    flat = profiles.reshape(-1)
    base = (np.arange(n_bands) * w).reshape((n_bands,) + (1,) * (u.ndim - 1))
    a = flat[base + np.clip(i0, 0, w - 1)]
    b = flat[base + np.clip(i0 + 1, 0, w - 1)]
    return np.where(inside, (1 - f) * a + f * b, np.nan)


def _rows_contrast(profiles: np.ndarray, v_band: np.ndarray, center: Polynomial, spacing: Polynomial) -> float:
    """Summed comb contrast (rows − gaps) of band profiles ``(B, w)`` at ``v_band`` ``(B,)``, sampled on the
    rows of a model; ``−inf`` where the model's spacing collapses."""
    d = spacing(v_band)
    if np.any(d <= 1.0):
        return -np.inf
    phase = np.mod(center(v_band), d)
    return float(np.sum(_comb_contrast(profiles, phase[:, None], d[:, None])[0]))


def _refine_joint(centred: np.ndarray, u: np.ndarray, v_band: np.ndarray, active: np.ndarray,
                  center: Polynomial, spacing: Polynomial, center_degree: int, spacing_degree: int,
                  max_iterations: int) -> tuple[Polynomial, Polynomial]:
    """Polish ``c(v)`` and ``d(v)`` together, raising them to their full degrees, by maximising the profiles'
    agreement with the rows: ``Σ_b Σ_u p̃_b(u) · cos(2π (u − c(v_b)) / d(v_b))`` (``p̃`` the windowed, mean-free
    band profiles). Started from the comb fit, this local optimum is the right one; the cosine objective alone
    would not tell a period from its harmonics, which is why the comb search comes first.
    """
    domain = center.domain
    x = (2 * v_band[active] - domain[0] - domain[1]) / (domain[1] - domain[0])  # in the polynomials' window
    prof = centred[active]
    basis_c = np.vander(x, center_degree + 1, increasing=True)  # (B, nc)
    basis_d = np.vander(x, spacing_degree + 1, increasing=True)
    c0 = np.zeros(center_degree + 1)
    c0[:min(len(center.coef), center_degree + 1)] = center.coef[:center_degree + 1]
    d0 = np.zeros(spacing_degree + 1)
    d0[:min(len(spacing.coef), spacing_degree + 1)] = spacing.coef[:spacing_degree + 1]
    scale = max(float(np.abs(prof).sum()), 1e-12)
    d_floor = 2.0

    def negative_agreement(params: np.ndarray) -> tuple[float, np.ndarray]:
        cc, dc = params[:len(c0)], params[len(c0):]
        c = (basis_c * cc).sum(axis=1)
        d = (basis_d * dc).sum(axis=1)
        if np.any(d < d_floor):
            return 1.0, np.zeros_like(params)
        theta = 2 * np.pi * (u[None, :] - c[:, None]) / d[:, None]
        value = np.sum(prof * np.cos(theta))
        sin_term = prof * np.sin(theta)
        dvalue_dc = np.sum(sin_term, axis=1) * 2 * np.pi / d  # d/dc of cos(theta) = sin(theta)·2π/d
        dvalue_dd = np.sum(sin_term * theta, axis=1) / d  # d/dd of cos(theta) = sin(theta)·theta/d
        grad = np.concatenate([(basis_c * dvalue_dc[:, None]).sum(axis=0), (basis_d * dvalue_dd[:, None]).sum(axis=0)])
        return -value / scale, -grad / scale

    start = np.concatenate([c0, d0])
    result = minimize(negative_agreement, start, jac=True, method="BFGS", options={"maxiter": max_iterations, "gtol": 1e-4})
    best = result.x if result.fun <= negative_agreement(start)[0] else start
    window = center.window
    return (Polynomial(best[:len(c0)], domain=domain, window=window),
            Polynomial(best[len(c0):], domain=domain, window=window))


def _to_image_rows(fit: _Fit, width: int, height: int, sx: float, sy: float, min_spacing_px: float) -> ImageRows:
    """Evaluate the work-pixel model on every input image row and express it in input pixels."""
    v_in = np.arange(height) + 0.5
    v_work = v_in * sy
    top_work = fit.observed_v[0]
    c_top = float(fit.center(top_work))
    slope_top = float(fit.center.deriv()(top_work))
    d_top = float(fit.spacing(top_work))
    d_slope_top = float(fit.spacing.deriv()(top_work))
    above = v_work < top_work
    # above the observed rows both curves continue along their tangents: a polynomial extrapolates badly
    c_work = np.where(above, c_top + slope_top * (v_work - top_work), fit.center(v_work))
    d_work = np.where(above, d_top + d_slope_top * (v_work - top_work), fit.spacing(v_work))
    center = c_work / sx
    spacing = d_work / sx
    sky = ~(spacing >= min_spacing_px)
    # the sky starts at the lowest image row where the spacing collapses
    if sky.any() and (~sky).any():
        last_sky = int(np.flatnonzero(sky).max())
        sky[:last_sky + 1] = True
    center = np.where(sky, np.nan, center)
    spacing = np.where(sky, np.nan, spacing)
    if d_slope_top > 0:
        horizon_work = top_work - d_top / d_slope_top
        horizon = horizon_work / sy
        vp = np.array([(c_top + slope_top * (horizon_work - top_work)) / sx, horizon])
    else:
        horizon = float("inf")
        vp = np.array([np.nan, np.nan])
    # every row that is inside the image somewhere in the observed range, plus -1, 0, 1
    finite = np.isfinite(spacing) & (v_work >= top_work)
    k_lo, k_hi = -1, 1
    if finite.any():
        c_f, d_f = center[finite], spacing[finite]
        k_lo = min(k_lo, int(np.floor(np.min((0 - c_f) / d_f))))
        k_hi = max(k_hi, int(np.ceil(np.max((width - c_f) / d_f))))
    k = np.arange(k_lo, k_hi + 1, dtype=np.int64)
    u = center[:, None] + k[None, :] * spacing[:, None]
    observed = np.array([fit.observed_v[0] / sy, fit.observed_v[1] / sy])
    return ImageRows(u, k, center, spacing, float(horizon), vp, observed, fit.confidence, (width, height))
