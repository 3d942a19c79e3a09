"""The offset measurement's own error (offset_covariance): it matches the scatter of repeated fits (a known answer)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.offset.measure import measure_offset, offset_covariance
from cropline.rows.fit import RowFitConfig, fit_rows


def _points(rng: np.random.Generator, kappa_1pm: float = 0.0, noise_mm: float = 15.0) -> np.ndarray:
    """Plants on five parallel rows ``X = −30 + k·600 + 0.01·Y + ½κY²`` between 2 and 9 m ahead, lateral jitter."""
    ys = np.arange(2000.0, 9000.0, 250.0)
    k = np.repeat(np.arange(-2, 3), len(ys))
    y = np.tile(ys, 5)
    x = -30.0 + 600.0 * k + 0.01 * y + 0.5 * kappa_1pm / 1000.0 * y**2 + rng.normal(0, noise_mm, len(k))
    return np.column_stack((x, y))


@pytest.mark.parametrize("implement_y", [-1500.0, 0.0, 8000.0])
def test_reported_error_matches_repeated_fits(implement_y: float) -> None:
    """Independent jitter of 15 mm on every plant: over 300 fits the offset's and heading's scatter and their
    correlation are what each fit reported (the offset 1.5 m behind the tractor is an extrapolation: the
    correlation is strongly negative there, and changes sign ahead of the points' centre)."""
    cfg = RowFitConfig(fit_curvature=False)
    offs, heads, reported = [], [], []
    for seed in range(300):
        xy = _points(np.random.default_rng(seed))
        fit = fit_rows(xy, config=cfg)
        m = measure_offset(fit, (0.0, implement_y), cfg, xy, np.ones(len(xy)))
        offs.append(m.offset_mm)
        heads.append(m.heading_deg)
        reported.append((m.offset_std_mm, m.heading_std_deg, m.offset_heading_corr))
    rep = np.array(reported)
    assert np.std(offs) == pytest.approx(np.mean(rep[:, 0]), rel=0.15)
    assert np.std(heads) == pytest.approx(np.mean(rep[:, 1]), rel=0.15)
    assert np.corrcoef(offs, heads)[0, 1] == pytest.approx(np.mean(rep[:, 2]), abs=0.1)
    if implement_y < 5500.0:  # the points' centre
        assert np.mean(rep[:, 2]) < -0.8  # behind the points: offset error = slope error × distance
    else:
        assert np.mean(rep[:, 2]) > 0.0


def test_curve_adds_its_curvature_error() -> None:
    """A 200 m bend: the curve's offset at an implement behind the view carries the curvature's error too."""
    cfg = RowFitConfig()
    xy = _points(np.random.default_rng(1), kappa_1pm=0.005)
    fit = fit_rows(xy, config=cfg)
    assert fit.curved
    curved = offset_covariance(fit, xy, None, -1500.0, cfg)
    line_cfg = RowFitConfig(fit_curvature=False)
    line = offset_covariance(fit_rows(xy, config=line_cfg), xy, None, -1500.0, line_cfg)
    assert curved is not None and line is not None
    assert curved[0] > line[0] and curved[1] > line[1]


def test_without_points_the_measurement_has_no_error_estimate() -> None:
    cfg = RowFitConfig()
    xy = _points(np.random.default_rng(2))
    fit = fit_rows(xy, config=cfg)
    m = measure_offset(fit, (0.0, 0.0), cfg)
    assert math.isnan(m.offset_std_mm) and math.isnan(m.heading_std_deg) and math.isnan(m.offset_heading_corr)
    assert offset_covariance(fit, xy[:3], None, 0.0, cfg) is None  # points that are not the fit's
