"""The spacing check and the plant point's plausible height: a wrong ``--row-spacing-mm`` is reported, not fitted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.rows.height import (
    HEIGHT_RANGE_MM,
    HeightEstimate,
    HeightTracker,
    height_contradiction,
    plausible_height_range_mm,
)
from cropline.rows.spacing import CONTRADICTION_RATIO, check_spacing


def _rows(spacing_mm: float, *, heading_deg: float = 2.0, curvature_per_mm: float = 0.0, seed: int = 0,
          n_rows: int = 7, y_max_mm: float = 9000.0) -> np.ndarray:
    """Plants on parallel rows ``spacing_mm`` apart (12 mm scatter across, 25 mm along), seen 1–``y_max`` m ahead."""
    rng = np.random.default_rng(seed)
    slope = math.tan(math.radians(heading_deg))
    pts = []
    for k in range(-(n_rows // 2), n_rows // 2 + 1):
        y = np.arange(1000.0, y_max_mm, 250.0) + rng.normal(0, 25, 1)
        x = 37.0 + k * spacing_mm + slope * y + 0.5 * curvature_per_mm * y * y + rng.normal(0, 12, len(y))
        pts.append(np.column_stack((x, y)))
    return np.vstack(pts)


@pytest.mark.parametrize("true_mm", [450.0, 520.0, 660.0, 760.0, 900.0])
def test_rows_at_another_spacing_contradict_the_configured_one(true_mm: float) -> None:
    xy = _rows(true_mm)
    check = check_spacing(xy, np.ones(len(xy)), 600.0)
    assert check.contradicts
    assert check.other_mm == pytest.approx(true_mm, rel=0.05)
    assert check.other > CONTRADICTION_RATIO * check.concentration


@pytest.mark.parametrize("heading_deg", [-12.0, 0.0, 5.0])
@pytest.mark.parametrize("curvature_per_mm", [0.0, 1 / 200_000])
def test_rows_at_the_configured_spacing_do_not(heading_deg: float, curvature_per_mm: float) -> None:
    """At any heading the fit searches, and on a 200 m bend once its curvature (from the fit) is taken out."""
    xy = _rows(600.0, heading_deg=heading_deg, curvature_per_mm=curvature_per_mm, seed=3)
    check = check_spacing(xy, np.ones(len(xy)), 600.0, curvature_per_mm=curvature_per_mm)
    assert not check.contradicts
    assert check.concentration > 0.8 and check.other < 0.8 * check.concentration  # a peak's tail, no other peak


def test_two_rows_seen_by_a_steep_camera_and_points_without_rows_are_not_contradictions() -> None:
    rng = np.random.default_rng(5)
    scatter = np.column_stack((rng.uniform(-2500, 2500, 300), rng.uniform(1000, 9000, 300)))
    few = _rows(600.0, n_rows=2, y_max_mm=3000.0)
    for xy in (scatter, few):
        check = check_spacing(xy, np.ones(len(xy)), 600.0)
        assert check is not None and not check.contradicts
    assert check_spacing(scatter[:9], np.ones(9), 600.0) is None


def test_plausible_height_follows_the_plants_and_has_a_floor() -> None:
    assert plausible_height_range_mm(None) == (HEIGHT_RANGE_MM[0], 150.0)
    assert plausible_height_range_mm(20.0) == (HEIGHT_RANGE_MM[0], 150.0)  # seedlings: the floor
    low, high = plausible_height_range_mm(175.0)
    assert high == pytest.approx(1.3 * 175 + 40) and low == HEIGHT_RANGE_MM[0]
    assert plausible_height_range_mm(5000.0)[1] == HEIGHT_RANGE_MM[1]


def test_a_height_beyond_the_plants_is_a_contradiction_with_its_reason() -> None:
    bounds = plausible_height_range_mm(175.0)  # up to 267.5 mm
    assert height_contradiction(HeightEstimate(80.0, 5.0, 200), bounds, 600.0, 175.0) is None
    assert height_contradiction(HeightEstimate(280.0, 10.0, 200), bounds, 600.0, 175.0) is None  # within 2σ
    message = height_contradiction(HeightEstimate(590.0, 4.0, 200), bounds, 600.0, 175.0)
    assert "--row-spacing-mm 600" in message and "590" in message and "175 mm tall" in message
    assert height_contradiction(None, bounds, 600.0, 175.0) is None
    assert height_contradiction(HeightEstimate(math.nan, 4.0, 10), bounds, 600.0, None) is None


def test_the_tracked_height_is_held_within_its_bounds() -> None:
    tracker = HeightTracker(60.0)
    tracker.bounds = plausible_height_range_mm(100.0)  # up to 170 mm
    for _ in range(50):
        tracker.update(HeightEstimate(400.0, 20.0, 100))
    assert tracker.height_mm == pytest.approx(170.0)


def test_hostile_points_give_a_finite_answer_quickly() -> None:
    """Found by benchmarks/fuzz_stages.py: points strewn over 1e12 mm asked for a grid of billions of nodes, and a
    curvature of 1e300 made every phase NaN."""
    import time

    rng = np.random.default_rng(1)
    spread = rng.normal(0, 1, (300, 2)) * 1e12
    rows = _rows(600.0)
    rows[::7] = np.nan
    for xy, kappa in ((spread, 0.0), (rows, 1e300), (rows, math.nan), (np.zeros((50, 2)), 0.0)):
        t0 = time.perf_counter()
        check = check_spacing(xy, np.ones(len(xy)), 600.0, curvature_per_mm=kappa)
        assert time.perf_counter() - t0 < 0.5
        if check is not None:
            assert all(math.isfinite(v) for v in (check.concentration, check.other, check.noise))
    check = check_spacing(rows, np.ones(len(rows)), 600.0, curvature_per_mm=1e300)
    assert check is not None and not check.contradicts and check.concentration > 0.8
