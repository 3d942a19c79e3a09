"""Delay compensation: Eq. 12, the ground scheduler, and the row-line tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.control.delay import OffsetScheduler, actuation_delay_s
from cropline.sim.tracker import OffsetTracker, TrackerConfig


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


def _drive(tracker: OffsetTracker, y0: float, slope_mm_per_m: float, d_m: float, rng, noise_mm=3.0,
           heading_noise_deg=0.05, n=300, step_m=0.05):
    for k in range(n):
        s = k * step_m
        y = y0 + slope_mm_per_m * s
        measured = y + d_m * slope_mm_per_m + rng.normal(0, noise_mm)
        heading = math.degrees(math.atan(slope_mm_per_m / 1000.0)) + rng.normal(0, heading_noise_deg)
        tracker.update(odometer_m=s, offset_mm=measured, heading_deg=heading)
    return (n - 1) * step_m


def test_tracker_finds_the_implement_offset_now_from_offset_ahead_and_heading() -> None:
    # a tractor crabbing across a straight row at 5 mm per m: the camera 6.33 m ahead sees 31.65 mm more
    rng = np.random.default_rng(0)
    trk = OffsetTracker(6330.0, TrackerConfig(heading_process=0.1))
    s_end = _drive(trk, 20.0, 5.0, 6.33, rng)
    truth_now = 20.0 + 5.0 * s_end
    assert abs(trk.predict(odometer_m=s_end) - truth_now) < 1.5
    # and it predicts ahead: 0.5 m further, 2.5 mm more
    assert abs(trk.predict(odometer_m=s_end + 0.5) - (truth_now + 2.5)) < 1.5
    assert trk.sigma_mm < 3.0


def test_tracker_gates_outliers_and_reacquires_after_a_real_jump() -> None:
    rng = np.random.default_rng(2)
    trk = OffsetTracker(0.0, TrackerConfig(heading_process=0.1, reacquire_after=5))
    for k in range(100):
        trk.update(odometer_m=k * 0.05, offset_mm=10.0 + rng.normal(0, 1.0))
    assert not trk.update(odometer_m=5.0, offset_mm=400.0)  # one wild frame is ignored
    assert abs(trk.predict(odometer_m=5.0) - 10.0) < 1.0
    for k in range(20):  # the row really moved: after 5 rejections the filter restarts on it
        trk.update(odometer_m=5.05 + k * 0.05, offset_mm=60.0 + rng.normal(0, 1.0))
    assert trk.restarts == 1
    assert abs(trk.predict(odometer_m=6.0) - 60.0) < 2.0


def test_tracker_ignores_nan_and_out_of_order_frames() -> None:
    trk = OffsetTracker(1000.0)
    assert math.isnan(trk.predict(odometer_m=0.0))
    assert not trk.update(odometer_m=0.0, offset_mm=math.nan)
    assert trk.update(odometer_m=1.0, offset_mm=5.0)
    assert not trk.update(odometer_m=0.5, offset_mm=50.0)


def test_multi_model_tracker_weights_the_model_that_fits_the_driving() -> None:
    from cropline.sim.tracker import MultiModelTracker

    rng = np.random.default_rng(3)
    straight = MultiModelTracker(6330.0, (0.3, 20.0))
    _drive(straight, 30.0, 0.0, 6.33, rng, noise_mm=5.0, heading_noise_deg=0.1)
    assert straight.weights[0] > 0.6  # a tractor holding its line: the long-memory model wins

    weaving = MultiModelTracker(6330.0, (0.3, 20.0))
    s = np.arange(0.0, 30.0, 0.05)
    y = 15.0 * np.sin(2 * np.pi * s / 4.0)  # the tractor weaves ±15 mm every 4 m
    g = 15.0 * 2 * np.pi / 4.0 * np.cos(2 * np.pi * s / 4.0)
    errors = []
    for k in range(len(s)):
        weaving.update(odometer_m=s[k], offset_mm=y[k] + 6.33 * g[k] + rng.normal(0, 5.0),
                       heading_deg=math.degrees(math.atan(g[k] / 1000.0)) + rng.normal(0, 0.1))
        if k > 100:
            errors.append(weaving.predict(odometer_m=s[k]) - y[k])
    assert weaving.weights[1] > 0.6
    assert np.sqrt(np.mean(np.square(errors))) < 6.0  # well under the 15 mm weave
