"""Eq. 13 / Eq. 14 as the paper defines them, on hand-built traces with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.sim.metrics import alignment_accuracy, correction_actions, mean_response_s, within_band_pct
from cropline.sim.sim import FieldRun, summarise


def _trace():
    """Two corrections: valve opens at 1.0 s (offset sent 0.9 s), rod rests from 1.5 s; opens at 4.0 s (sent 3.7 s),
    rests from 4.8 s. 10 ms ticks over 8 s."""
    t = np.arange(0, 8.0, 0.01)
    valve = np.zeros_like(t)
    vel = np.zeros_like(t)
    valve[(t >= 1.0 - 1e-9) & (t < 1.4 - 1e-9)] = 1
    vel[(t >= 1.0 - 1e-9) & (t < 1.5 - 1e-9)] = 50.0
    # the second correction in two pulses 0.05 s apart: one action, not two
    valve[(t >= 4.0 - 1e-9) & (t < 4.3 - 1e-9)] = -1
    valve[(t >= 4.35 - 1e-9) & (t < 4.6 - 1e-9)] = -1
    vel[(t >= 4.0 - 1e-9) & (t < 4.8 - 1e-9)] = -40.0
    pos = 75.0 + np.cumsum(vel) * 0.01
    sent = np.array([0.5, 0.9, 2.0, 3.7, 6.0])
    return t, pos, vel, valve, sent


def test_eq14_is_the_mean_over_every_correction_action() -> None:
    t, pos, vel, valve, sent = _trace()
    actions = correction_actions(t, pos, vel, valve, sent)
    assert len(actions) == 2
    assert actions[0].t_b == pytest.approx(0.9) and actions[0].t_a == pytest.approx(1.5)
    assert actions[1].t_b == pytest.approx(3.7) and actions[1].t_a == pytest.approx(4.8)
    mean, done, unsettled = mean_response_s(actions)
    assert (done, unsettled) == (2, 0)
    assert mean == pytest.approx(((1.5 - 0.9) + (4.8 - 3.7)) / 2)


def test_an_action_that_never_rests_is_counted_not_dropped() -> None:
    t, pos, vel, valve, sent = _trace()
    valve[t >= 7.0] = 1
    vel[t >= 7.0] = 50.0
    mean, done, unsettled = mean_response_s(correction_actions(t, pos, vel, valve, sent))
    assert (done, unsettled) == (2, 1)
    assert math.isfinite(mean)


def test_eq13_with_d_given() -> None:
    assert alignment_accuracy(50.0, 4.0) == pytest.approx(0.92)
    assert alignment_accuracy(-25.0, 5.0) == pytest.approx(0.8)
    assert alignment_accuracy(100.0, -150.0) == pytest.approx(-0.5)
    with pytest.raises(ValueError):
        alignment_accuracy(0.0, 1.0)


def test_band_counts_nan_as_outside() -> None:
    assert within_band_pct(np.array([0.0, 19.9, -20.0, 25.0, np.nan])) == pytest.approx(60.0)


def test_summary_counts_unsettled_runs() -> None:
    def run(resp: float, unsettled: int) -> FieldRun:
        z = np.zeros(1)
        return FieldRun(loop="x", speed_kmh=1.0, seed=0, time_s=z, x_m=z, offset_mm=z, position_mm=z, velocity_mm_s=z,
                        setpoint_mm=z, valve=z, faults=z, sent_s=z, sent_offset_mm=z, plant_x_m=z, plant_offset_mm=z,
                        initial_offset_mm=50.0, final_offset_mm=5.0, accuracy=0.9, response_s=resp,
                        response_mean_s=resp, settled_s=resp, rmse_mm=1.0, p95_mm=2.0, switches=3, events=(),
                        fault_checks=(), frames_sent=1, frames_dropped=0, decoder_errors=0,
                        corrections=(None,) * (1 + unsettled), corrections_done=1 if math.isfinite(resp) else 0,
                        corrections_unsettled=unsettled, within_band_pct=100.0, openings_per_min=10.0)

    s = summarise([run(1.0, 0), run(math.nan, 1), run(2.0, 0)])
    assert s.runs == 3 and s.runs_unsettled == 1 and s.actions_unsettled == 1
    assert s.response_eq15_s == pytest.approx(1.5)
