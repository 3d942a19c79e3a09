"""Row fits on the ground plane against synthetic rows with known lines, weeds and missing plants."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.rows.fit import FIT_METHODS, UNASSIGNED, RowFitConfig, fit_rows
from cropline.rows.paper import paper_offset


def _field(x0: float, heading_deg: float, *, rows=(-2, -1, 0, 1, 2), spacing=600.0, noise=15.0, weeds=20,
           missing=0.1, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    slope = -math.tan(math.radians(heading_deg))
    pts = []
    for k in rows:
        y = np.arange(1500.0, 9000.0, 300.0)
        y = y[rng.random(len(y)) > missing]
        y = y + rng.normal(0, 20, len(y))
        x = x0 + k * spacing + slope * y + rng.normal(0, noise, len(y))
        pts.append(np.column_stack((x, y)))
    if weeds:
        pts.append(np.column_stack((rng.uniform(-1500, 1500, weeds), rng.uniform(1500, 9000, weeds))))
    return np.vstack(pts)


@pytest.mark.parametrize("method", FIT_METHODS)
@pytest.mark.parametrize("x0,heading", [(0.0, 0.0), (-120.0, 3.0), (180.0, -6.0), (250.0, 10.0)])
def test_fit_recovers_centre_row(method: str, x0: float, heading: float) -> None:
    # plain least squares is the paper's method and has no defence against weeds: give it none
    xy = _field(x0, heading, seed=int(abs(x0)) + 7, weeds=0 if method == "lstsq" else 20)
    fit = fit_rows(xy, method=method)
    assert fit.centre is not None
    # centre row: the one nearest the implement at (0, 0); at x0 = 250 that is still row 0 (< 300 mm)
    assert fit.centre.line.x0_mm == pytest.approx(x0, abs=15.0)
    assert fit.centre.line.heading_deg == pytest.approx(heading, abs=0.5)
    assert fit.n_rows >= 3


@pytest.mark.parametrize("method", FIT_METHODS)
def test_points_that_are_not_finite_are_left_out(method: str) -> None:
    # NaN, inf and overflow-sized points (and a NaN prediction) used to raise from the heading search or from
    # OpenCV's float32 Hough; they are nobody's row: the fit of the other points, each bad point an outlier
    xy = _field(-120.0, 3.0, seed=5, weeds=0 if method == "lstsq" else 20)
    bad = np.array([[np.nan, 4000.0], [np.inf, 3000.0], [200.0, -np.inf], [1e300, 5000.0], [-1e12, 2000.0]])
    at = np.array([3, 17, 40, 41, 77])
    mixed = np.insert(xy, at - np.arange(len(at)), bad, axis=0)
    keep = np.ones(len(mixed), bool)
    keep[at] = False
    assert np.array_equal(mixed[keep], xy)
    clean = fit_rows(xy, method=method, slope_prior=0.05)
    fit = fit_rows(mixed, method=method, slope_prior=0.05)
    assert fit.centre is not None and clean.centre is not None
    assert fit.centre.line.x0_mm == clean.centre.line.x0_mm
    assert fit.centre.line.heading_deg == clean.centre.line.heading_deg
    assert len(fit.row_index) == len(mixed)
    assert (fit.row_index[at] == UNASSIGNED).all() and not fit.inlier[at].any()
    assert np.array_equal(fit.row_index[keep], clean.row_index)
    nan_prior = fit_rows(xy, method=method, slope_prior=float("nan"))
    assert nan_prior.centre.line.x0_mm == fit_rows(xy, method=method).centre.line.x0_mm


def test_weeds_rejected_by_joint_and_ransac() -> None:
    xy = _field(40.0, 2.0, weeds=60, seed=3)
    n_crop = len(xy) - 60
    for method in ("joint", "ransac"):
        fit = fit_rows(xy, method=method)
        weed_inliers = fit.inlier[n_crop:].mean()
        assert weed_inliers < 0.35, (method, weed_inliers)  # weeds fall inside a ±60 mm band by chance ~20 %
        assert fit.centre.line.x0_mm == pytest.approx(40.0, abs=15)


def test_reference_selects_target_row() -> None:
    """With the row 320 mm left, row 0 flips to the right-hand one unless the tracker says otherwise."""
    xy = _field(-320.0, 0.0, weeds=0, seed=5)
    near_implement = fit_rows(xy)
    assert near_implement.centre.line.x0_mm == pytest.approx(280.0, abs=15)
    tracked = fit_rows(xy, reference_xy_mm=(-300.0, 0.0))
    assert tracked.centre.line.x0_mm == pytest.approx(-320.0, abs=15)


def test_too_few_points_gives_no_row() -> None:
    fit = fit_rows(np.array([[0.0, 2000.0], [10.0, 2300.0]]))
    assert not fit.ok and fit.n_rows == 0


def test_paper_offset_equations() -> None:
    # the line u = 340 + 0.1·(v − 240) crosses the image centre row (y0 = 240) at u = 340
    v = np.linspace(250, 470, 8)
    u = 340 + 0.1 * (v - 240)
    res = paper_offset(np.column_stack((u, v)), (320.0, 240.0), resolution_px_per_mm=0.1)
    assert res.x1_px == pytest.approx(340.0)
    assert res.offset_px == pytest.approx(20.0)  # Eq. 9, the paper's sign: row right of centre
    assert res.offset_mm == pytest.approx(-200.0)  # project convention: implement left of the row
    # a perfectly vertical row has no finite Eq. 7 slope
    assert paper_offset(np.column_stack((np.full(5, 300.0), v[:5])), (320.0, 240.0), 0.1) is None


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        RowFitConfig(row_spacing_mm=-1)
    with pytest.raises(ValueError):
        fit_rows(np.zeros((5, 2)), method="nope")  # type: ignore[arg-type]


def test_small_solver_matches_numpy_and_refuses_singular_systems() -> None:
    """The IRLS's 2×2 / 3×3 (Cramer) and 4×4 (elimination) solver against ``np.linalg.solve`` on random normal
    equations, and ``None`` for singular or non-finite ones (the fit then reports no rows, never NaN rows)."""
    from cropline.rows.fit import _solve_small

    rng = np.random.default_rng(1)
    for n in (2, 3, 4):
        for _ in range(200):
            a = rng.normal(size=(n + 5, n)) * rng.uniform(0.1, 100.0, size=n)
            m, rhs = a.T @ a, rng.normal(size=n)
            got = np.array(_solve_small(m.tolist(), rhs.tolist()))
            np.testing.assert_allclose(got, np.linalg.solve(m, rhs), rtol=1e-8, atol=1e-12)
        singular = np.ones((n, n))
        assert _solve_small(singular.tolist(), [1.0] * n) is None
        bad = np.eye(n)
        bad[0, 0] = np.nan
        assert _solve_small(bad.tolist(), [1.0] * n) is None


def test_the_normal_matrix_inverse_is_the_pseudo_inverse_where_it_matters():
    """``inverse_normal_matrix``: ``inv`` on well-conditioned normal matrices (the same as ``pinv`` within 1e-9),
    the pseudo-inverse of singular and degenerate ones (no inf, no exception)."""
    from cropline.rows.fit import inverse_normal_matrix

    rng = np.random.default_rng(3)
    for n in (2, 3, 4):
        for _ in range(200):
            a = rng.normal(size=(int(rng.integers(n, 40)), n)) * rng.uniform(1e-3, 1e3, n)
            m = a.T @ a
            ref = np.linalg.pinv(m)
            assert np.abs(inverse_normal_matrix(m) - ref).max() <= 1e-9 * np.abs(ref).max()
    ones = np.ones((2, 2))
    np.testing.assert_allclose(inverse_normal_matrix(ones), np.linalg.pinv(ones))
    assert np.array_equal(inverse_normal_matrix(np.zeros((3, 3))), np.zeros((3, 3)))
    nearly = np.diag([1.0, 1e-12])
    np.testing.assert_allclose(inverse_normal_matrix(nearly), np.linalg.pinv(nearly))


def test_quantile_is_numpys_linear_quantile():
    """The curve search's ``_quantile`` (one partition) gives ``np.quantile``'s value exactly, ends and ties too."""
    from cropline.rows.fit import _quantile

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 7, 260):
        for _ in range(50):
            y = rng.normal(size=n) * 1000.0
            if n > 3:
                y[: n // 3] = y[0]  # ties
            for q in (0.0, 0.123, 0.5, 0.95, 1.0):
                assert _quantile(y, q) == float(np.quantile(y, q))


@pytest.mark.parametrize("curved", [False, True])
def test_joint_rows_are_the_per_row_result(curved):
    """``_joint_rows`` (every row of a joint fit at once) against ``_row_result`` fed row by row, on point sets
    with empty, sparse and outlying rows: the same rows, lines, supports, extents and assignment, the rms to
    rounding."""
    from cropline.rows.fit import RowFitConfig, _assign_poly, _joint_rows, _row_result

    cfg = RowFitConfig(row_spacing_mm=750.0)
    rng = np.random.default_rng(7 + curved)
    for _ in range(40):
        n = int(rng.integers(0, 300))
        y = rng.uniform(1000, 6000, n)
        k = rng.integers(-4, 5, n)
        p = np.array([rng.normal(0, 100), rng.normal(0, 0.02)] + ([rng.normal(0, 1e-5)] if curved else []))
        x = p[0] + k * 750.0 + p[1] * y + (0.5 * p[2] * y * y if curved else 0.0) + rng.normal(0, 30, n)
        outlier = rng.random(n) < 0.1
        x[outlier] += rng.uniform(-400, 400, int(outlier.sum()))  # off their rows, some into the next
        xy = np.column_stack((x, y))
        kk, inside, res = _assign_poly(xy, p, cfg)
        ok = inside & (np.abs(res) < cfg.inlier_mm)
        lines, members = {}, {}
        for row in np.unique(kk[ok]):
            lines[int(row)] = (float(p[0] + int(row) * 750.0), *(float(v) for v in p[1:]))
            members[int(row)] = np.flatnonzero(ok & (kk == row))
        ref = _row_result("joint", xy, lines, members, n, cfg)
        got = _joint_rows(xy, p, kk, ok, cfg)
        assert np.array_equal(got.row_index, ref.row_index) and np.array_equal(got.inlier, ref.inlier)
        assert [(r.index, r.line, r.n_points, r.y_min_mm, r.y_max_mm) for r in got.rows] == [
            (r.index, r.line, r.n_points, r.y_min_mm, r.y_max_mm) for r in ref.rows]
        np.testing.assert_allclose([r.rms_mm for r in got.rows], [r.rms_mm for r in ref.rows], rtol=1e-12)


@pytest.mark.parametrize("heading_deg", [0.0, 3.3, -7.9, 19.8])
@pytest.mark.parametrize("tracking", [False, True])
def test_row_pattern_finds_the_heading_and_phase(heading_deg, tracking):
    """The coarse search (equal slope steps, parabolic vertex): parallel rows of a known slope and phase, with
    scatter and weeds, give the slope within its 0.5° grid step and the phase within 30 mm, from a full search
    and from a tracking window whose prior is 2° off (clipped at the 20° limit). On 300 such random sets the
    errors were at most 0.34° and 22 mm, the same as with the earlier equal-angle grid."""
    from cropline.rows.fit import estimate_row_pattern

    cfg = RowFitConfig(row_spacing_mm=750.0)
    rng = np.random.default_rng(int(abs(heading_deg) * 10) + tracking)
    slope = math.tan(math.radians(heading_deg))
    y = rng.uniform(1500, 6000, 240)
    x = 120.0 + rng.integers(-3, 4, 240) * 750.0 + slope * y + rng.normal(0, 25, 240)
    weeds = rng.uniform([-3000, 1500], [3000, 6000], (40, 2))
    xy = np.vstack((np.column_stack((x, y)), weeds))
    prior = math.tan(math.radians(heading_deg - 2.0)) if tracking else None
    phase, got, conc = estimate_row_pattern(xy, np.ones(len(xy)), cfg, prior)
    assert abs(math.degrees(math.atan(got)) - heading_deg) < 0.5, got
    assert abs((phase - 120.0 + 375.0) % 750.0 - 375.0) < 30.0, phase
    assert 0.5 < conc <= 1.0


@pytest.mark.parametrize("method", FIT_METHODS)
@pytest.mark.parametrize("x0", [0.0, 6.0, -80.0])
def test_a_target_row_without_plants_is_no_row_not_its_neighbour(method: str, x0: float) -> None:
    """A stretch of the target row without plants (an emergence gap) leaves the neighbours 600 mm either side. Row 0
    must then be absent, and the neighbours keep their places (±1): before, the nearer neighbour (597 mm away with
    the reference at +6 mm) became row 0, and the offset jumped by a row (found on JPEG-compressed rendered drives)."""
    xy = _field(x0, 0.0, rows=(-2, -1, 1, 2), weeds=0, missing=0.0, noise=5.0, seed=3)
    fit = fit_rows(xy, method=method, reference_xy_mm=(6.0, 0.0))
    assert fit.centre is None
    by_index = {r.index: r.line.x0_mm for r in fit.rows}
    assert 0 not in by_index
    for k, x in by_index.items():
        assert x == pytest.approx(x0 + 600.0 * k, abs=20.0), (k, x)


@pytest.mark.parametrize("method", FIT_METHODS)
def test_row_contrast_tells_rows_from_a_comb_laid_over_scatter(method: str) -> None:
    """Every fit finds rows in scattered points, with a residual and a support a real fit could have; only the
    share of the points near the rows (``row_contrast``) tells them apart. Rows under heavy weeds stay well above
    the confidence ramp (``NO_ROWS_CONTRAST`` … ``ROWS_CONTRAST``); scatter, and rows fitted at the wrong spacing,
    fall below it."""
    from cropline.offset.measure import NO_ROWS_CONTRAST, ROWS_CONTRAST

    rows = _field(40.0, 2.0, weeds=0, seed=5)
    weedy = _field(40.0, 2.0, weeds=len(rows), seed=5)  # as many weeds as plants
    rng = np.random.default_rng(5)
    scatter = np.column_stack((rng.uniform(-1500, 1500, len(weedy)), rng.uniform(1500, 9000, len(weedy))))
    fits = {name: fit_rows(xy, method=method) for name, xy in (("rows", rows), ("weedy", weedy),
                                                                  ("scatter", scatter))}
    assert fits["scatter"].rows and fits["scatter"].centre is not None  # the comb always lands somewhere
    if method in ("joint", "ransac"):  # the robust fits: ≈ inlier_mm/√3, about what a real row's plants give
        assert fits["scatter"].centre.rms_mm < 45.0
    contrast = {name: fit.row_contrast for name, fit in fits.items()}
    assert contrast["rows"] > 0.9
    assert contrast["weedy"] > ROWS_CONTRAST + 0.15
    assert contrast["scatter"] < NO_ROWS_CONTRAST
    # 450 mm rows fitted as 600 mm: a pattern that fits one row in three
    wrong = _field(40.0, 2.0, weeds=0, spacing=450.0, rows=range(-3, 4), seed=5)
    assert fit_rows(wrong, method=method).row_contrast < ROWS_CONTRAST
    assert math.isnan(fit_rows(rows[:2], method=method).row_contrast)  # too few points: no rows, no contrast


def test_the_data_overrule_a_wrong_slope_prior() -> None:
    """A tracker's slope prior narrows the heading search to ±tracking_window_deg around it. A wrong prior must
    not be confirmed by the best comb inside that window when the rows clearly lie elsewhere (the filter feeds
    its heading back as the prior: stage-V1 drives were tracked as a 10–20° phantom). The joint fit, the default;
    ransac and hough search each row's line themselves."""
    method = "joint"
    xy = _field(40.0, 1.0, weeds=30, seed=9)
    right = fit_rows(xy, method=method, slope_prior=-math.tan(math.radians(1.0)))
    wrong = fit_rows(xy, method=method, slope_prior=-math.tan(math.radians(12.0)))
    free = fit_rows(xy, method=method)
    for fit in (right, wrong, free):
        assert fit.centre is not None
        assert fit.centre.line.heading_deg == pytest.approx(1.0, abs=0.3)
        assert fit.centre.line.x0_mm == pytest.approx(40.0, abs=15)
    assert right.row_contrast > 0.7
