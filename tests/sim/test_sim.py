"""The closed-loop simulator: scores against known answers, delay compensation, faults, recorded offsets, step test."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cropline.errors import InputError
from cropline.sim.faults import Fault
from cropline.sim.field import (
    FieldConfig,
    FieldPath,
    PerceptionConfig,
    measured_offsets_from_csv,
    scenario,
)
from cropline.sim.metrics import (
    alignment_accuracy,
    response_time_s,
    step_metrics,
    switch_count,
    tracking_stats,
)
from cropline.sim.sim import BEST_LOOP, PAPER_LOOP, HostConfig, run_field, sweep
from cropline.sim.steptest import run_step_test

QUIET = PerceptionConfig(noise_mm=0.5, vibration_mm_per_mps=0.0, heading_noise_deg=0.01, outlier_probability=0.0,
                         row_lost_probability=0.0, latency_jitter_s=0.0)


def test_metric_known_answers() -> None:
    assert alignment_accuracy(50.0, 4.1) == pytest.approx(0.918)  # the paper's 91.8 % at 0.63 km/h
    assert alignment_accuracy(-50.0, 5.0) == pytest.approx(0.9)
    assert tracking_stats(np.array([3.0, -4.0, np.nan])) == (pytest.approx(math.sqrt(12.5)), pytest.approx(3.95))
    assert switch_count(np.array([0, 1, 1, 0, -1, 0, 0, 1])) == 3
    t = np.arange(0, 3, 0.01)
    pos = np.clip(75 - 40 * (t - 0.5), 35, 75)  # moves from 0.5 s, arrives at 1.5 s
    vel = np.gradient(pos, t)
    valve = np.where((t >= 0.5) & (t < 1.5), -1, 0)
    assert response_time_s(t, pos, vel, valve, np.full_like(t, 35.0), 0.2) == pytest.approx(1.3, abs=0.02)
    m = step_metrics(t, np.minimum(10 * t, 10.5) - np.maximum(t - 2, 0) * 0.5, 0.0, 10.0)
    # last 2 s: 0.5 for one second, then falling linearly to 0: mean 0.375 (less a sliver before t = 1.05)
    assert m.overshoot_pct == pytest.approx(5.0) and m.steady_state_error == pytest.approx(0.369, abs=0.005)


def _crabbing_path(heading_deg: float, length_m: float = 30.0) -> FieldPath:
    x = np.arange(0.0, length_m, 0.01)
    slope = math.tan(math.radians(heading_deg))
    return FieldPath(x_m=x, y_tractor_mm=slope * x * 1000.0, heading_rad=np.full_like(x, math.radians(heading_deg)),
                     y_row_mm=np.zeros_like(x))


@pytest.mark.parametrize("delay, expect_lag_mm", [("none", 6330 * math.tan(math.radians(0.15))), ("eq12", 0.0),
                                                  ("ground", 0.0), ("tracker", 0.0)])
def test_delay_compensation_on_a_crabbing_tractor(delay, expect_lag_mm) -> None:
    """A tractor crossing a straight row at 0.15°: the camera 6.33 m ahead sees 16.6 mm more than the implement
    has now. Acting at once steers the implement by that much too far; every compensated mode does not."""
    field = FieldConfig(speed_kmh=5.0, run_length_m=20.0, initial_offset_mm=0.0, speed_variation=0.0)
    loop = replace(BEST_LOOP, host=HostConfig(delay=delay, odometry_error=0.0, extrapolate=True,
                                              window_s=1.0 if delay == "ground" else 0.0))
    run = run_field(field, loop, perception=QUIET, path=_crabbing_path(0.15), seed=1)
    late = run.x_m > 12.0  # well after the start-up
    mean_offset = float(np.mean(run.offset_mm[late]))
    # offset sign: the camera over-reads by +16.6 mm → the implement is pushed left of the row (negative)
    assert mean_offset == pytest.approx(-expect_lag_mm, abs=3.0)


def test_paper_protocol_best_loop_beats_paper_loop_and_aligns() -> None:
    best, paper = [], []
    for seed in range(3):
        field = scenario("paper", 5.0)
        best.append(run_field(field, BEST_LOOP, seed=seed))
        paper.append(run_field(field, PAPER_LOOP, seed=seed))
    a_best = np.mean([r.accuracy for r in best])
    a_paper = np.mean([r.accuracy for r in paper])
    assert a_best >= 0.95 and a_best > a_paper
    assert all(r.initial_offset_mm == 50.0 for r in best)
    assert all(r.decoder_errors == 0 and r.frames_dropped == 0 for r in best)
    assert all(0.3 < r.response_s < 3.0 for r in best)


def test_every_fault_goes_neutral_within_one_period_and_nothing_crashes() -> None:
    faults = [Fault.parse(text) for text in ("stop@3-4", "nan@5", "unplug@6-6.8", "rowlost@8-9", "beyond@10-12:150")]
    for loop in (BEST_LOOP, PAPER_LOOP):
        run = run_field(scenario("paper", 10.0, run_length_m=40.0), loop, seed=0, faults=faults)
        checks = {c.fault.kind: c for c in run.fault_checks}
        assert set(checks) == {"stop", "nan", "unplug", "rowlost", "beyond"}
        for kind, c in checks.items():
            if loop is PAPER_LOOP and kind in ("rowlost", "beyond"):
                continue  # camera-side faults reach the paper loop only after its Eq. 12 wait, past this run
            assert c.passed, (loop.name, kind, c.detail)
            assert c.reasons, (loop.name, kind)
    assert run.frames_dropped > 0  # the unplug really dropped frames


def test_fault_spec_errors() -> None:
    with pytest.raises(InputError, match="unknown fault"):
        Fault.parse("melt@3")
    with pytest.raises(InputError, match="KIND@START"):
        Fault.parse("stop@soon")


def test_recorded_offsets_drive_the_loop(tmp_path) -> None:
    """A CSV in ``cropline offset``'s format: offset now, tractor heading, state, per-frame latency."""
    rng = np.random.default_rng(0)
    v = 5.0 / 3.6
    t = np.arange(0.0, 12.0, 1 / 15)
    truth = 30.0 + 5.0 * np.sin(t / 3)
    heading = np.degrees(np.arctan((5.0 / 3) * np.cos(t / 3) / v / 1000.0))  # d(offset)/d(distance)
    lines = ["frame,time_s,offset_mm,heading_deg,confidence,state,t_total_ms"]
    for k, (tt, y, h) in enumerate(zip(t, truth + rng.normal(0, 2.0, t.size), heading, strict=True)):
        lost = k % 50 == 7
        lines.append(f"{k},{1000 + tt:.4f},{'' if lost else f'{y:.2f}'},{h:.4f},0.9,{'lost' if lost else 'tracking'},120")
    csv_path = tmp_path / "offsets.csv"
    csv_path.write_text("\n".join(lines) + "\n")
    measured = measured_offsets_from_csv(csv_path)
    assert measured.time_s[0] == 0.0 and np.isnan(measured.offset_mm[7]) and measured.latency_s[0] == 0.12
    at_view = measured.offset_at_view_mm(6330.0)
    assert at_view[0] - measured.offset_mm[0] == pytest.approx(6330.0 * math.tan(math.radians(heading[0])), abs=1e-2)
    for loop in (PAPER_LOOP, BEST_LOOP):
        run = run_field(FieldConfig(speed_kmh=5.0, initial_offset_mm=30.0), loop, measured=measured, seed=0)
        assert run.x_m[-1] == pytest.approx(12.0 * v, abs=0.2)  # as long as the recording
        assert run.rmse_mm < 6.0, loop.name


def test_offsets_csv_errors(tmp_path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,off\n0,1\n")
    with pytest.raises(InputError, match="offset_mm"):
        measured_offsets_from_csv(bad)
    bad.write_text("time_s,offset_mm\n0,1\n0,2\n")
    with pytest.raises(InputError, match="time does not increase"):
        measured_offsets_from_csv(bad)
    bad.write_text("time_s,offset_mm\n0,1\n1,abc\n")
    with pytest.raises(InputError, match=r"bad.csv:3"):
        measured_offsets_from_csv(bad)


def test_sweep_summaries_cover_each_loop_and_speed() -> None:
    res = sweep([10.0, 15.0], [PAPER_LOOP, BEST_LOOP], runs=2, base=scenario("paper", 10.0))
    assert [(s.loop, s.speed_kmh, s.runs) for s in res.summaries] == [
        ("paper", 10.0, 2), ("paper", 15.0, 2), ("best", 10.0, 2), ("best", 15.0, 2)]


def test_nnpid_step_test_meets_the_second_papers_figures() -> None:
    for speed in (None, 0.7):
        r = run_step_test("nnpid", speed_mps=speed, targets_deg=(-30.0, 10.0), duration_s=10.0)
        assert r.max_overshoot_pct < 1.0
        assert r.max_steady_state_error_deg < 0.932 and r.mean_steady_state_error_deg < 0.9
