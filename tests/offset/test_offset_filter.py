"""The temporal filter: rides through gaps, rejects a jump to the neighbouring row, says when the row is lost."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cropline.offset.filter import COASTING, LOST, TRACKING, FilterConfig, OffsetFilter
from cropline.offset.measure import OffsetMeasurement


def _m(offset: float, heading: float = 0.0, conf: float = 0.8) -> OffsetMeasurement:
    return OffsetMeasurement(offset, heading, conf, 10, 3, 10.0)


def test_smooths_noise_and_tracks() -> None:
    rng = np.random.default_rng(0)
    f = OffsetFilter()
    errs = []
    for i in range(300):
        t = i / 30
        truth = 50 * math.sin(2 * math.pi * 0.1 * t)
        out = f.step(t, _m(truth + rng.normal(0, 15)))
        assert out.state == TRACKING
        if i > 30:
            errs.append(out.offset_mm - truth)
    # raw noise is 15 mm. No speed is given, so the adaptive bank is a random walk plus a manoeuvre model (1.5×)
    # that keeps it from lagging a real change, which costs a little smoothing in the steady case (10.5 mm; the
    # previous bank 10.2; FilterConfig(adaptive=False): 9.2)
    assert np.sqrt(np.mean(np.square(errs))) < 10.7


def test_jump_to_neighbour_row_rejected() -> None:
    f = OffsetFilter(row_spacing_mm=600.0)
    for i in range(30):
        f.step(i / 30, _m(20.0))
    out = f.step(1.0, _m(20.0 - 600.0))  # the fit latched onto the row to the right
    assert not out.accepted and "neighbouring row" in out.reason
    assert out.state == COASTING and out.offset_mm == pytest.approx(20.0, abs=1.0)


def test_coasts_through_gap_then_declares_lost() -> None:
    cfg = FilterConfig(max_coast_s=0.5)
    f = OffsetFilter(cfg)
    for i in range(30):
        f.step(i / 30, _m(-35.0))
    states = [f.step(1.0 + i / 30, None, reason_if_none="no plants").state for i in range(1, 30)]
    assert states[0] == COASTING
    assert LOST in states
    lost_at = states.index(LOST)
    assert 13 <= lost_at <= 15  # 0.5 s at 30 fps
    out = f.step(2.0, None)
    assert out.state == LOST and math.isnan(out.offset_mm)  # no silent guessing
    # a confident measurement re-acquires
    assert f.step(2.1, _m(-30.0)).state == TRACKING


def test_weak_measurement_does_not_acquire() -> None:
    f = OffsetFilter()
    out = f.step(0.0, _m(10.0, conf=0.1))
    assert out.state == LOST and "weak" in out.reason


_EXTREME = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 1e-300, 0.0]))


# derandomized: the same 150 cases every run, so that CI cannot fail on a case drawn for the first time
# (benchmarks/fuzz_stages.py explores at random)
@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
# found by Hypothesis in CI: a heading std this small implies a lever of kilometres (line_doubt's correction
# put the filter 3 km off while every measurement said 20 mm)
@example(field="heading_std_deg", value=6.103515625e-05, adaptive=True, every=1, speed=None, gap_s=1 / 30)
@example(field="heading_std_deg", value=1e-3, adaptive=True, every=1, speed=1.5, gap_s=1 / 30)
# found by Hypothesis: headings 1.5° off every third frame bent the track; the good ones then dropped it (the
# filter's challenge, FilterConfig.challenge_count) on the last step, and the next one started a new track
@example(field="heading_deg", value=2.0, adaptive=True, every=3, speed=1.5, gap_s=1 / 30)
@given(field=st.sampled_from(["offset_mm", "heading_deg", "confidence", "rms_mm", "curvature_1pm", "extrapolation_mm",
                              "curvature_data_1pm", "curvature_data_std_1pm", "offset_std_mm", "heading_std_deg",
                              "offset_heading_corr"]),
       value=_EXTREME, adaptive=st.booleans(), every=st.integers(1, 4),
       speed=st.sampled_from([None, 0.0, 1.5, 1e6, float("nan")]), gap_s=st.sampled_from([1 / 30, 2.0, 1e6]))
def test_the_filter_survives_any_number_in_a_measurement(field, value, adaptive, every, speed, gap_s):
    # found by fuzzing: 1e300 / 1e-300 in the noise fields, 1e300 offsets, kilometre-per-frame speeds and day-long
    # gaps overflowed the filter (OverflowError, ZeroDivisionError, LinAlgError) or made it track a non-finite offset
    import dataclasses

    good = OffsetMeasurement(20.0, 0.5, 0.8, 12, 3, 15.0, curvature_data_1pm=0.0005, curvature_data_std_1pm=0.001,
                             offset_std_mm=8.0, heading_std_deg=0.2, offset_heading_corr=-0.9)
    bad = dataclasses.replace(good, **{field: value})
    f = OffsetFilter(FilterConfig(adaptive=adaptive), row_spacing_mm=750.0, lever_arm_mm=-2000.0)
    t = 0.0
    for k in range(24):
        t += gap_s if k == 12 else 1 / 30
        out = f.step(t, bad if k % every == 0 else good, speed_mps=speed)
        if out.state != "lost":
            assert math.isfinite(out.offset_mm) and abs(out.offset_mm) <= 1e6
            assert math.isfinite(out.offset_std_mm)
    out = f.step(t + 1 / 30, good, speed_mps=speed)
    if out.state == "lost":  # the good measurements outvoted a track the bad ones had bent: it is dropped ...
        assert "agreed with each other" in out.reason
        out = f.step(t + 2 / 30, good, speed_mps=speed)  # ... and the next one starts a new track
    assert out.state != "lost"  # good measurements still get through
