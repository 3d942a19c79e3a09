"""The plant point's height above the ground, estimated from the rows themselves (no plant-shape model).

A plant point is a pixel; which ground point it stands for depends on the height ``h`` of the plane it is
projected onto. Along one ray, the point at height ``h`` lies a fraction ``h/H`` of the way from its ground
intersection ``P₀`` to the camera (``H`` the camera's height, ``C`` its position)::

    P(h) = P₀ + (h/H)·(C − P₀)        (exact for any camera orientation and lens: it is the same ray)

So a wrong ``h`` moves every point toward (or away from) the camera's foot: a row ``Δx`` to the side of the camera
moves sideways by ``Δh·Δx/H`` — the rows either side move toward each other, and the *known spacing* no longer
fits. That is the handle: in the joint row fit (parallel rows, known spacing, :mod:`cropline.rows.fit`) the height
enters as one more unknown, linear to first order::

    X_i − k_i·s = x0 + slope·Y_i [+ ½κ·Y_i²] + Δh·q_i,   q_i = (slope_i·(C_y − Y_i) − (C_x − X_i)) / (H − h₀)

(the points were projected at ``h₀``; at the true height ``h₀ + Δh`` each would lie ``Δh/(H − h₀)·(C − P)``
closer to the camera, on its row: ``−q_i`` is how far that moves it across the row per millimetre). It is solved by weighted least squares on the fit's inliers, with the fit's Tukey weights,
and its standard error from the robust residual scale. Nothing assumes how tall or how shaped the plants are; a
flat plant (0 mm) and a 300 mm one are found the same way. The centre row right under the camera carries no
information (``C_x − X ≈ 0``) — and its offset does not depend on ``h`` either, which is why the bias a wrong
height leaves grows with the offset.

:class:`HeightTracker` smooths the per-frame estimates over frames (inverse-variance, a slow random walk) and
gives the height for the next frame's projection. :func:`shift_points_to_height` re-projects points to another
height without going back to the pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.rows.fit import RowCurveTractor, RowFit, _solve_small, inverse_normal_matrix

#: Heights the estimator may report (mm): below the soil by a little (a drooping leaf's tip as the anchor) to a
#: tall crop.
HEIGHT_RANGE_MM = (-100.0, 600.0)

#: Where the plant point may plausibly lie, given the plants' height measured from their boxes
#: (:func:`plausible_height_range_mm`). The point is a pixel of the plant, so it lies below the plant's top; the
#: box estimate scatters by ±25 % frame to frame (and reads low on steep cameras, which see the plants from
#: above: 75 mm for 176 mm plants at 45°), hence the factor, the margin and the floor. Below, the estimator's own
#: range: a point under the soil is as implausible, but seedlings of a few pixels on a steep camera took the
#: estimate to −100 mm for a second and back to 0 with rows tracked to 18 mm, and a bound there (−80 mm) lost
#: that drive; rows too close for the configured spacing are the spacing check's (:mod:`cropline.rows.spacing`).
PLAUSIBLE_LOW_MM = HEIGHT_RANGE_MM[0]
PLAUSIBLE_FLOOR_MM = 150.0
PLAUSIBLE_FACTOR = 1.3
PLAUSIBLE_MARGIN_MM = 40.0


def plausible_height_range_mm(plant_height_mm: float | None) -> tuple[float, float]:
    """``(low, high)`` mm: the heights the plant point can have on plants this tall (``None``: not measured).

    The row-based height is the one unknown that makes the rows keep their known spacing, and a height is the
    same thing, to the rays, as a scale about the camera's foot (``P(h) = P₀ + h/H·(C − P₀)``). So the estimator
    absorbs *any* scale error: a wrong ``--row-spacing-mm`` (760 mm rows run as 600 took it to 590 mm, on plants
    175 mm tall, and the rows then fitted at 0.79 × their size) or a wrong mount height, as much as the plants'
    own height. Within this range it is taken as the plants'; beyond it, it is a contradiction to report
    (:func:`height_contradiction`), not a height.
    """
    high = PLAUSIBLE_FLOOR_MM
    if plant_height_mm is not None and math.isfinite(plant_height_mm):
        high = max(PLAUSIBLE_FLOOR_MM, PLAUSIBLE_FACTOR * plant_height_mm + PLAUSIBLE_MARGIN_MM)
    return PLAUSIBLE_LOW_MM, min(high, HEIGHT_RANGE_MM[1])


def height_contradiction(est: HeightEstimate | None, bounds: tuple[float, float], row_spacing_mm: float,
                         plant_height_mm: float | None) -> str | None:
    """Why a frame's row-based height cannot be the plants' (a message for the user), or ``None``.

    A frame contradicts when its estimate lies more than two standard errors outside ``bounds``
    (:func:`plausible_height_range_mm`): its rows keep the configured spacing only with the plant point where no
    part of the plants can be, so the spacing or the camera's mount height is wrong, or these are not rows.
    """
    if est is None or not (math.isfinite(est.height_mm) and math.isfinite(est.std_mm)):
        return None
    low, high = bounds
    if est.height_mm - 2.0 * est.std_mm <= high and est.height_mm + 2.0 * est.std_mm >= low:
        return None
    plants = f"; the plants look {plant_height_mm:.0f} mm tall" if plant_height_mm is not None else ""
    return (f"the rows fit --row-spacing-mm {row_spacing_mm:g} only with the plant point at "
            f"{est.height_mm:.0f} ± {est.std_mm:.0f} mm (plausible {low:.0f} … {high:.0f} mm{plants})")


@dataclass(frozen=True)
class HeightEstimate:
    """One frame's estimate of the plant point's height.

    Attributes:
        height_mm: the height that makes the rows fit their known spacing best (mm above the ground).
        std_mm: its standard error (mm).
        n_points: the inlier points it rests on.
    """

    height_mm: float
    std_mm: float
    n_points: int


def shift_points_to_height(xy_tractor_mm: np.ndarray, from_height_mm: float, to_height_mm: float,
                           camera_xyz_tractor_mm: np.ndarray) -> np.ndarray:
    """Points ``(N, 2)`` projected at ``from_height_mm`` → the same pixels' points at ``to_height_mm`` (mm).

    ``P(h₂) = P(h₁) + (h₂ − h₁)/(H − h₁)·(C − P(h₁))`` along each pixel's ray (``C`` the camera centre, ``H`` its
    height above the ground).
    """
    c = np.asarray(camera_xyz_tractor_mm, dtype=np.float64)
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    f = (to_height_mm - from_height_mm) / (c[2] - from_height_mm)
    return xy + f * (c[None, :2] - xy)


def estimate_point_height(xy_tractor_mm: np.ndarray, weight: np.ndarray, fit: RowFit, row_spacing_mm: float,
                          assumed_height_mm: float, camera_xyz_tractor_mm: np.ndarray, *,
                          inlier_mm: float = 60.0, min_rows: int = 2, iterations: int = 3) -> HeightEstimate | None:
    """The point height that makes a joint fit's rows keep their spacing; ``None`` without two rows of inliers.

    Args:
        xy_tractor_mm: ``(N, 2)`` the points the fit was made on (projected at ``assumed_height_mm``).
        weight: ``(N,)`` their weights.
        fit: the joint row fit of those points (its rows, assignment and curvature are reused).
        row_spacing_mm: the known spacing.
        assumed_height_mm: the height the points were projected at.
        camera_xyz_tractor_mm: ``(3,)`` the camera centre in the tractor frame.
        iterations: Gauss–Newton steps: the points are moved to each step's height (exactly, along their rays)
            and the small non-linear part (the slope and curvature terms) is solved again.
    """
    est = None
    h = float(assumed_height_mm)
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    for _ in range(max(iterations, 1)):
        step = _height_step(xy, weight, fit, row_spacing_mm, h, camera_xyz_tractor_mm, inlier_mm, min_rows)
        if step is None:
            return est
        est = step
        if abs(step.height_mm - h) < 0.5:
            break
        xy = shift_points_to_height(xy, h, step.height_mm, camera_xyz_tractor_mm)
        h = step.height_mm
    return est


#: Upper-triangle index pairs of the 3- and 4-column designs of :func:`_height_step` (NumPy's triu_indices
#: costs more than the rest of a normal matrix).
_TRIU = {n: tuple(np.triu_indices(n)) for n in (3, 4)}


def _height_step(xy_tractor_mm: np.ndarray, weight: np.ndarray, fit: RowFit, row_spacing_mm: float,
                 assumed_height_mm: float, camera_xyz_tractor_mm: np.ndarray, inlier_mm: float,
                 min_rows: int) -> HeightEstimate | None:
    """One linearised solve of :func:`estimate_point_height`."""
    rows = {r.index: r for r in fit.rows}
    if len(rows) < min_rows or 0 not in rows:
        return None
    c = np.asarray(camera_xyz_tractor_mm, dtype=np.float64)
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(weight, dtype=np.float64).reshape(-1)
    centre = rows[0].line
    kappa = centre.curvature_per_mm if isinstance(centre, RowCurveTractor) else 0.0
    # every point near a row of the fit's pattern takes part, not only the fit's inliers: a wrong height moves the
    # outer rows out of the fit's band, and leaving them out would bias the estimate toward the assumed height
    rel = (xy[:, 0] - np.asarray(centre.x_at(xy[:, 1]))) / row_spacing_mm
    k = np.rint(rel).astype(np.int64)
    use = (np.abs(rel - k) <= 0.35) & (np.abs(k) <= max(abs(i) for i in rows) + 1)
    if np.count_nonzero(use) < 8:
        return None
    k_use = k[use]
    if np.count_nonzero(np.bincount(k_use - k_use.min())) < min_rows:  # rows with points (k is a few rows wide)
        return None
    xy, w, k = xy[use], w[use], k_use
    x, y = xy[:, 0], xy[:, 1]
    slope_i = centre.slope + kappa * y
    q = (slope_i * (c[1] - y) - (c[0] - x)) / (c[2] - assumed_height_mm)
    if np.ptp(q) < 0.05:  # the rows all lie at the same side distance: no leverage
        return None
    yc = float((y * w).sum() / w.sum())  # = np.average(y, weights=w)
    t = (y - yc) / 1000.0
    cols = [np.ones_like(t), t] + ([0.5 * t * t] if kappa != 0.0 else []) + [q]
    a = np.column_stack(cols)
    target = x - k * row_spacing_mm
    n_c = len(cols)
    # the weighted normal equations of every re-weighting from one product over a table made once: the columns'
    # pairwise products (upper triangle) and each column times the target
    iu, ju = _TRIU[n_c]
    table = np.concatenate((a[:, iu] * a[:, ju], a * target[:, None]), axis=1)

    def normal(tw: np.ndarray) -> tuple[list[list[float]], list[float]]:
        sums = (tw @ table).tolist()
        m = [[0.0] * n_c for _ in range(n_c)]
        for p, (i, j) in enumerate(zip(iu, ju, strict=True)):
            m[i][j] = m[j][i] = sums[p]
        return m, sums[len(iu):]

    sol = None
    tw = w.copy()
    # Tukey re-weighting on the height-corrected residuals, from a wide scale (rows moved by the wrong height)
    for cst in (0.35 * row_spacing_mm, 0.2 * row_spacing_mm, 1.5 * inlier_mm, 1.5 * inlier_mm):
        sol = _solve_small(*normal(tw))
        if sol is None:  # singular, or not finite (then no residual would be under the scale either)
            return None
        sol = np.array(sol)
        res = target - a @ sol
        u = res / cst
        u *= u
        np.subtract(1.0, u, out=u)
        np.maximum(u, 0.0, out=u)  # (1 − (res/cst)²)² under the scale, 0 beyond it
        u *= u
        tw = u * w
        if np.count_nonzero(tw) < n_c + 4:
            return None
    res = target - a @ sol
    n = int(np.count_nonzero(tw))
    sw = float(tw.sum())
    sigma2 = float(tw @ (res * res)) / sw * n / max(n - n_c, 1)
    cov = inverse_normal_matrix(np.array(normal(tw)[0])) * sigma2 * sw / n
    dh = float(sol[-1])
    std = float(math.sqrt(max(cov[-1, -1], 0.0)))
    h = assumed_height_mm + dh
    if not (math.isfinite(h) and math.isfinite(std)):
        return None
    return HeightEstimate(float(np.clip(h, *HEIGHT_RANGE_MM)), std, n)


class HeightTracker:
    """Inverse-variance smoothing of per-frame height estimates, with a slow random walk (the crop grows, the
    ground rises and falls a little) and a starting guess.

    Args:
        initial_mm: the height used until measurements come in.
        initial_std_mm: how uncertain that guess is.
        walk_mm_per_frame: the random walk's step (mm per update).
        max_std_mm: a frame's estimate less certain than this is ignored.

    ``bounds`` (mm; the estimator's whole range until set): the smoothed height is held within them
    (:func:`plausible_height_range_mm`).
    """

    def __init__(self, initial_mm: float, initial_std_mm: float = 60.0, walk_mm_per_frame: float = 1.0,
                 max_std_mm: float = 150.0) -> None:
        self.height_mm = float(initial_mm)
        self.bounds: tuple[float, float] = HEIGHT_RANGE_MM
        self.var = float(initial_std_mm) ** 2
        self.walk2 = float(walk_mm_per_frame) ** 2
        self.max_std_mm = float(max_std_mm)
        self.n = 0

    @property
    def std_mm(self) -> float:
        return math.sqrt(self.var)

    def update(self, est: HeightEstimate | None) -> float:
        """Fold in one frame's estimate (``None``: nothing new); returns the smoothed height."""
        self.var += self.walk2
        if est is None or not (math.isfinite(est.std_mm) and 0 < est.std_mm <= self.max_std_mm):
            return self.height_mm
        r = est.std_mm**2
        gain = self.var / (self.var + r)
        self.height_mm += gain * (est.height_mm - self.height_mm)
        self.var *= 1 - gain
        self.n += 1
        self.height_mm = min(max(self.height_mm, self.bounds[0]), self.bounds[1])
        return self.height_mm
