"""Is the configured row spacing the one the plants show? A check of the fit's one given number.

Every row fit here takes the spacing as known (``RowFitConfig.row_spacing_mm``, ``--row-spacing-mm``), and a fit
with the wrong one still finds "rows": 760 mm rows (30 in, the common maize spacing in the Americas) run with the
default 600 gave offsets 600 mm off at confidence 0.9, because the row-based point height (:mod:`cropline.rows.
height`) rescaled the ground until 760 looked like 600, and the row nearest the implement was then a neighbour.

The check asks the points directly. Parallel rows ``s`` apart at heading ``ψ`` make the points' phasor sum
``|Σ w·exp(i·k·p)| / Σ w`` (their weighted resultant, the 2-D structure factor) peak at the wave vector
``k = 2π/s·(cos ψ, −sin ψ)``. On a grid of ``(k_x, k_y)`` the sum factorises into one matrix product
(``exp(i·k_x·X)`` times ``exp(i·k_y·Y)``), so every spacing from 0.6 to 1.8 times the configured one and every
heading within the fit's range costs a few hundred thousand complex products (under a millisecond). The rows'
curvature from the fit is taken out first (``X − ½κY²``), or a bend smears the peak.

* ``concentration``: the highest resultant within ±``TOLERANCE`` (7 %) of the configured spacing;
* ``other``: the highest elsewhere (0.6–1.8 ×: half the spacing is left out, since rows ``s`` apart are also
  rows ``s/2`` apart with every other one empty, and so is twice it, which unequal rows mimic);
* the spacing **contradicts** when ``other`` exceeds ``concentration`` by ``CONTRADICTION_RATIO`` and stands
  clear of the points' noise (``other ≥ SIGNIFICANCE / √n_eff`` and ``≥ MIN_CONCENTRATION``): points without
  rows (bare soil, seedlings too small to see) have no peak anywhere and are the row contrast's business
  (:func:`cropline.rows.fit.row_contrast`), not this check's.

Measured per frame (``other / concentration``, the look sweep's 4-s drives at 5 km/h and the benchmark drives):
760 mm rows run as 600, 1.6–4.3 (other 0.67–0.80, noise 0.06–0.08); 450 mm rows, 4.7 at the median; the default
field 0.20–0.46; 8 weeds/m² up to 0.85; leaves filling the rows (stage V6) up to 1.41, but not significant; 27
curved and long drives on four cameras at most 0.82. See docs/rows.md, "A wrong row spacing".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.rows.fit import _phasor_powers

#: The spacings searched, as fractions of the configured one.
SEARCH_RANGE = (0.6, 1.8)
#: Within this fraction of the configured spacing a peak counts as the configured spacing's. 0.1 first: a steep
#: camera (45°, three rows in view) saw 450 mm rows at 510–540 mm, its point height at the estimator's floor.
TOLERANCE = 0.07
#: ``other / concentration`` above which the configured spacing is contradicted.
CONTRADICTION_RATIO = 1.4
#: ``other`` must reach this many noise levels (``1/√n_eff``, the resultant of random points) and this value.
SIGNIFICANCE = 5.0
MIN_CONCENTRATION = 0.3
#: Points farther than this many spacings from the points' median lateral position are left out.
CENTRAL_ROWS = 4.5
#: The grid's step is set by the points' extent up to this (mm; a camera sees 12 m): points strewn over
#: kilometres (overflow, not plants) would ask for a grid of billions of nodes.
MAX_EXTENT_MM = 30_000.0
#: At most this many points take part (an even subsample beyond): the time is the points times the grid.
MAX_POINTS = 400


@dataclass(frozen=True)
class SpacingCheck:
    """What the points say about the row spacing (see the module docstring).

    Attributes:
        configured_mm: the spacing the fit was given.
        concentration: the points' best resultant within ±``TOLERANCE`` of it (0 … 1).
        other_mm: the spacing of the best resultant elsewhere in the search range (its fundamental: the largest
            spacing whose resultant comes within 10 % of the best, so that rows 720 mm apart do not read as 360).
        other: that resultant.
        noise: ``1/√n_eff``, the resultant random points of these weights give.
    """

    configured_mm: float
    concentration: float
    other_mm: float
    other: float
    noise: float

    @property
    def contradicts(self) -> bool:
        return (self.other > CONTRADICTION_RATIO * self.concentration and self.other >= SIGNIFICANCE * self.noise
                and self.other >= MIN_CONCENTRATION)


def check_spacing(xy_tractor_mm: np.ndarray, weight: np.ndarray, row_spacing_mm: float, *,
                  curvature_per_mm: float = 0.0, max_heading_deg: float = 20.0) -> SpacingCheck | None:
    """The points' structure factor near and away from ``row_spacing_mm``; ``None`` with fewer than 10 points.

    Args:
        xy_tractor_mm: ``(N, 2)`` plant points on the ground, tractor frame.
        weight: ``(N,)`` their weights.
        row_spacing_mm: the configured spacing.
        curvature_per_mm: the rows' curvature from the fit (``κ`` of ``X = … + ½κY²``), removed first (one beyond
            1/m, or not finite, is taken as 0).
        max_heading_deg: headings searched, ±.
    """
    xy = np.asarray(xy_tractor_mm, dtype=np.float64).reshape(-1, 2)
    w = np.asarray(weight, dtype=np.float64).reshape(-1)
    ok = np.isfinite(xy).all(axis=1) & np.isfinite(w) & (w > 0)
    xy, w = xy[ok], w[ok]
    s = float(row_spacing_mm)
    if len(xy) < 10 or not (math.isfinite(s) and s > 0):
        return None
    kappa = curvature_per_mm if math.isfinite(curvature_per_mm) and abs(curvature_per_mm) < 1e-3 else 0.0
    y = xy[:, 1]
    x = xy[:, 0] - 0.5 * kappa * y * y
    x, y = x - float(np.median(x)), y - float(np.median(y))  # centred: the phases stay small numbers
    # the central rows only: a wide camera sees a dozen, and the grid (so the time) grows with the extent
    central = np.abs(x) <= CENTRAL_ROWS * s
    if np.count_nonzero(central) < 10:
        return None
    x, y, w = x[central], y[central], w[central]
    if len(x) > MAX_POINTS:  # an even subsample (the time is points × grid; the noise level follows n_eff)
        keep = np.linspace(0, len(x) - 1, MAX_POINTS).astype(np.int64)
        x, y, w = x[keep], y[keep], w[keep]
    wn = w / w.sum()
    # grid steps of half a peak's width (2π over the points' extent), so no peak falls between nodes
    dkx = math.pi / min(max(float(np.ptp(x)), s), MAX_EXTENT_MM)
    dky = math.pi / min(max(float(np.ptp(y)), s), MAX_EXTENT_MM)
    lo, hi = SEARCH_RANGE
    kx0 = 2 * math.pi / (hi * s)
    nkx = int((2 * math.pi / (lo * s) - kx0) / dkx) + 2
    ky_max = 2 * math.pi / (lo * s) * math.tan(math.radians(max_heading_deg))
    nky = 2 * int(ky_max / dky) + 1
    kx = kx0 + dkx * np.arange(nkx)
    ky = dky * (np.arange(nky) - nky // 2)
    a = _phasor_powers(1j * kx0 * x, 1j * dkx * x, nkx) * wn  # (nkx, N)
    b = _phasor_powers(1j * ky[0] * y, 1j * dky * y, nky)  # (nky, N)
    r = np.abs(a @ b.T)  # (nkx, nky)
    k = np.hypot(kx[:, None], ky[None, :])
    spacing = 2 * math.pi / k
    heading_ok = np.abs(np.degrees(np.arctan2(ky[None, :], kx[:, None]))) <= max_heading_deg
    in_range = heading_ok & (spacing >= lo * s) & (spacing <= hi * s)
    near = in_range & (np.abs(spacing / s - 1.0) <= TOLERANCE)
    far = in_range & ~near
    conc = float(r[near].max()) if near.any() else 0.0
    other = float(r[far].max()) if far.any() else 0.0
    # the fundamental of the strongest other peak: the largest spacing that comes close to it
    strong = far & (r >= 0.9 * other)
    other_mm = float(spacing[strong].max()) if strong.any() else math.nan
    n_eff = float(w.sum() ** 2 / (w * w).sum())
    return SpacingCheck(s, conc, other_mm, other, 1.0 / math.sqrt(n_eff))
