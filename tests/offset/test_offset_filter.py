"""The temporal filter: rides through gaps, rejects a jump to the neighbouring row, says when the row is lost."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
