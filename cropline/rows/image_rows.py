"""Image-space crop-row detection for views without a calibration (CRBD, the real maize video).

A camera looking forward along parallel, equally spaced rows on flat ground sees them as lines that meet at a
vanishing point on the horizon. Without roll, every image row ``v`` is the image of a ground line at constant
depth, so the rows cross it at *equally spaced* ``u``: row ``k`` lies at ``u_k(v) = c(v) + k·d(v)``, with the
spacing ``d(v)`` linear in ``v`` (zero on the horizon) and, for straight rows, the centre row ``c(v)`` linear too
— and then all rows meet in one vanishing point ``(c(v_h), v_h)`` by construction. (This is how the Crop Row
Benchmark Dataset parameterises its ground truth.) Lens distortion and uneven ground bend ``d(v)`` a little: it
is a polynomial of degree :attr:`ImageRowDetector.spacing_degree` (2).

**Curved rows, through the same vanishing-point geometry.** A pinhole camera at height ``h``, pitched down by
``θ``, without roll, sees the ground point ``(X, Y)`` (lateral, forward) at ``u − u_0 = X·s·cos θ / h`` and
``Y = A/s + B`` with ``s = v − v_h`` (``A = f·h/cos²θ``, ``B = −h·tan θ``): image row ``s`` is the ground line at
distance ``Y(s)``, and dividing by ``s`` undoes the perspective across it. Parallel ground rows that share one
curvature ``κ``, ``X_k(Y) = a + k·D + b·Y + ½·κ·Y²``, therefore appear as

    u_k(v) = α + (β + k·δ)·s + γ/s,    γ = ½·κ·A²·cos θ / h,

the straight rows through the vanishing point plus one term ``γ/s``, *the same for every row* (it does not depend
on ``k``); a curvature that changes with the distance (``+ ⅙·κ'·Y³``) adds a term in ``1/s²``. So ``c(v)`` is
the straight row plus up to :attr:`ImageRowDetector.center_degree` − 1 such terms (:class:`_Center`: with
``x = (v_ref − v)/scale`` and ``m = s/s_ref``, the terms ``x²/m`` and ``x³/m²``, which span the same functions as
``1/s`` and ``1/s²`` with the straight ones), and ``v_h`` is the spacing line's horizon (step 3): the curve and
the spacing share it. With ``q = 0`` (no horizon, a top-down view) the terms become the polynomial ``x², x³``:
the ground seen without perspective. Which model, straight or curved, is chosen by an information criterion on
the bands' row phases (:meth:`ImageRowDetector._criterion`, BIC by default), not by a flag: a curvature term
has to earn its parameter. :attr:`ImageRows.curve_terms` says which model it was, and
:meth:`ImageRows.ground_curvature_per_spacing` turns ``γ`` back into ``κ`` given the focal length.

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
   choice, so a band full of weeds cannot pick its own period. Then each band's own period is read off near that
   line (the peak of its Fourier magnitude within ± :attr:`ImageRowDetector.spacing_refine`, too narrow to reach
   a harmonic) and ``d(v)`` is their robust weighted fit of degree ``spacing_degree`` (:meth:`_measure_spacing`).
4. **Straight centre row.** With ``d(v)`` fixed, each band's Fourier phase says where the rows are modulo
   ``d(v)``. A Hough-like search over the slope and the bottom position of a straight ``c(v)`` maximises the
   bands' phase agreement ``Σ w_b cos(2π (c(v_b) − φ_b) / d_b)``.
5. **Curves.** Each band's phase is unwrapped to the comb tooth nearest the current ``c(v)``, bands further than
   ``inlier_frac·d`` are dropped, and ``c(v)`` is refitted: the straight model, then with one and with two
   curvature terms, each started from the one before. A curved model is first grown from the bottom up
   (:meth:`ImageRowDetector._grow`): the lower half of the bands seeds it and each band above is wrapped to the
   tooth its fit below predicts — a row bending away towards the horizon is followed instead of being wrapped
   onto a neighbour's tooth. The criterion picks one of the three. Finally ``c(v)`` (its terms fixed) and ``d(v)``
   are polished together (:func:`_refine_joint`, or :func:`_polish_newton` when tracking); the polish is kept only
   if its rows sit on more vegetation (comb contrast) than the unpolished ones.

Above the highest band that supported the fit, ``c(v)`` and ``d(v)`` continue along their tangents (a polynomial
extrapolates badly, and the curvature terms grow without bound towards the horizon); above the horizon (``d < min_spacing_px``) there are no rows and ``u`` is NaN. Row 0 is the
row nearest the image centre at the bottom of the image.

Confidence, in ``[0, 1]``: the Michelson contrast ``(rows − gaps) / (rows + gaps)`` of the band profiles sampled
on the fitted rows, clipped at 0, summed over the bands that agree with the fit and divided by the number of bands
that hold vegetation. Bare gaps between clean rows, found all the way up, give ≈ 1; weeds everywhere or no rows,
≈ 0. :meth:`ImageRowDetector.__call__` returns ``None`` when no band shows rows at all (no silent guessing).

**Tracking (video).** The detector object remembers its last fit. On the next image of the same size it does not
search the whole image again (steps 2–4 cost most of the time: a Fourier grid over ~240 periods, a spacing-line
search over ~10 000 lines and a Hough search over ~20 000 centre rows): step 3 runs on the periods within
:attr:`ImageRowDetector.track_spacing_window` of the previous ``d(v)`` only, step 4 is replaced by the previous
``c(v)``, onto which step 5 re-wraps the bands' phases (and the criterion lets the model gain or lose one
curvature term from frame to frame; step 3's per-band periods are skipped), and the polish is a few damped Newton steps
(:func:`_polish_newton`, with the exact Hessian) instead of BFGS. Consecutive video frames differ by a few
pixels, well inside these windows and the basin of the polish, so this lands where the full search would — and
never on the far harmonics the full search sometimes jumps to on a weedy frame. It is checked, not trusted: the
image is searched afresh (*re-acquisition*) when the tracked fit loses its rows — its confidence falls below
:attr:`ImageRowDetector.track_min_ratio` of the recent confidence, too few bands agree with it, its spacing
jumps, or a comb of twice its spacing fits better (it slid onto the harmonic ``d/2``). A single image (CRBD) is
fitted with ``warm_start=False``: the full search, exactly as without tracking, whatever came before. A
re-acquisition is the same full search, polished by Newton steps from the comb fit rather than by BFGS
(:attr:`ImageRowDetector.reacquire_polish`): the same objective, a fifth of the time.

All coordinates are image pixels in the frame of :mod:`cropline.detect.base`: ``u`` right, ``v`` down, origin at
the top-left corner of the top-left pixel; a value for image row ``v`` (0-based) is taken at ``v + 0.5``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.lib.stride_tricks import as_strided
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
        curve_terms: curvature terms of the model the information criterion chose: 0 straight rows, 1 a ground
            parabola (one curvature shared by all rows), 2 a curvature that changes with the distance.
        bend_px2: shape ``(H,)`` float64: ``∂²g/∂w²`` of the rows' ground curve as the image shows it (input
            pixels²), with ``w = 1/(v − v_h)`` (``v_h`` the model's horizon) and ``g = (u − u_0)·w``: 0 for straight
            rows; NaN where undefined (no horizon, above it). See :meth:`ground_curvature_per_spacing`.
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
    curve_terms: int = 0
    bend_px2: np.ndarray | None = None

    def ground_curvature_per_spacing(self, v: int, focal_px: float) -> float:
        """Curvature ``∂²X/∂Y²`` of the rows on the ground at image row ``v``, in units of 1/row spacing (divide by
        the spacing in metres for 1/m; positive: the rows bend to the right ahead), for a pinhole camera without
        roll of focal length ``focal_px`` (pixels) and principal point at the image centre.

        Flat ground seen by such a camera: ``u − u_0 = X·(v − v_h)·cos θ / h`` and ``Y = A/(v − v_h) + B``, so
        ``X = g(w)/κ`` with ``g`` and ``w`` as in :attr:`bend_px2`, ``κ = cos θ / h = d'(v) / D`` (the spacing's
        slope over the ground spacing ``D``) and ``A = f/(κ cos θ)``: ``∂²X/∂Y² = g''(w)·d'·cos²θ / (D·f²)``. The
        pitch ``θ`` comes from the horizon, ``tan θ = (H/2 − v_h)/f``. NaN without a horizon or above it, 0 for
        straight rows.
        """
        height = len(self.center_u_px)
        if self.bend_px2 is None or not 0 <= v < height or not math.isfinite(self.horizon_v_px) or focal_px <= 0:
            return math.nan
        bend = float(self.bend_px2[v])
        d = self.spacing_px
        lo, hi = max(v - 2, 0), min(v + 2, height - 1)
        if not (math.isfinite(bend) and np.isfinite(d[lo]) and np.isfinite(d[hi]) and hi > lo):
            return math.nan
        slope = float(d[hi] - d[lo]) / (hi - lo)
        tan_pitch = (height / 2 - self.horizon_v_px) / focal_px
        return bend * slope / (focal_px * focal_px * (1.0 + tan_pitch * tan_pitch))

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


@dataclass
class _Bands:
    """One image reduced to band profiles (work pixels), the input of both the cold fit and the tracked one."""

    height: int
    width: int
    band: int
    v_band: np.ndarray  # (B,) band centres, bottom band first
    mass: np.ndarray  # (B,) mean vegetation per band
    smooth: np.ndarray  # (B, w) profiles smoothed for comb sampling
    centred: np.ndarray  # (B, w) mean-free, Hann-windowed profiles for the Fourier phases and the polish
    u: np.ndarray  # (w,) pixel centres
    periods: np.ndarray  # (P,) candidate spacings


@dataclass
class _Grid:
    """What depends only on the work image size: band layout, window, period grid and its Fourier basis.

    Built once per image size (a video keeps one size), instead of a (w, P) complex exponential every frame.
    """

    band: int
    bottoms: np.ndarray
    v_band: np.ndarray
    window: np.ndarray
    u: np.ndarray
    periods: np.ndarray
    rows32: np.ndarray  # (P, 2, w) float32 [cos, sin](2π u / period): the full search's products, and a few
    # periods per band gathered when tracking


class _TrackState:
    """The detector's memory between calls: the last fit (work pixels) and the size it was made at, a running
    confidence to judge the next tracked fit against, the size-dependent grids, and how the last call went."""

    def __init__(self) -> None:
        self.fit: _Fit | None = None
        self.shape: tuple[int, int] | None = None
        self.confidence: float = 0.0
        self.grids: dict[tuple[int, int], _Grid] = {}
        self.last_path: str | None = None

    def forget(self) -> None:
        self.fit, self.shape, self.confidence = None, None, 0.0


@dataclass(frozen=True)
class ImageRowDetector:
    """Finds perspective crop rows in a vegetation mask; see the module docstring for the method.

    The object is stateful when ``track`` is on: it keeps its last fit to warm-start the next image of the same
    size (a video). Use one detector per video; :meth:`reset` (or ``warm_start=False``) for unrelated images.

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
        center_degree: the richest model of ``c(v)`` (see the module docstring): 1 straight rows only; 2 also
            rows with one shared ground curvature; 3 (default) also a curvature that changes with the distance.
            The information criterion chooses among them, per image (and per frame when tracking).
        curve_penalty: the criterion's price of a parameter, in units of BIC's ``log N`` (``N`` bands): 1 is
            BIC; more keeps straight rows straight more often, less follows curves more readily.
        phase_noise_floor: the bands' row phases are taken to be no better than this (in row spacings) when the
            criterion weighs a residual: on clean synthetic rows a curvature term would otherwise "explain"
            residuals far below what a real image can resolve.
        spacing_refine: each band's own period is looked for within ± this fraction of the spacing line (step 3;
            0 keeps the line).
        grow_seed: the fraction of the bands with rows, from the bottom, that seeds a curved model before it is
            grown upwards band by band (1: no growing).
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
        track: warm-start each call from the previous call's fit when the image size is the same (video).
        track_iterations: at most this many damped Newton steps polish a tracked fit, starting from the previous
            frame's (see :func:`_polish_newton`).
        track_min_ratio: a tracked fit whose confidence is below this fraction of the running confidence (an
            average over the recent frames) has lost its rows: the image is searched afresh.
        track_min_bands: a tracked fit needs at least this fraction of the bands that supported the previous fit.
        track_max_spacing_change: a tracked fit whose spacing moved by more than this fraction in one frame (median
            over the observed rows) is not trusted: the image is searched afresh.
        track_spacing_window: a tracked frame searches row spacings within ± this fraction of the previous ones.
        reacquire_polish: the polish of a *re-acquisition* (the full search of a video frame whose tracked fit was
            rejected): ``"newton"`` (default: :func:`_polish_newton` from the comb fit, at most
            ``reacquire_iterations`` steps) or ``"bfgs"`` (as a single image). With the sparse box centres of a
            YOLO model the real maize video re-acquires on ~50 of 274 frames, and BFGS took 17 of a
            re-acquisition's 42 ms; Newton steps with the exact Hessian maximise the same objective in ~3 ms. A
            single image (CRBD, the first frame) keeps BFGS.
        reacquire_iterations: at most this many Newton steps for a re-acquisition's polish.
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
    track: bool = True
    track_iterations: int = 3
    track_min_ratio: float = 0.6
    track_min_bands: float = 0.6
    track_max_spacing_change: float = 0.15
    track_spacing_window: float = 0.08
    curve_penalty: float = 1.0
    phase_noise_floor: float = 0.02
    spacing_refine: float = 0.1
    grow_seed: float = 0.5
    reacquire_polish: str = "newton"
    reacquire_iterations: int = 20
    _state: _TrackState = field(default_factory=_TrackState, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.reacquire_polish not in ("newton", "bfgs"):
            raise InputError(f"reacquire_polish must be 'newton' or 'bfgs', got {self.reacquire_polish!r}",
                             field="reacquire_polish")
        if self.center_degree not in (1, 2, 3):
            raise InputError(f"center_degree must be 1, 2 or 3, got {self.center_degree}", field="center_degree")
        if not 0 < self.min_period_frac < self.max_period_frac <= 1:
            raise InputError("need 0 < min_period_frac < max_period_frac <= 1", field="min_period_frac")
        if self.work_width_px < 32:
            raise InputError(f"work_width_px must be at least 32, got {self.work_width_px}", field="work_width_px")

    def __call__(self, vegetation: np.ndarray, *, warm_start: bool | None = None) -> ImageRows | None:
        """Rows in a vegetation mask: bool ``(H, W)`` or float weights ``(H, W)`` in ``[0, 1]``.

        ``warm_start``: start from the previous call's fit (``None``: as :attr:`track` says). ``False`` fits
        this image on its own, as if it were the first, and leaves the remembered fit alone — for single images.
        Returns ``None`` when no band of the image shows periodic rows.
        """
        weights = np.asarray(vegetation)
        if weights.ndim != 2 or min(weights.shape) < 8:
            raise InputError(f"expected a 2-D vegetation mask of at least 8×8, got shape {weights.shape}",
                             field="vegetation")
        return self._fit_work(weights, weights.shape, warm_start)

    def from_points(self, points_uv_px: np.ndarray, image_size_wh: tuple[int, int], *,
                    weights: np.ndarray | None = None, radius_px: float | None = None,
                    warm_start: bool | None = None) -> ImageRows | None:
        """Rows through plant points (e.g. detection centres), by drawing them as discs and running the mask
        method. ``points_uv_px`` shape ``(N, 2)``; ``weights`` shape ``(N,)`` (e.g. confidences), default 1;
        ``radius_px`` defaults to 1 % of the image width; ``warm_start`` as in :meth:`__call__`.

        The discs are drawn straight onto the reduced ("work") image the mask method would make, at sub-pixel
        centres with anti-aliased edges (what the area reduction of full-size discs gives, to the edge pixels'
        rounding; the band profiles agree within ~3 %), so no full-size canvas is drawn and reduced: 0.25 instead
        of 1.0 ms at 856×480. An image no larger than the work size gets the full-size discs, as before."""
        width, height = int(image_size_wh[0]), int(image_size_wh[1])
        if min(width, height) < 8:
            raise InputError(f"expected an image of at least 8×8, got {width}×{height}", field="image_size_wh")
        pts = np.asarray(points_uv_px, dtype=np.float64).reshape(-1, 2)
        w = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
        if len(w) != len(pts):
            raise ValueError(f"from_points: {len(pts)} points but {len(w)} weights")
        # a disc wider than the image covers it all the same
        radius = int(np.clip(round(radius_px if radius_px is not None else 0.01 * width), 1, max(width, height)))
        work_h, work_w = self._work_shape(height, width)
        ok = np.isfinite(pts).all(axis=1) & np.isfinite(w)
        pts = np.clip(pts[ok], -(1 << 20), 1 << 20)  # far off the image: drawn nowhere, in OpenCV's int range
        if (work_h, work_w) == (height, width):  # no reduction: the discs themselves
            canvas = np.zeros((height, width), np.float32)
            for (u, v), wt in zip(pts.astype(np.int64).tolist(), np.clip(w[ok], 0, 1).tolist(), strict=True):
                cv2.circle(canvas, (u, v), radius, wt, -1)
            return self._fit_work(canvas, (height, width), warm_start)
        sx, sy = work_w / width, work_h / height
        canvas = np.zeros((work_h, work_w), np.uint8)
        frac = 1 << _SUBPIXEL_BITS
        # the disc centre of input pixel (u, v) (cv2.circle's integer centre there) in work pixels, fixed point
        centres = np.rint(((np.floor(pts) + 0.5) * (sx, sy) - 0.5) * frac).astype(np.int64)
        r_work = _work_disc_radius(radius, round(math.sqrt(sx * sy), 6))
        colours = np.rint(np.clip(w[ok], 0, 1) * 255).astype(np.int64)
        for (cu, cv), colour in zip(centres.tolist(), colours.tolist(), strict=True):
            cv2.circle(canvas, (cu, cv), r_work, colour, -1, cv2.LINE_AA, _SUBPIXEL_BITS)
        return self._fit_work(canvas.astype(np.float32) * np.float32(1 / 255), (height, width), warm_start)

    def _work_shape(self, height: int, width: int) -> tuple[int, int]:
        """The reduced size ``(h, w)`` an image of ``height × width`` is fitted at (:attr:`work_width_px`)."""
        scale = min(1.0, self.work_width_px / width)
        return (height, width) if scale >= 1.0 else (max(8, round(height * scale)), max(32, round(width * scale)))

    def _fit_work(self, weights: np.ndarray, image_hw: tuple[int, int], warm_start: bool | None
                  ) -> ImageRows | None:
        """The method on ``weights`` (the mask at the image's size ``image_hw``, or already at the work size),
        results in image pixels."""
        height, width = image_hw
        work_shape = self._work_shape(height, width)
        sx, sy = work_shape[1] / width, work_shape[0] / height  # input px → work px
        b = self._bands(weights, work_shape)
        warm = self.track if warm_start is None else warm_start
        fit = self._fit_tracked(b, (height, width)) if warm else self._fit_cold(b)
        if fit is None:
            return None
        return _to_image_rows(fit, width, height, sx, sy, self.min_spacing_px)

    def reset(self) -> None:
        """Forget the remembered fit: the next call searches the whole image (e.g. a new video)."""
        self._state.forget()

    @property
    def last_path(self) -> str | None:
        """How the last call was answered: ``"cold"`` (full search, no usable previous fit), ``"warm"`` (tracked
        from the previous fit), ``"reacquired"`` (the tracked fit was rejected and the image searched afresh),
        or ``None`` before the first call."""
        return self._state.last_path

    # -- the method ------------------------------------------------------------------------------------------

    def _grid(self, h: int, w: int) -> _Grid:
        """The size-dependent constants of :meth:`_bands` and the period search, cached per work size."""
        key = (h, w)
        grid = self._state.grids.get(key)
        if grid is None:
            band = max(2, round(h * self.band_frac))
            n_bands = h // band
            bottoms = h - band * np.arange(n_bands)  # band b covers rows [bottom - band, bottom)
            periods = np.exp(np.arange(np.log(self.min_period_frac * w), np.log(self.max_period_frac * w),
                                       np.log1p(self.period_step)))
            periods = periods[periods >= 2.0]
            u = np.arange(w) + 0.5
            arg = 2 * np.pi * u[:, None] / periods[None, :]
            cos, sin = np.cos(arg), np.sin(arg)
            grid = _Grid(band, bottoms, bottoms - band / 2.0, np.hanning(w), u, periods,
                         np.ascontiguousarray(np.stack([cos.T, sin.T], axis=1), dtype=np.float32))
            if len(self._state.grids) >= 4:  # a folder of odd-sized images must not grow it without bound
                self._state.grids.pop(next(iter(self._state.grids)))
            self._state.grids[key] = grid
        return grid

    def _bands(self, weights: np.ndarray, work_shape: tuple[int, int]) -> _Bands:
        """Band profiles (step 1) of the image reduced to ``work_shape``, smoothed for the comb and windowed for
        the phases. ``weights``: the mask at its own size."""
        h, w = work_shape
        g = self._grid(h, w)
        n_bands = len(g.bottoms)
        if weights.shape == work_shape:
            # bands are consecutive blocks of rows from the bottom: one reshape instead of a mean per band
            stacked = weights[h - g.band * n_bands:].astype(np.float32).reshape(n_bands, g.band, w)[::-1]
            profiles = stacked.mean(axis=1, dtype=np.float64)  # (B, w), bottom band first
        else:
            profiles = _area_band_profiles(weights, h, w, g.band, n_bands)
        mass = profiles.mean(axis=1)
        smooth = gaussian_filter1d(profiles, self.smooth_px, axis=1, mode="nearest") if self.smooth_px else profiles
        centred = (profiles - mass[:, None]) * g.window[None, :]
        return _Bands(h, w, g.band, g.v_band, mass, smooth, centred, g.u, g.periods)

    def _fit_cold(self, b: _Bands, polish: str = "bfgs") -> _Fit | None:
        """The full search of one image (steps 2–5 and the polish: ``"bfgs"`` or ``"newton"``), independent of any
        earlier call."""
        h, w = b.height, b.width
        v_band, periods, centred, smooth = b.v_band, b.periods, b.centred, b.smooth
        active = b.mass >= self.min_band_vegetation
        if not active.any():
            return None
        g = self._grid(h, w)
        # (B, P) through the cached float32 [cos, sin] rows: einsum's own loop, no BLAS (see _matmul), 0.4× the
        # time of two float64 products; the phases carry ~3e-7 relative rounding, far below what the fit resolves
        # Only the bands with vegetation are scored (the others score 0): a quarter fewer on the real video.
        grid = np.einsum("bw,pkw->bpk", centred[active].astype(np.float32), g.rows32).astype(np.float64)
        grid_re, grid_im = grid[..., 0], -grid[..., 1]
        phase_grid = np.mod(-np.arctan2(grid_im, grid_re) / (2 * np.pi) * periods[None, :], periods[None, :])
        diff, _, teeth = _comb_contrast(smooth[active], phase_grid, np.broadcast_to(periods, phase_grid.shape))
        score = np.zeros((len(active), len(periods)))
        score[active] = diff * np.sqrt(teeth)  # a contrast over n teeth is √n-fold better evidence, as a t-score
        spacing = self._fit_spacing(score, periods, v_band, active, h)
        if spacing is None:
            return None
        # the curvature terms share the spacing line's horizon: m(v) = d(v) / d(h) on the line
        q = float(spacing[0] / np.polyval(spacing, h))
        if self.spacing_refine > 0:
            spacing = self._measure_spacing(b, spacing, active)
        d_band = np.polyval(spacing, v_band)
        prior = self._band_phases(b, d_band, active)
        if prior is None:
            return None
        active, d_band, coeff, phase, weight = prior
        slope, intercept = self._fit_straight(coeff, d_band, v_band, weight, w)
        straight = _Center.line(slope, intercept, q, float(h), float(h))
        center, inliers = self._refine_center(straight, phase, d_band, v_band, weight, w)
        return self._finish(b, center, spacing, inliers & (weight > 0), active, polish=polish)

    def _measure_spacing(self, b: _Bands, line: np.ndarray, active: np.ndarray) -> np.ndarray:
        """``d(v)`` from each band's own period (step 3b): the peak of the band's Fourier magnitude within
        ± :attr:`spacing_refine` of the spacing line ``line`` (a phase-free measure, so it needs no centre row yet,
        and too narrow a window to reach a harmonic), fitted by a polynomial of degree :attr:`spacing_degree` in
        ``v``, weighted by the peak magnitude, bands more than 3 robust standard deviations off dropped. Returns
        ``np.polyval`` coefficients, or ``line`` when too few bands answer or the fit leaves the window."""
        degree = self.spacing_degree
        d_line = np.polyval(line, b.v_band)
        ok = active & (d_line >= b.periods[0])
        if ok.sum() <= degree + 2:
            return line
        steps = 21
        scan = np.linspace(1 - self.spacing_refine, 1 + self.spacing_refine, steps)
        d_scan = d_line[ok, None] * scan[None, :]  # (B, S)
        theta = (2 * np.pi * b.u[None, None, :] / d_scan[..., None]).astype(np.float32)
        prof = b.centred[ok].astype(np.float32)
        re = np.einsum("bsw,bw->bs", np.cos(theta), prof)
        im = np.einsum("bsw,bw->bs", np.sin(theta), prof)
        mag = np.hypot(re, im).astype(np.float64)
        peak = np.argmax(mag, axis=1)
        inner = (peak > 0) & (peak < steps - 1)  # a peak on the window's edge is no peak
        i = np.clip(peak, 1, steps - 2)
        rows = np.arange(len(i))
        y0, y1, y2 = mag[rows, i - 1], mag[rows, i], mag[rows, i + 1]
        curv = y0 - 2 * y1 + y2
        # the vertex of the parabola through the peak and its neighbours
        frac = np.where(curv < 0, 0.5 * (y0 - y2) / np.where(curv < 0, curv, -1.0), 0.0)
        d_meas = d_line[ok] * (scan[i] + np.clip(frac, -1.0, 1.0) * (scan[1] - scan[0]))
        v = b.v_band[ok]
        keep = inner.copy()
        coef = line
        for _ in range(4):
            if keep.sum() <= degree + 1:
                return line
            coef = np.polyfit(v[keep], d_meas[keep], degree, w=np.sqrt(y1[keep]) / d_meas[keep])
            r = d_meas / np.polyval(coef, v) - 1.0
            sigma = 1.4826 * float(np.median(np.abs(r[keep]))) + 1e-6
            new = inner & (np.abs(r) < 3 * sigma)
            if np.array_equal(new, keep):
                break
            keep = new
        # where it was measured, the fit stays near the measurements' window around the line
        if np.max(np.abs(np.polyval(coef, v[keep]) / d_line[ok][keep] - 1.0)) > 2 * self.spacing_refine:
            return line
        return coef

    def _band_phases(self, b: _Bands, d_band: np.ndarray, active: np.ndarray, *, fast: bool = False
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Each band's row phase at the spacing ``d_band`` and its weight (comb contrast × √teeth);
        returns ``(active, d_band, coeff, phase, weight)`` or ``None`` when no band shows rows. ``fast``: see
        :func:`_fourier`."""
        resolved = d_band >= b.periods[0]  # above that the rows are closer than the finest comb (or past the horizon)
        active = active & resolved
        d_band = np.maximum(d_band, b.periods[0])
        coeff = _fourier(b.centred, b.u, d_band, fast=fast)
        phase = np.mod(-np.angle(coeff) / (2 * np.pi) * d_band, d_band)
        band_diff, _, teeth = (x[:, 0] for x in _comb_contrast(b.smooth, phase[:, None], d_band[:, None]))
        weight = np.where(active, np.clip(band_diff * np.sqrt(teeth), 0.0, None), 0.0)
        if not (weight > 0).any():
            return None
        return active, d_band, coeff, phase, weight

    def _finish(self, b: _Bands, center: _Center, spacing: np.ndarray, used: np.ndarray,
                active: np.ndarray, *, polish: str, polish_from: tuple[_Center, np.ndarray] | None = None
                ) -> _Fit | None:
        """Polish (``"bfgs"``: :func:`_refine_joint`; ``"newton"``: :func:`_polish_newton`), number the rows and
        score the fit. ``coeffs``, ``spacing``: ``c(v)``, ``d(v)`` as ``np.polyval`` coefficients (work px);
        ``used``: the bands that agree with ``c(v)``. ``polish_from``: start the polish from this ``(c, d)``
        instead (tracking: the previous frame's polished fit, a Newton step or two from this frame's optimum, where
        the comb fit with its grid-quantised spacing line is several); the polish check still compares with the
        comb fit."""
        if not used.any():
            return None
        v_band, smooth, h, w = b.v_band, b.smooth, b.height, b.width
        top = float(v_band[used].min() - b.band / 2)
        bottom = float(v_band[used].max() + b.band / 2)
        domain = (top, bottom)
        spacing_poly = np.asarray(spacing, dtype=np.float64)
        models = [(center, spacing_poly)]
        if self.refine_joint:
            if polish == "bfgs":
                models.append(_refine_joint(b.centred, b.u, v_band, active, center, spacing_poly, domain,
                                            self.spacing_degree, self.polish_iterations))
            else:
                c0, d0 = (center, spacing_poly) if polish_from is None else polish_from
                models.append(_polish_newton(b.centred, b.u, v_band, active, c0, d0, domain,
                                             self.spacing_degree,
                                             self.track_iterations if polish_from is not None
                                             else self.reacquire_iterations))
        # every comb the decisions below need, in one call: per model its own rows, and the two combs of twice its
        # spacing (one on each half of its rows) for the harmonic check of a tracked fit
        v_used = v_band[used]
        phases, periods, valid = [], [], []
        v_span = np.linspace(top, bottom, 17)
        away = [_runs_away(c_m(v_span), w) for c_m, _ in models]
        for (c_m, d_m), off in zip(models, away, strict=True):
            c_b, d_b = c_m(v_used), np.polyval(d_m, v_used)
            valid.append(bool(np.all(d_b > 1.0)) and not off)
            d_b = np.maximum(d_b, 1.0)
            phases += [np.mod(c_b, d_b), np.mod(c_b, 2 * d_b), np.mod(c_b + d_b, 2 * d_b)]
            periods += [d_b, 2 * d_b, 2 * d_b]
        diff, michelson, _ = _comb_contrast(smooth[used], np.stack(phases, axis=1), np.stack(periods, axis=1))
        contrast = diff.sum(axis=0)
        pick = 0
        # keep the polish only if its rows sit on more vegetation than before (comb contrast, rows − gaps): a cosine
        # fit can trade the rows' alignment for a better match of a weedy band; a collapsed spacing scores −inf
        if len(models) > 1:
            score = [float(contrast[3 * i]) if valid[i] else -np.inf for i in range(2)]
            if not self.polish_check or score[1] >= score[0]:
                pick = 1
        center, spacing_poly = models[pick]
        if away[pick]:
            return None
        # row 0 is the one nearest the image centre at the bottom
        shift = int(np.round((w / 2 - float(center(float(h)))) / np.polyval(spacing_poly, h)))
        d_used = np.polyval(spacing_poly, v_used)
        if np.any(d_used <= 0):
            return None
        # confidence: the Michelson contrast of the profiles sampled on the fitted rows themselves (the shift by
        # whole spacings leaves their phases alone)
        confidence = float(np.sum(np.clip(michelson[:, 3 * pick], 0, 1)) / int(active.sum()))
        # on the harmonic d/2 of the true spacing the comb of 2·d has about twice the contrast of the fit's own
        # (its teeth on every row, not on every other); on the true spacing about none. Weedy frames bring the
        # two within a few tens of per cent of each other now and then, hence the margin.
        own, twice = float(contrast[3 * pick]), float(max(contrast[3 * pick + 1], contrast[3 * pick + 2]))
        return _Fit(center, spacing_poly, (top, bottom), float(np.clip(confidence, 0.0, 1.0)), int(used.sum()),
                    own > 0 and twice < _HARMONIC_MARGIN * own, shift)

    def _fit_tracked(self, b: _Bands, image_shape: tuple[int, int]) -> _Fit | None:
        """Warm-started fit of the next video frame, falling back to the full search (and remembering the result).

        The warm path (:meth:`_fit_warm`) searches only near the previous fit; :meth:`_tracked_fit_ok` decides
        whether to trust it, else the full search runs. Only a fit made on an image of the same size
        (``image_shape``) is a start: another size is another video.
        """
        state = self._state
        prev = state.fit if state.shape == image_shape else None
        fit = None
        if prev is not None:
            fit = self._fit_warm(b, prev)
            if fit is not None and not self._tracked_fit_ok(fit, prev):
                fit = None
            state.last_path = "warm" if fit is not None else "reacquired"
        else:
            state.last_path = "cold"
        if fit is None:
            fit = self._fit_cold(b, "bfgs" if prev is None else self.reacquire_polish)
            state.confidence = fit.confidence if fit is not None else 0.0
        else:
            # a slow average: a fit that drifts off its rows loses confidence faster than this follows
            state.confidence = 0.8 * state.confidence + 0.2 * fit.confidence
        state.fit, state.shape = (fit, image_shape) if fit is not None else (None, None)
        return fit

    def _fit_warm(self, b: _Bands, prev: _Fit) -> _Fit | None:
        """Steps 2–5 and the polish near the previous frame's ``c(v)`` and ``d(v)`` (work pixels): band scores
        and the spacing line within :attr:`track_spacing_window` of the previous spacing, the phases re-wrapped
        onto the previous centre row instead of a Hough search, a Newton polish (:attr:`track_iterations`)."""
        active = b.mass >= self.min_band_vegetation
        if not active.any():
            return None
        prev_d = prev.spacing
        score = self._local_scores(b, np.polyval(prev_d, b.v_band), active)
        spacing = self._fit_spacing(score, b.periods, b.v_band, active, b.height, near=prev_d)
        if spacing is None:
            return None
        prior = self._band_phases(b, np.polyval(spacing, b.v_band), active, fast=True)
        if prior is None:
            return None
        active, d_band, _, phase, weight = prior
        # the model may gain or lose a term from one frame to the next, as the criterion says (a curve coming up)
        n_prev = prev.center.terms
        candidates = tuple(n for n in (n_prev - 1, n_prev, n_prev + 1) if 2 <= n <= self.center_degree + 1)
        center, inliers = self._refine_center(prev.center, phase, d_band, b.v_band, weight, b.width,
                                              terms=candidates)
        # the polish starts from the previous frame's rows: with a new term at 0 when the model grew (the same rows);
        # from this frame's refit when it lost one
        if center.terms >= n_prev:
            start = prev.center.with_coef(np.concatenate([prev.center.coef, np.zeros(center.terms - n_prev)]))
        else:
            start = center
        return self._finish(b, center, spacing, inliers & (weight > 0), active, polish="newton",
                            polish_from=(start, prev.spacing))

    def _local_scores(self, b: _Bands, d_prev: np.ndarray, active: np.ndarray) -> np.ndarray:
        """The band scores of step 2, shape ``(B, P)``, but only at the periods within
        :attr:`track_spacing_window` of each band's previous spacing ``d_prev`` (0 elsewhere): the Fourier phases
        there from the cached basis columns, then the comb contrast × √teeth."""
        g = self._grid(b.height, b.width)
        periods = b.periods
        step = float(np.log(periods[1] / periods[0])) if len(periods) > 1 else 1.0
        n = max(1, int(np.ceil(np.log1p(self.track_spacing_window) / step)))
        centre = np.round((np.log(np.maximum(d_prev, periods[0])) - np.log(periods[0])) / step).astype(np.int64)
        lo = np.clip(centre - n, 0, max(0, len(periods) - (2 * n + 1)))  # each band's window of 2n + 1 periods
        idx = np.minimum(lo[:, None] + np.arange(2 * n + 1)[None, :], len(periods) - 1)  # (B, J)
        # one gather of the float32 [cos, sin] rows (0.5 MB) and one product; the phases need no more precision
        coeff = np.einsum("bjkw,bw->bjk", g.rows32[idx], b.centred.astype(np.float32)).astype(np.float64)
        re, im = coeff[..., 0], -coeff[..., 1]
        d = periods[idx]
        phase = np.mod(-np.arctan2(im, re) / (2 * np.pi) * d, d)
        diff, _, teeth = _comb_contrast(b.smooth, phase, d)
        score = np.zeros((len(d_prev), len(periods)))
        rows = np.broadcast_to(np.arange(len(d_prev))[:, None], idx.shape)
        score[rows, idx] = np.where(active[:, None], diff * np.sqrt(teeth), 0.0)
        return score

    def _tracked_fit_ok(self, fit: _Fit, prev: _Fit) -> bool:
        """Whether a warm-started fit still sits on the rows; otherwise the image is searched afresh.

        Lost rows show as a confidence well below the running one, or as fewer bands agreeing with the fit; a
        jump (a cut, a bump, a turn) as a spacing that moved too far for one frame. The polish is local and
        cannot tell a period from its harmonic ``d/2``: there a comb of twice the spacing (on either half of the
        rows) has more contrast than the fit's own, so that is checked too.
        """
        if fit.confidence < self.track_min_ratio * self._state.confidence:
            return False
        if fit.bands < self.track_min_bands * prev.bands:
            return False
        # the spacing change over the observed rows (median: the ends of a polynomial are the least certain)
        v = np.linspace(fit.observed_v[0], fit.observed_v[1], 9)
        d_new, d_old = np.polyval(fit.spacing, v), np.polyval(prev.spacing, v)
        if not (np.all(d_old > 0) and np.median(np.abs(d_new / d_old - 1.0)) <= self.track_max_spacing_change):
            return False
        return fit.not_harmonic

    def _fit_spacing(self, score: np.ndarray, periods: np.ndarray, v_band: np.ndarray,
                     active: np.ndarray, height: int, near: np.ndarray | None = None) -> np.ndarray | None:
        """``d(v)`` as ``np.polyval`` coefficients (work px): the line maximising the summed band scores.

        The line is ``d(v) = d_b · (1 − q·(v_b − v))`` with ``d_b`` the spacing in the lowest active band ``v_b``
        and ``q = 1 / (v_b − horizon)``, searched over the period grid × a grid of ``q`` from "wider at the top
        by ``max_spacing_growth``" through parallel (``q = 0``) to a horizon ``min_horizon_gap_frac`` of the
        image above ``v_b``. Bands above the horizon, or where the spacing leaves the period grid, add nothing.

        ``near`` (tracking): the previous frame's ``d(v)`` as ``np.polyval`` coefficients; then only lines whose
        band spacings stay within :attr:`track_spacing_window` of it are searched (one fine grid, no coarse one).
        """
        v_lo = float(v_band[active].max())
        dv = v_lo - v_band[active]  # (B,) ≥ 0
        s_act = score[active]  # (B, P)
        log_p0 = float(np.log(periods[0]))
        step = float(np.log(periods[1] / periods[0])) if len(periods) > 1 else 1.0

        n_p, n_b = len(periods), len(dv)
        # each band's interpolation pairs (s[i], s[i + 1]), i = 0 … n_p − 2, between zeros: a line position
        # outside the grid then reads 0 without a mask; ``pad`` is wider than any index that can land outside
        pad = n_p + 1
        width = 2 * pad + n_p
        pairs = np.zeros((n_b, 2, width))
        pairs[:, 0, pad:pad + n_p - 1], pairs[:, 1, pad:pad + n_p - 1] = s_act[:, :-1], s_act[:, 1:]

        def total(j: np.ndarray, q: np.ndarray) -> np.ndarray:
            """Summed band scores ``(len(j), len(q))`` of the lines ``d_b = periods[j]``, horizon ``q``,
            interpolated between grid periods. ``d_b`` is a grid period, so a line's position on the log-period
            grid is ``j + log(1 − q·dv) / step``: the logarithm and the interpolation weights depend on ``q`` and
            the band only, and so does each band's offset into the padded pairs (an above-horizon band's points
            at the left padding). ``j`` is an arithmetic progression, so for one ``(q, band)`` the values at every
            ``j`` are one strided window of that band's pairs: a gather of whole windows and one batched product
            with the weights, instead of a gather per point (2.3× faster for the full search's grid, the same sums
            to rounding; a tracked frame's small grid keeps the gather per point, which is faster there)."""
            shrink = 1.0 - q[:, None] * dv[None, :]  # (Q, B)
            ok = shrink > 0
            lag = np.log(np.where(ok, shrink, 1.0)) / step
            whole = np.floor(lag)
            f = lag - whole
            shift = np.where(ok, np.clip(whole, -pad, pad), -pad).astype(np.int64) + pad  # in [0, 2·pad]
            j0, n_j = int(j[0]), len(j)
            if n_j * len(q) <= _SMALL_SPACING_GRID:
                # a tracked frame's few lines: one gather per point costs less than setting up the windows
                at = j[:, None, None] + (shift + np.arange(n_b) * (2 * width))[None]  # (J, Q, B) into the flat pairs
                flat = pairs.reshape(-1)
                value = flat.take(at)
                value *= (1.0 - f)[None]
                high = flat.take(at + width)
                high *= f[None]
                value += high
                return value.sum(axis=2)
            stride = int(j[1] - j[0]) if n_j > 1 else 1
            # windows[b, s, k, i] = pairs[b, k, j0 + s + i·stride]; the last index read, j0 + 2·pad +
            # (n_j − 1)·stride ≤ 2·pad + n_p − 1, stays inside the padded row
            sb, sk, su = pairs.strides
            n_start = width - j0 - (n_j - 1) * stride
            windows = as_strided(pairs[:, :, j0:], shape=(n_b, n_start, 2, n_j), strides=(sb, su, sk, su * stride),
                                 writeable=False)
            gathered = windows[np.arange(n_b)[None, :], shift]  # (Q, B, 2, J)
            weights = np.stack([1.0 - f, f], axis=2).reshape(len(q), 1, 2 * n_b)
            return np.matmul(weights, gathered.reshape(len(q), 2 * n_b, n_j))[:, 0, :].T

        q_min = -(self.max_spacing_growth - 1.0) / max(v_lo, 1.0)
        q_max = 1.0 / (self.min_horizon_gap_frac * height)
        if near is not None:
            # the line through the previous d(v) over today's active bands, and a window of lines around it: the
            # bottom spacing ±half the window, the horizon so that the top band moves by at most the other half
            va = v_band[active]
            if len(va) < 2:
                return None
            da = np.polyval(near, va)
            vm, dm = float(va.mean()), float(da.mean())
            slope = float(np.sum((va - vm) * (da - dm)) / np.sum((va - vm) ** 2))  # least-squares line
            d_b0 = dm + slope * (v_lo - vm)
            if d_b0 < periods[0]:
                return None
            q0 = slope / d_b0
            half = 0.5 * self.track_spacing_window
            top_factor = max(1.0 - q0 * float(dv.max()), 0.05)
            dq = half * top_factor / max(float(dv.max()), 1.0)
            n_db = max(1, int(np.ceil(np.log1p(half) / step)))
            i_b = int(np.clip(round((np.log(d_b0) - log_p0) / step), 0, n_p - 1))
            j = np.arange(max(0, i_b - n_db), min(n_p, i_b + n_db + 1))
            qs = np.clip(np.linspace(q0 - dq, q0 + dq, 17), q_min, q_max)
        else:
            # coarse grid (every other period, half the q steps), then the fine grid around its best
            q_coarse = np.linspace(q_min, q_max, max(2, self.horizon_steps // 2))
            j = np.arange(0, n_p, 2)
            ip, iq = np.unravel_index(int(np.argmax(total(j, q_coarse))), (len(j), len(q_coarse)))
            ip = int(j[ip])
            dq = q_coarse[1] - q_coarse[0]
            j = np.arange(max(0, ip - 2), min(n_p, ip + 3))
            qs = np.linspace(q_coarse[iq] - dq, q_coarse[iq] + dq, 9)
        scores = total(j, qs)
        jb, qb = np.unravel_index(int(np.argmax(scores)), scores.shape)
        if scores[jb, qb] <= 0:
            return None
        d_b, q_best = float(periods[j[jb]]), float(qs[qb])
        return np.array([d_b * q_best, d_b * (1.0 - q_best * v_lo)])

    def _fit_straight(self, coeff: np.ndarray, d_band: np.ndarray, v_band: np.ndarray, weight: np.ndarray,
                      w: int) -> tuple[float, float]:
        """The straight centre row ``c(v) = c_b + a·(v − v_b)`` whose comb best agrees with every band's phase,
        as ``(slope, intercept)`` of ``c(v) = slope·v + intercept``.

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
        # both grids are equal steps, so their phasors are powers of one step's: running products instead of
        # ~2·10⁴ complex exponentials (0.9 ms of a re-search; the same values to ~1e-13)
        tilt = _geometric_phasors(2 * np.pi * dv / d_band, float(slopes[0]), self.slope_step, len(slopes))  # (A, B)
        shift = _geometric_phasors(2 * np.pi / d_band, float(offsets[0]), float(offsets[1] - offsets[0]),
                                   len(offsets)).T  # (B, C)
        lhs = tilt * phasor[None, :]
        # Re(lhs·shift) as one real product
        agreement = _matmul(np.hstack((lhs.real, -lhs.imag)), np.vstack((shift.real, shift.imag)))  # (A, C)
        ia, ic = np.unravel_index(int(np.argmax(agreement)), agreement.shape)
        a, c_b = float(slopes[ia]), float(offsets[ic])
        return a, c_b - a * v_ref

    def _refine_center(self, start: _Center, phase: np.ndarray, d_band: np.ndarray, v_band: np.ndarray,
                       weight: np.ndarray, width: int, terms: tuple[int, ...] | None = None
                       ) -> tuple[_Center, np.ndarray]:
        """Fit ``c(v)`` to the bands' phases for each model and keep the one the information criterion prefers
        (:meth:`_criterion`); returns ``(center, inliers)``.

        ``terms`` ``None`` (a single image): the models of 2 … ``center_degree + 1`` terms of :class:`_Center`
        in turn, each started from the one before, a curved one grown upwards first (:meth:`_grow`). Given
        (tracking), those numbers of terms, each started from ``start``. Then, for each: re-wrap every band's phase
        to the comb tooth nearest the current fit and refit on the bands within ``inlier_frac·d`` (weighted least
        squares of the residuals in spacings), a few rounds. A model whose row runs away from the image over the
        bands that show rows (``width``: the work image's; :data:`_MAX_CENTRE_EXCURSION`) is no candidate."""
        good = weight > 0
        sequence = tuple(range(2, self.center_degree + 2)) if terms is None else terms
        full = start.basis(v_band, max(max(sequence), start.terms))
        coef = start.coef
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        last_inliers = np.zeros(len(phase), bool)
        for n in sequence:
            basis = full[:, :n]
            predicted = full[:, :len(coef)] @ coef
            if terms is None and n > 2 and self.grow_seed < 1:
                predicted = self._grow(basis, predicted, phase, d_band, weight)
            c, inliers = None, np.zeros(len(phase), bool)
            for _ in range(self.refine_iterations):
                c_band = phase + np.round((predicted - phase) / d_band) * d_band
                new = good & (np.abs(c_band - predicted) <= self.inlier_frac * d_band)
                if new.sum() <= n:
                    break
                c = _weighted_fit(basis[new], c_band[new], weight[new] / d_band[new] ** 2)
                predicted = basis @ c
                if np.array_equal(new, inliers):
                    break
                inliers = new
            if c is None:
                continue
            last_inliers = inliers
            if _runs_away(predicted[good], width):  # predicted = basis @ c: this model's c at every band
                continue  # slid across rows in the upper bands: not a candidate (see _MAX_CENTRE_EXCURSION)
            score = self._criterion(basis @ c, phase, d_band, weight, n)
            if best is None or score < best[0]:
                best = (score, c, inliers)
            if terms is None:
                coef = c  # the next model starts from this one
        if best is None:
            return start, last_inliers
        return start.with_coef(best[1]), best[2]

    def _grow(self, basis: np.ndarray, predicted: np.ndarray, phase: np.ndarray, d_band: np.ndarray,
              weight: np.ndarray) -> np.ndarray:
        """A curved row followed upwards: the lowest :attr:`grow_seed` of the bands that show rows, where they
        agree with ``predicted`` (the simpler model's fit), seed the model ``basis``; then band by band upwards,
        each band's phase is wrapped to the comb tooth nearest the model fitted to the bands accepted below it,
        and accepted if within ``inlier_frac·d``. A row that bends away from the simpler model towards the horizon
        is followed this way, where re-wrapping every band onto the simpler model puts the upper bands on the
        neighbouring rows' teeth. Returns the grown model's ``c`` at every band (``predicted`` if too few bands)."""
        n = basis.shape[1]
        idx = np.flatnonzero(weight > 0)  # bottom band first
        if len(idx) < n + 2:
            return predicted
        c_band = phase + np.round((predicted - phase) / d_band) * d_band
        agree = np.abs(c_band - predicted) <= self.inlier_frac * d_band
        fit_w = weight / d_band ** 2
        accepted = np.zeros(len(phase), bool)
        seed = int(len(idx) * self.grow_seed)
        accepted[idx[:seed]] = agree[idx[:seed]]
        # the normal equations of the accepted bands, each accepted band one rank-1 term more (the fit below the
        # next band without rebuilding them from every accepted band: a third of the time, equal to rounding)
        weighted = basis * fit_w[:, None]
        normal = weighted[accepted].T @ basis[accepted]
        rhs = weighted[accepted].T @ c_band[accepted]
        n_accepted = int(accepted.sum())
        for k in idx[seed:]:
            if n_accepted <= n:
                take = bool(agree[k])
            else:
                try:
                    c = np.linalg.solve(normal, rhs)
                except np.linalg.LinAlgError:
                    c = _weighted_fit(basis[accepted], c_band[accepted], fit_w[accepted])
                guess = float(basis[k] @ c)
                tooth = phase[k] + np.round((guess - phase[k]) / d_band[k]) * d_band[k]
                take = abs(tooth - guess) <= self.inlier_frac * d_band[k]
                if take:
                    c_band[k] = tooth
            if take:
                accepted[k] = True
                n_accepted += 1
                normal += np.outer(weighted[k], basis[k])
                rhs += weighted[k] * c_band[k]
        if accepted.sum() <= n:
            return predicted
        return basis @ _weighted_fit(basis[accepted], c_band[accepted], fit_w[accepted])

    def _criterion(self, predicted: np.ndarray, phase: np.ndarray, d_band: np.ndarray, weight: np.ndarray,
                   n_params: int) -> float:
        """Information criterion of a centre row over the bands that show rows (lower is better):
        ``N·log(σ² + phase_noise_floor²) + curve_penalty·k·log N`` (BIC at penalty 1: ``k`` parameters, ``N``
        bands), ``σ²`` the mean weighted squared phase residual — in spacings, to the nearest comb tooth, clipped
        at ``inlier_frac`` (an outlier band costs the same for every model)."""
        good = weight > 0
        r = (phase - predicted)[good] / d_band[good]
        r = np.minimum(np.abs(r - np.round(r)), self.inlier_frac)
        w = weight[good]
        n = max(int(good.sum()), 2)
        mse = float(np.sum(w * r * r) / max(float(w.sum()), 1e-12)) + self.phase_noise_floor ** 2
        return n * math.log(max(mse, 1e-12)) + self.curve_penalty * n_params * math.log(n)


#: Fractional bits of the disc centres and radii :meth:`ImageRowDetector.from_points` draws.
_SUBPIXEL_BITS = 4


@functools.lru_cache(maxsize=32)
def _work_disc_radius(radius_px: int, scale: float) -> int:
    """The fixed-point radius (:data:`_SUBPIXEL_BITS`) of an anti-aliased disc at ``scale`` with the mass of a
    filled ``radius_px`` disc at full size reduced by that scale. Both rasterisers fill beyond the nominal radius
    (the full-size disc by ~0.3 px, the anti-aliased edge by ~0.55 px), so the radius is matched by the discs'
    areas, measured once per size."""
    frac = 1 << _SUBPIXEL_BITS

    def area(img_side: int, r_fixed: int, aa: bool) -> float:
        img = np.zeros((img_side, img_side), np.uint8)
        centre = (img_side // 2) * frac + frac // 2 if aa else img_side // 2
        cv2.circle(img, (centre, centre), r_fixed, 255, -1, cv2.LINE_AA if aa else cv2.LINE_8,
                   _SUBPIXEL_BITS if aa else 0)
        return float(img.sum()) / 255.0

    target = area(2 * radius_px + 8, radius_px, aa=False) * scale * scale
    side = int(2 * radius_px * scale) + 8
    lo, hi = 0, max(1, int(np.ceil(radius_px * scale * frac)) + 2 * frac)
    while hi - lo > 1:  # the area grows with the radius: bisect on the fixed-point radius
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if area(side, mid, aa=True) < target else (lo, mid)
    return max(1, hi if abs(area(side, hi, True) - target) <= abs(area(side, lo, True) - target) else lo)


#: A tracked fit is taken for the harmonic ``d/2`` when a comb of twice its spacing has this much more contrast.
_HARMONIC_MARGIN = 1.3

#: A centre row that leaves the image by more than this many image widths (either side) within the bands that
#: support it is not a row: the comb objective is periodic in ``c`` with period ``d``, so a curvature term can slide
#: the upper, weakly constrained bands across hundreds of rows at no cost (seen on the real maize video with the
#: sparse box centres of a YOLO model: 18–100 widths away at the top of the observed range).
_MAX_CENTRE_EXCURSION = 2.0
#: At most this many rows either side of row 0 are listed in :attr:`ImageRows.u_px` (bounds its memory).
_MAX_LISTED_ROWS = 1024

#: Up to this many (bottom spacing, horizon) lines the spacing search gathers point by point (see _fit_spacing).
_SMALL_SPACING_GRID = 512


def _runs_away(c_px: np.ndarray, width: float) -> bool:
    """Whether a centre row's ``u`` values ``c_px`` (work px) leave the image by more than
    :data:`_MAX_CENTRE_EXCURSION` widths anywhere (or are not finite)."""
    return not bool(np.all(np.abs(np.asarray(c_px) - width / 2) <= (0.5 + _MAX_CENTRE_EXCURSION) * width))


@dataclass(frozen=True)
class _Fit:
    """The fitted model in reduced ("work") pixels: ``c(v)`` and ``d(v)`` as ``np.polyval`` coefficients in ``v``
    (plain arrays, not :class:`~numpy.polynomial.Polynomial`: its per-call overhead was a third of a tracked
    frame)."""

    center: _Center
    spacing: np.ndarray
    observed_v: tuple[float, float]
    confidence: float
    bands: int = 0  # bands that supported the fit
    not_harmonic: bool = True  # no comb of twice its spacing has _HARMONIC_MARGIN × its rows' contrast
    shift: int = 0  # row 0 is the model's row + shift: u_0(v) = center(v) + shift·d(v)

    def center_u(self, v: np.ndarray | float) -> np.ndarray:
        """``u`` of row 0 (work px) at ``v``: the model's row moved by ``shift`` spacings."""
        return self.center(v) + self.shift * np.polyval(self.spacing, v)


@dataclass(frozen=True)
class _Center:
    """The centre row ``c(v)`` of the vanishing-point model, straight or curved, in work pixels.

    ``c(v) = Σ_j coef_j φ_j(v)`` on ``φ = (1, x, x²/m, x³/m²)`` (the first ``len(coef)`` of them), with
    ``x = (v_ref − v) / scale`` and ``m(v) = 1 − q·(v_ref − v) = (v − v_h) / (v_ref − v_h)``, the perspective
    factor of a horizon at ``v_h`` (``q = 0``: parallel rows, ``m = 1``). Two terms are the straight row through the
    vanishing point; three, a row whose ground curve is a parabola (one shared curvature); four, a curvature that
    changes linearly with distance. See the module docstring for where the terms come from.
    """

    coef: np.ndarray
    q: float
    v_ref: float
    scale: float

    @property
    def terms(self) -> int:
        return len(self.coef)

    def basis(self, v: np.ndarray, terms: int | None = None) -> np.ndarray:
        """``φ_j(v)``, shape ``(len(v), terms)``."""
        n = self.terms if terms is None else terms
        v = np.asarray(v, dtype=np.float64)
        x = (self.v_ref - v) / self.scale
        out = np.empty(v.shape + (n,))
        out[..., 0] = 1.0
        if n > 1:
            out[..., 1] = x
        if n > 2:
            m = np.maximum(1.0 - self.q * (self.v_ref - v), _MIN_PERSPECTIVE)
            out[..., 2] = x * x / m
            if n > 3:
                out[..., 3] = x * x * x / (m * m)
        return out

    def __call__(self, v: np.ndarray | float) -> np.ndarray:
        return self.basis(np.asarray(v, dtype=np.float64)) @ self.coef

    def slope(self, v: float) -> float:
        """``dc/dv`` at ``v``."""
        x = (self.v_ref - v) / self.scale
        dx = -1.0 / self.scale
        value = 0.0 if self.terms < 2 else self.coef[1] * dx
        if self.terms > 2:
            m = max(1.0 - self.q * (self.v_ref - v), _MIN_PERSPECTIVE)
            dm = self.q
            value += self.coef[2] * (2 * x * dx * m - x * x * dm) / (m * m)
            if self.terms > 3:
                value += self.coef[3] * (3 * x * x * dx * m - 2 * x ** 3 * dm) / m ** 3
        return float(value)

    def bend(self, v: np.ndarray) -> np.ndarray:
        """``∂²g/∂w²`` at ``v`` (work pixels²; see :attr:`ImageRows.bend_px2`): with ``s = v − v_h``,
        ``s_ref = v_ref − v_h = 1/q``, the term ``x²/m`` is ``s_ref·(s_ref·w − 1)²/scale²`` in ``g`` and ``x³/m²``
        is ``s_ref²·(s_ref·w − 1)³/scale³``; the straight terms add nothing. NaN without a horizon (``q ≤ 0``)
        or at and above it."""
        v = np.asarray(v, dtype=np.float64)
        if self.terms <= 2:
            return np.zeros(v.shape)
        if self.q <= 0:
            return np.full(v.shape, np.nan)
        s_ref = 1.0 / self.q
        s = v - (self.v_ref - s_ref)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.full(v.shape, 2.0 * self.coef[2] * s_ref ** 3 / self.scale ** 2)
            if self.terms > 3:
                out = out + 6.0 * self.coef[3] * s_ref ** 4 * (s_ref / s - 1.0) / self.scale ** 3
        return np.where(s > 0, out, np.nan)

    def with_coef(self, coef: np.ndarray) -> _Center:
        return _Center(np.asarray(coef, dtype=np.float64), self.q, self.v_ref, self.scale)

    @classmethod
    def line(cls, slope: float, intercept: float, q: float, v_ref: float, scale: float) -> _Center:
        """The straight row ``c(v) = slope·v + intercept``."""
        return cls(np.array([slope * v_ref + intercept, -slope * scale]), q, v_ref, scale)


#: ``m(v)`` is held above this: the curvature terms grow without bound towards the horizon (``m = 0``).
_MIN_PERSPECTIVE = 1e-3


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of two float64 matrices through OpenCV's ``gemm``, not NumPy: ``@`` goes to a multithreaded BLAS
    (30–100× slower on a busy machine for products this small, see :mod:`cropline.synth.paint`) and ``einsum``
    has no fast path for them (the straight-row search's product took 4.9 ms with it, 0.27 ms here; the same
    values to rounding, ~1e-14)."""
    return cv2.gemm(np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64), 1.0,
                    None, 0.0)


def _geometric_phasors(rate: np.ndarray, start: float, step: float, n: int) -> np.ndarray:
    """``exp(1j · (start + m·step) · rate)`` for ``m = 0 … n − 1``, shape ``(n, len(rate))``, as a running product
    of one step's phasor (an equally spaced grid: one exponential per column and step instead of one per entry).
    Over a few hundred steps the rounding grows to ~1e-13, far below any difference the searches act on."""
    out = np.empty((n, len(rate)), dtype=np.complex128)
    out[0] = np.exp(1j * start * rate)
    if n > 1:
        out[1:] = np.exp(1j * step * rate)[None, :]
        np.cumprod(out, axis=0, out=out)
    return out


def _weighted_fit(basis: np.ndarray, target: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Weighted least squares: the coefficients minimising ``Σ weight·(basis @ c − target)²``.

    By the normal equations (a few bands, at most four well-scaled columns: ~10× cheaper than an SVD, which
    matters on a tracked frame), the SVD only if they are singular."""
    weighted = basis * weight[:, None]
    try:
        return np.linalg.solve(weighted.T @ basis, weighted.T @ target)
    except np.linalg.LinAlgError:
        sw = np.sqrt(weight)
        return np.linalg.lstsq(basis * sw[:, None], target * sw, rcond=None)[0]


def _area_band_profiles(weights: np.ndarray, h: int, w: int, band: int, n_bands: int) -> np.ndarray:
    """The band profiles of ``cv2.resize(weights, (w, h), interpolation=cv2.INTER_AREA)`` without making it.

    Area averaging is a box filter, separable, and a band is a block of ``band`` work rows: so a band's profile is
    the mean of the input rows under it, edge rows weighted by the fraction inside, then reduced across by the
    same area resize. Down each column, the running sum of a mask that is constant within each row is linear
    between row edges, so the sum over a band with fractional edges is a difference of linearly interpolated
    running sums — read off one integral image (``cv2.integral``: 0.06 ms at 856×480, where the 2-D resize took
    0.7 ms). Returns ``(n_bands, w)`` float64, bottom band first.
    """
    height, width = weights.shape
    if weights.dtype == np.bool_:
        integral = cv2.integral(np.ascontiguousarray(weights).view(np.uint8))  # exact int32 counts
    else:
        integral = cv2.integral(np.ascontiguousarray(weights, dtype=np.float32), sdepth=cv2.CV_64F)
    k = height / h  # input rows per work row
    edges = np.minimum((h - band * np.arange(n_bands, -1, -1)) * k, height)  # band edges in input rows, top first
    edges[-1] = height
    lo = np.minimum(np.floor(edges).astype(np.int64), height - 1)
    f = (edges - lo)[:, None]
    # the integral at each (fractional) edge row, interpolated between its integer rows; across, each column's
    # running sum is the difference from its left neighbour
    at_edges = integral[lo] + f * (integral[lo + 1] - integral[lo])  # (B + 1, width + 1)
    running = np.diff(at_edges, axis=1)  # (B + 1, width): running column sums down to each edge
    means = (np.diff(running, axis=0) / np.diff(edges)[:, None]).astype(np.float32)
    across = cv2.resize(means, (w, n_bands), interpolation=cv2.INTER_AREA)
    return across[::-1].astype(np.float64)


def _fourier(centred: np.ndarray, u: np.ndarray, d: np.ndarray, *, fast: bool = False) -> np.ndarray:
    """Each band profile's complex Fourier coefficient at its own period: ``centred`` ``(B, w)``, ``d`` ``(B,)``.

    ``fast``: the cosines and sines in float32 (SIMD: ~20× faster than float64 here; the phase error, ~1e-5 rad,
    is far below anything the fit resolves). The cold path keeps float64, so single images are fitted exactly as
    before tracking existed."""
    if fast:
        theta = (2 * np.pi * u[None, :] / d[:, None]).astype(np.float32)
        re = np.einsum("bw,bw->b", centred, np.cos(theta).astype(np.float64))
        im = -np.einsum("bw,bw->b", centred, np.sin(theta).astype(np.float64))
        return re + 1j * im
    return np.sum(centred * np.exp(-2j * np.pi * u[None, :] / d[:, None]), axis=1)


def _comb_contrast(profiles: np.ndarray, phase: np.ndarray, periods: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean profile on the comb ``phase + k·period`` minus the mean halfway between teeth.

    ``profiles`` ``(B, w)``; ``phase`` and ``periods`` ``(B, P)`` (P combs per band). Returns
    ``(difference, michelson, teeth)``, each ``(B, P)``: ``michelson = difference / (rows + gaps)``, ``teeth`` the
    number of comb teeth inside the image.

    Each band's profile is interpolated linearly at the teeth and halfway points (continuous px, pixel ``i``
    centred at ``i + 0.5``); points outside the image count for nothing (a mask instead of NaN: ``nansum`` cost
    more than the sampling itself). The cold search samples ~3·10⁵ points: in place, in preallocated arrays, with
    ``take`` of each point's left value and of the step to the next pixel (precomputed, the same difference).
    That is half the time of the plain expression with its temporaries. The samples are laid out tooth-major, so
    each comb's sum adds whole planes (0.8× the time of a sum along each comb's row; equal to rounding).
    """
    n_bands, w = profiles.shape
    d = np.broadcast_to(np.asarray(periods, dtype=np.float64), phase.shape)
    out = [np.empty(phase.shape), np.empty(phase.shape), np.empty(phase.shape, dtype=np.int64)]
    step = np.zeros_like(profiles, dtype=np.float64)
    np.subtract(profiles[:, 1:], profiles[:, :-1], out=step[:, :-1])
    flat_value, flat_step = np.ascontiguousarray(profiles, dtype=np.float64).reshape(-1), step.reshape(-1)
    row_start = (np.arange(n_bands) * w)[:, None]
    # combs of similar period together, each group with just enough teeth to cross the image (a few combs, as
    # when tracking, are one group: no sorting)
    n_groups = max(1, phase.shape[1] // 24)
    groups = [slice(None)] if n_groups == 1 else np.array_split(np.argsort(d.min(axis=0)), n_groups)
    for group in groups:
        dg, pg = d[:, group], phase[:, group]
        n_teeth = int(np.ceil(w / dg.min())) + 2
        k = np.arange(-1, n_teeth - 1, dtype=np.float64)[:, None, None]
        # the teeth, then the points halfway between them, in one array (2K, B, G), the teeth first: the sums over
        # a comb then add whole (B, G) planes instead of reducing each comb's few teeth on its own; x = u − 0.5
        x = np.empty((2 * n_teeth,) + pg.shape)
        teeth_u = x[:n_teeth]
        np.multiply(k, dg, out=teeth_u)
        teeth_u += pg
        np.add(teeth_u, dg / 2, out=x[n_teeth:])
        x -= 0.5
        # clamped into [0, w − 1] the left neighbour is the integer part, at most w − 2 (at x = w − 1: f = 1);
        # a point is inside where the clamp left it alone (NaN: neither)
        frac = np.maximum(x, 0.0)
        np.minimum(frac, w - 1, out=frac)
        inside = x == frac
        left = frac.astype(np.int64)
        np.minimum(left, w - 2, out=left)
        frac -= left
        left += row_start
        value = flat_step.take(left)
        value *= frac
        value += flat_value.take(left)
        value *= inside
        on_sum, off_sum = value[:n_teeth].sum(axis=0), value[n_teeth:].sum(axis=0)
        n_on, n_off = inside[:n_teeth].sum(axis=0), inside[n_teeth:].sum(axis=0)
        on_mean = on_sum / np.maximum(n_on, 1)
        off_mean = off_sum / np.maximum(n_off, 1)
        diff = np.where((n_on > 0) & (n_off > 0), on_mean - off_mean, 0.0)
        total = on_mean + off_mean
        out[0][:, group] = diff
        out[1][:, group] = np.where(total > 0, diff / np.where(total > 0, total, 1.0), 0.0)
        out[2][:, group] = n_on
    return out[0], out[1], out[2]


def _refine_joint(centred: np.ndarray, u: np.ndarray, v_band: np.ndarray, active: np.ndarray,
                  center: _Center, spacing: np.ndarray, domain: tuple[float, float],
                  spacing_degree: int, max_iterations: int) -> tuple[_Center, np.ndarray]:
    """Polish ``c(v)`` and ``d(v)`` together, raising ``d(v)`` to its full degree, by maximising the profiles'
    agreement with the rows: ``Σ_b Σ_u p̃_b(u) · cos(2π (u − c(v_b)) / d(v_b))`` (``p̃`` the windowed, mean-free
    band profiles). Started from the comb fit, this local optimum is the right one; the cosine objective alone
    would not tell a period from its harmonics, which is why the comb search comes first.

    ``center``: the model (its terms stay as they are, only the coefficients move); ``spacing``: ``np.polyval``
    coefficients, searched in the window ``[−1, 1]`` of ``domain`` (the observed rows), where they are of similar
    size.
    """
    x = (2 * v_band[active] - domain[0] - domain[1]) / (domain[1] - domain[0])  # in the polynomials' window
    prof = centred[active]
    basis_c = center.basis(v_band[active])  # (B, nc)
    basis_d = np.vander(x, spacing_degree + 1, increasing=True)
    c0 = center.coef
    d0 = _to_window(spacing, domain, spacing_degree + 1)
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
    return center.with_coef(best[:len(c0)]), _from_window(best[len(c0):], domain)


def _polish_newton(centred: np.ndarray, u: np.ndarray, v_band: np.ndarray, active: np.ndarray,
                   center: _Center, spacing: np.ndarray, domain: tuple[float, float],
                   spacing_degree: int, max_iterations: int) -> tuple[_Center, np.ndarray]:
    """The polish of :func:`_refine_joint` (same objective, same degrees) by damped Newton steps, for tracking.

    The objective ``F = Σ_b Σ_u p̃_b(u) cos θ_bu``, ``θ = 2π (u − c_b) / d_b``, depends on the parameters only
    through each band's ``(c_b, d_b)``, which are linear in them; so its exact Hessian is a sum of 2×2 blocks,
    one per band, and costs hardly more than the gradient. Started at the previous frame's polished fit, a few
    Newton steps follow the rows to this frame, where BFGS needs ~60 gradient steps from the comb fit. ``F`` is
    nearly flat along some directions (a cubic bend of ``c(v)`` traded against the curvature of ``d(v)``); there
    the bounded number of steps leaves the fit where the previous frame had it, which keeps it steady rather than
    wandering with the weeds (on the real maize video the unfiltered offset's frame-to-frame steps have a ~27 %
    smaller standard deviation than with the full search every frame). Levenberg–Marquardt damping keeps every step uphill (a step is taken only if it
    raises ``F``), so the result is never worse than the start.
    """
    prof = centred[active]
    if len(prof) == 0 or max_iterations <= 0:
        return center, spacing
    x = (2 * v_band[active] - domain[0] - domain[1]) / (domain[1] - domain[0])  # in the polynomials' window
    nc, nd = center.terms, spacing_degree + 1
    basis_c = center.basis(v_band[active])  # (B, nc)
    basis_d = np.vander(x, nd, increasing=True)
    params = np.concatenate([center.coef, _to_window(spacing, domain, nd)])
    two_pi, d_floor = 2 * np.pi, 2.0
    uu = u[None, :]
    prof32 = prof.astype(np.float32)

    def evaluate(p: np.ndarray, derivatives: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
        """``F`` and, with ``derivatives``, its gradient and Hessian (else empty arrays: a trial step is judged
        by ``F`` alone, a third of the cost)."""
        c = (basis_c * p[:nc]).sum(axis=1)
        d = (basis_d * p[nc:]).sum(axis=1)
        if np.any(d < d_floor):
            return -np.inf, np.zeros(0), np.zeros(0)
        # float32 for the trigonometry and the sums over a band (SIMD cos/sin are ~20× faster than float64;
        # θ carries ~1e-5 rad of rounding, the sums ~1e-6 relative: far below what moves the rows)
        theta = ((two_pi / d)[:, None] * (uu - c[:, None])).astype(np.float32)
        cos = np.cos(theta)
        s0 = np.einsum("bw,bw->b", prof32, cos).astype(np.float64)
        if not derivatives:
            return float(s0.sum()), np.zeros(0), np.zeros(0)
        sin = np.sin(theta)
        p_theta = prof32 * theta
        s1 = np.einsum("bw,bw->b", prof32, sin).astype(np.float64)
        s2 = np.einsum("bw,bw->b", p_theta, sin).astype(np.float64)
        s3 = np.einsum("bw,bw->b", p_theta, cos).astype(np.float64)
        s4 = np.einsum("bw,bw->b", p_theta * theta, cos).astype(np.float64)
        k = two_pi / d
        g_c, g_d = k * s1, s2 / d  # ∂F/∂c_b, ∂F/∂d_b
        h_cc, h_cd, h_dd = -k * k * s0, -(k / d) * (s1 + s3), -(2 * s2 + s4) / (d * d)
        grad = np.concatenate([np.einsum("bi,b->i", basis_c, g_c), np.einsum("bi,b->i", basis_d, g_d)])
        hess = np.empty((nc + nd, nc + nd))
        hess[:nc, :nc] = np.einsum("bi,bj->ij", basis_c * h_cc[:, None], basis_c)
        hess[:nc, nc:] = np.einsum("bi,bj->ij", basis_c * h_cd[:, None], basis_d)
        hess[nc:, :nc] = hess[:nc, nc:].T
        hess[nc:, nc:] = np.einsum("bi,bj->ij", basis_d * h_dd[:, None], basis_d)
        return float(s0.sum()), grad, hess

    value, grad, hess = evaluate(params)
    if not np.isfinite(value):
        return center, spacing
    damping = 1e-3
    for iteration in range(max_iterations):
        curvature = -hess
        scale = np.abs(np.diag(curvature)) + 1e-12
        improved = False
        for _attempt in range(8):
            try:
                step = np.linalg.solve(curvature + damping * np.diag(scale), grad)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            if not np.all(np.isfinite(step)) or step @ grad <= 0:  # not uphill: damp towards gradient ascent
                damping *= 10.0
                continue
            new_value = evaluate(params + step, derivatives=False)[0]
            if new_value > value:
                params, value = params + step, new_value
                damping = max(damping / 10.0, 1e-6)
                improved = True
                break
            damping *= 10.0
        # converged: no coefficient moved by a hundredth of a (work) pixel
        if not improved or np.max(np.abs(step)) < 1e-2 or iteration == max_iterations - 1:
            break
        value, grad, hess = evaluate(params)  # the derivatives where the next step starts
    return center.with_coef(params[:nc]), _from_window(params[nc:], domain)


def _substitute(coef: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """Coefficients (lowest first) of ``g(s) = f(α + β·s)`` from those of ``f`` (lowest first)."""
    out = np.zeros(len(coef))
    for k, a in enumerate(coef):
        for m in range(k + 1):
            out[m] += a * math.comb(k, m) * alpha ** (k - m) * beta ** m
    return out


def _to_window(coeffs: np.ndarray, domain: tuple[float, float], n: int) -> np.ndarray:
    """``np.polyval`` coefficients in ``v`` → ``n`` coefficients (lowest first, zero-padded) in
    ``x = (2v − a − b) / (b − a)``, as :class:`numpy.polynomial.Polynomial` with ``domain=(a, b)`` holds them."""
    low = np.asarray(coeffs, dtype=np.float64)[::-1]
    off, scl = (domain[0] + domain[1]) / 2, (domain[1] - domain[0]) / 2
    out = np.zeros(max(n, len(low)))
    out[:len(low)] = _substitute(low, off, scl)
    return out[:n]


def _from_window(coef: np.ndarray, domain: tuple[float, float]) -> np.ndarray:
    """The inverse of :func:`_to_window`: window coefficients (lowest first) → ``np.polyval`` coefficients in ``v``."""
    off, scl = (domain[0] + domain[1]) / 2, (domain[1] - domain[0]) / 2
    return _substitute(np.asarray(coef, dtype=np.float64), -off / scl, 1.0 / scl)[::-1]


def _to_image_rows(fit: _Fit, width: int, height: int, sx: float, sy: float, min_spacing_px: float) -> ImageRows:
    """Evaluate the work-pixel model on every input image row and express it in input pixels."""
    v_in = np.arange(height) + 0.5
    v_work = v_in * sy
    top_work = fit.observed_v[0]
    d_top = float(np.polyval(fit.spacing, top_work))
    d_slope_top = float(np.polyval(np.polyder(fit.spacing), top_work))
    c_top = float(fit.center_u(top_work))
    slope_top = fit.center.slope(top_work) + fit.shift * d_slope_top
    above = v_work < top_work
    # above the observed rows both curves continue along their tangents: a polynomial extrapolates badly, and the
    # curvature terms grow without bound towards the horizon
    c_work = np.where(above, c_top + slope_top * (v_work - top_work), fit.center_u(np.maximum(v_work, top_work)))
    d_work = np.where(above, d_top + d_slope_top * (v_work - top_work), np.polyval(fit.spacing, v_work))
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
        k_lo = max(min(k_lo, int(np.floor(np.min((0 - c_f) / d_f)))), -_MAX_LISTED_ROWS)
        k_hi = min(max(k_hi, int(np.ceil(np.max((width - c_f) / d_f)))), _MAX_LISTED_ROWS)
    k = np.arange(k_lo, k_hi + 1, dtype=np.int64)
    u = center[:, None] + k[None, :] * spacing[:, None]
    observed = np.array([fit.observed_v[0] / sy, fit.observed_v[1] / sy])
    bend = fit.center.bend(v_work) / (sx * sy)  # ∂²g/∂w² scales as 1/(sx·sy) from work to input pixels
    bend = np.where(sky, np.nan, bend)
    return ImageRows(u, k, center, spacing, float(horizon), vp, observed, fit.confidence, (width, height),
                     fit.center.terms - 2, bend)
