"""The host-side row-line tracker of the ``best`` loop (:mod:`cropline.sim.tracker`)."""

from __future__ import annotations

import math

import numpy as np

from cropline.sim.tracker import MultiModelTracker, OffsetTracker, TrackerConfig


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
