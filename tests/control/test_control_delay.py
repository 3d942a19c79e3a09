"""Delay compensation: Eq. 12 and the ground scheduler."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.control.delay import OffsetScheduler, actuation_delay_s


def test_eq12_numbers() -> None:
    # D = 6.33 m at the paper's 2.25 km/h (0.625 m/s) with T_s = 0.15 s: 10.128 − 0.15
    d = actuation_delay_s(6330.0, 2.25 / 3.6, 0.15)
    assert d.travel_s == pytest.approx(10.128)
    assert d.wait_s == pytest.approx(9.978)
    assert d.late_s == 0.0
    # too fast for the pipeline: the offset acts at once and is late by T_s − D/V
    fast = actuation_delay_s(500.0, 5.0, 0.15)
    assert fast.wait_s == 0.0 and fast.late_s == pytest.approx(0.05)
    assert math.isinf(actuation_delay_s(6330.0, 0.0, 0.15).wait_s)
    with pytest.raises(ValueError):
        actuation_delay_s(-1.0, 1.0, 0.1)


def test_scheduler_releases_offsets_when_the_implement_reaches_their_ground() -> None:
    s = OffsetScheduler(lookahead_mm=2000.0)
    s.push(10.0, capture_odometer_m=0.0, capture_time_s=0.0)
    s.push(20.0, capture_odometer_m=0.5, capture_time_s=1.0)
    assert s.query(1.99) is None  # nothing seen reaches back to the implement yet
    first = s.query(2.0)
    assert first.offset_mm == 10.0 and first.n == 1 and not first.extrapolated
    assert s.query(2.49).offset_mm == 10.0
    assert s.query(2.5).offset_mm == 20.0
    held = s.query(5.0)  # a gap in the seen ground holds the last offset behind, and says how far back it is
    assert held.offset_mm == 20.0 and held.gap_m == pytest.approx(2.5)
    windowed = OffsetScheduler(2000.0, window_mm=400.0)
    windowed.push(10.0, capture_odometer_m=0.0)
    assert windowed.query(2.1).gap_m == 0.0 and windowed.query(3.0).gap_m == pytest.approx(1.0)


def test_scheduler_window_mean_rejects_outliers_and_linear_fit_follows_a_ramp() -> None:
    rng = np.random.default_rng(1)
    mean = OffsetScheduler(1000.0, window_mm=1000.0, reject_k=3.0)
    line = OffsetScheduler(1000.0, window_mm=1000.0, fit="linear", reject_k=3.0)
    for k in range(200):
        odo = k * 0.02
        truth = 5.0 + 10.0 * (odo + 1.0)  # 10 mm per m of ground
        value = truth + rng.normal(0, 1.0) + (300.0 if k % 37 == 0 else 0.0)
        mean.push(value, capture_odometer_m=odo)
        line.push(value, capture_odometer_m=odo)
    at = 3.0
    truth_at = 5.0 + 10.0 * at
    assert abs(line.query(at).offset_mm - truth_at) < 0.5
    # a centred mean is unbiased on a straight ramp too, and the outliers do not pull it
    assert abs(mean.query(at).offset_mm - truth_at) < 0.5


def test_scheduler_extrapolates_the_first_seen_ground_only_when_asked() -> None:
    s = OffsetScheduler(6000.0, window_mm=500.0, extrapolate=True)
    for k in range(10):
        s.push(40.0 + k % 2, capture_odometer_m=k * 0.05)
    early = s.query(0.0)
    assert early.extrapolated and early.offset_mm == pytest.approx(40.5)
    assert OffsetScheduler(6000.0).query(0.0) is None
