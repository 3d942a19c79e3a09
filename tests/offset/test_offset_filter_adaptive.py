"""The adaptive IMM filter: the previous filter where that was good, never worse than raw, curvature tracked."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cropline.offset.filter import COASTING, LOST, MODELS, TRACKING, FilterConfig, OffsetFilter
from cropline.offset.measure import OffsetMeasurement


def _m(offset: float, heading: float = 0.0, conf: float = 0.8, kappa: float = math.nan,
       kappa_std: float = math.nan) -> OffsetMeasurement:
    return OffsetMeasurement(offset, heading, conf, 10, 3, 10.0, curvature_data_1pm=kappa,
                             curvature_data_std_1pm=kappa_std)


class _LegacyFilter:
    """The previous filter's predict/update (one Kalman filter, ``d' = d + V·Δt·ψ``, fixed noise), for the
    equivalence test; gating and coasting left out (the steady case never triggers them)."""

    def __init__(self, cfg: FilterConfig) -> None:
        self.cfg, self.x, self.p, self.t = cfg, None, np.eye(2), None

    def step(self, t: float, m: OffsetMeasurement, v: float) -> float:
        cfg = self.cfg
        z = np.array([m.offset_mm, m.heading_deg])
        scale = 1.0 / max(m.confidence, 0.05)
        r = np.diag([(cfg.offset_meas_mm * scale) ** 2, (cfg.heading_meas_deg * scale) ** 2])
        if self.x is None:
            self.x, self.p, self.t = z.copy(), r.copy(), t
            return float(self.x[0])
        dt = t - self.t
        f = np.array([[1.0, v * 1000.0 * dt * math.pi / 180.0], [0.0, 1.0]])
        self.x = f @ self.x
        self.p = f @ self.p @ f.T + np.diag([cfg.offset_process_mm**2 * dt, cfg.heading_process_deg**2 * dt])
        s = self.p + r
        k = self.p @ np.linalg.inv(s)
        self.x = self.x + k @ (z - self.x)
        self.p = (np.eye(2) - k) @ self.p
        self.t = t
        return float(self.x[0])


def _drive(kind: str, rng: np.random.Generator, n: int = 300, fps: float = 30.0, v_mps: float = 0.6,
           noise_mm: float = 8.0, heading_noise_deg: float = 0.3):
    """``(t, truth offset, truth heading, measurements)`` of a synthetic drive (offset d' = V·ψ)."""
    t = np.arange(n) / fps
    s = v_mps * 1000.0 * t  # mm travelled
    if kind == "steady":
        d = 40.0 + 10.0 * np.sin(2 * np.pi * s / 8000.0)
    elif kind == "wander":  # faster than the nominal process noise expects
        d = 30.0 * np.sin(2 * np.pi * s / 2500.0) + 15.0 * np.sin(2 * np.pi * s / 1000.0 + 1.0)
    elif kind == "step":
        d = 80.0 * 0.5 * (1 - np.cos(np.pi * np.clip((s - 600.0) / 1500.0, 0, 1)))  # the synth's step
    else:
        raise ValueError(kind)
    psi = np.degrees(np.arctan(np.gradient(d, s)))
    bias = np.convolve(rng.normal(0, noise_mm, n + 20), np.ones(5) / math.sqrt(5), mode="same")[:n]
    meas = [_m(d[i] + 0.5 * bias[i] + rng.normal(0, noise_mm * 0.8), psi[i] + rng.normal(0, heading_noise_deg))
            for i in range(n)]
    return t, d, psi, meas


def _rmse(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_non_adaptive_is_the_previous_filter() -> None:
    rng = np.random.default_rng(0)
    t, d, _, meas = _drive("steady", rng)
    cfg = FilterConfig(adaptive=False)
    new, old = OffsetFilter(cfg), _LegacyFilter(cfg)
    for i in range(len(t)):
        a = new.step(float(t[i]), meas[i], speed_mps=0.6).offset_mm
        b = old.step(float(t[i]), meas[i], 0.6)
        assert a == pytest.approx(b, abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_adaptive_beats_previous_filter_when_steady(seed: int) -> None:
    """Steady straight driving, where the previous filter was already good: the kinematic model smooths more
    (2.6–2.9 mm against 4.6–5.1 mm, raw 7.1–7.7 mm)."""
    rng = np.random.default_rng(seed)
    t, d, _, meas = _drive("steady", rng)
    new, old = OffsetFilter(), _LegacyFilter(FilterConfig())
    a = np.array([new.step(float(t[i]), meas[i], speed_mps=0.6).offset_mm for i in range(len(t))])
    b = np.array([old.step(float(t[i]), meas[i], 0.6) for i in range(len(t))])
    skip = 15
    assert _rmse(a[skip:] - d[skip:]) <= 0.8 * _rmse(b[skip:] - d[skip:])


@pytest.mark.parametrize("kind", ["steady", "wander", "step"])
@pytest.mark.parametrize("seed", range(3))
def test_never_worse_than_raw(kind: str, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    t, d, _, meas = _drive(kind, rng)
    f = OffsetFilter()
    out = np.array([f.step(float(t[i]), meas[i], speed_mps=0.6).offset_mm for i in range(len(t))])
    raw = np.array([m.offset_mm for m in meas])
    assert np.all(np.isfinite(out))
    assert _rmse(out - d) <= _rmse(raw - d)


def test_wander_faster_than_the_previous_filter_expects() -> None:
    """Wander faster than the nominal process noise (3 m/s, heading swinging ±5° within a second): the previous
    filter gates the measurements out and loses the row; the bank follows, no worse than raw."""
    rng = np.random.default_rng(7)
    t, d, _, meas = _drive("wander", rng, v_mps=3.0, noise_mm=4.0, heading_noise_deg=0.1)
    raw = np.array([m.offset_mm for m in meas])
    old = OffsetFilter(FilterConfig(adaptive=False))
    new = OffsetFilter()
    o = np.array([old.step(float(t[i]), meas[i], speed_mps=3.0).offset_mm for i in range(len(t))])
    n = np.array([new.step(float(t[i]), meas[i], speed_mps=3.0).offset_mm for i in range(len(t))])
    assert np.all(np.isfinite(n))
    assert _rmse(n - d) <= _rmse(raw - d)
    assert not np.all(np.isfinite(o)) or _rmse(n - d) < _rmse(o - d)


def test_measurement_noise_adapts_within_bounds() -> None:
    rng = np.random.default_rng(1)
    cfg = FilterConfig()
    f = OffsetFilter(cfg)
    for i in range(300):
        f.step(i / 30, _m(rng.normal(0, 40.0), rng.normal(0, 0.4)), speed_mps=0.5)  # 3× the nominal noise
    assert f.noise_scale[0] > 2.0
    assert cfg.adapt_min <= f.noise_scale.min() and f.noise_scale.max() <= cfg.adapt_max
    f.step(10.0, _m(float("nan")))  # garbage does not poison the estimate
    assert np.all(np.isfinite(f.noise_scale))


def test_model_probabilities_and_output_fields() -> None:
    f = OffsetFilter()
    out = f.step(0.0, _m(10.0))
    assert out.state == TRACKING and out.model in MODELS
    assert f.mu.shape == (len(MODELS),) and f.mu.sum() == pytest.approx(1.0)
    lost = OffsetFilter().step(0.0, None)
    assert lost.state == LOST and lost.model == "" and math.isnan(lost.curvature_1pm)


def test_curvature_tracker_averages_frames_and_resets_when_lost() -> None:
    rng = np.random.default_rng(2)
    f = OffsetFilter(FilterConfig(max_coast_s=0.5))
    for i in range(60):
        f.step(i / 15, _m(20.0, kappa=0.005 + rng.normal(0, 0.004), kappa_std=0.004), speed_mps=2.0)
    k, sd = f.curvature_prior()
    assert k == pytest.approx(0.005, abs=0.002) and sd < 0.003
    assert f.step(4.0, _m(20.0)).curvature_1pm == pytest.approx(k, abs=1e-3)
    for i in range(1, 15):
        out = f.step(4.0 + i / 15, None)
    assert out.state == LOST and f.curvature_prior() is None


def test_curvature_model_follows_an_unsteered_bend() -> None:
    """An unsteered tractor on a bend: the heading drifts by κ·V per second; the bank follows it."""
    v, kappa = 4.0, 0.01  # m/s, 1/m
    f = OffsetFilter()
    psi = 0.0
    d = 0.0
    errs = []
    rng = np.random.default_rng(3)
    for i in range(150):
        t = i / 15
        step = v * 1000.0 / 15
        d += step * math.radians(psi)
        psi -= math.degrees(kappa / 1000.0 * step)
        out = f.step(t, _m(d + rng.normal(0, 3), psi + rng.normal(0, 0.1), kappa=kappa, kappa_std=0.002),
                     speed_mps=v)
        if i > 30:
            errs.append(out.offset_mm - d)
    assert _rmse(errs) < 6.0


def test_delay_compensation_follows_the_curve() -> None:
    from cropline.detect.base import Detections
    from cropline.offset.filter import FilterOutput
    from cropline.offset.handoff import HandOff
    from cropline.offset.pipeline import FrameResult

    out = FilterOutput(TRACKING, 10.0, 1.0, 2.0, 0.9, True, "ok", curvature_1pm=0.004)
    res = FrameResult(0, 0.0, "ok", Detections.empty(("maize",)), None, None, None, out, None, {"fit": 1.0})
    hand = HandOff(None, speed_mps=2.0, delay_compensation=True, view_lookahead_mm=5000.0)
    msg = hand.message(res)
    expected = 10.0 + 5000.0 * math.tan(math.radians(1.0)) - 0.5 * 0.004e-3 * 5000.0**2
    assert msg.offset_mm == pytest.approx(expected, abs=0.1)


# --- measurements that carry the row fit's covariance (as the ground-plane pipeline's do) ---------------------

def _fit_meas(offset: float, heading: float, *, pivot_mm: float, lat_std: float, slope_std_deg: float,
              curvature: float = 0.0, kappa: float = math.nan, kappa_std: float = math.nan) -> OffsetMeasurement:
    """A measurement whose error model is a row fit's: the lateral position at the points' centre (``pivot_mm``
    ahead of the implement) and the slope are independent; the offset at the implement is their extrapolation."""
    b = math.radians(slope_std_deg)
    o_std = math.hypot(lat_std, pivot_mm * b)
    return OffsetMeasurement(offset, heading, 0.9, 20, 3, 10.0, curvature_1pm=curvature,
                             curvature_data_1pm=kappa, curvature_data_std_1pm=kappa_std, offset_std_mm=o_std,
                             heading_std_deg=slope_std_deg, offset_heading_corr=-pivot_mm * b / o_std)


def _kinematic_drive(rng: np.random.Generator, v_mps: float, n: int = 150, fps: float = 15.0,
                     lever_mm: float = -1500.0, pivot_mm: float = 5000.0, lat_std: float = 2.0,
                     slope_std_deg: float = 0.1, colour: float = 0.0, kappa_1pm: float = 0.0,
                     steer: bool = True):
    """A tractor weaving along a row (heading a sine in distance, or unsteered on a bend of curvature
    ``kappa_1pm``): ``(t, truth offset at the implement, truth heading, measurements)``. The implement is
    ``lever_mm`` ahead of the origin; measurement errors have the fit's structure, with an AR(1) part of
    correlation ``colour`` from frame to frame (the same plants stay in view)."""
    t = np.arange(n) / fps
    s = v_mps * t  # metres travelled
    if steer:
        psi = 3.0 * np.sin(2 * np.pi * s / 6.0)  # degrees: 3° over a 6 m period
    else:
        psi = 1.0 - np.degrees(kappa_1pm * s)  # unsteered: the row turns away under the tractor
    x = 20.0 + np.concatenate(([0.0], np.cumsum(np.diff(s) * 1000.0 * np.radians(0.5 * (psi[1:] + psi[:-1])))))
    d = x + lever_mm * np.radians(psi)
    e_c, e_b = np.zeros(n), np.zeros(n)
    for i in range(n):
        w_c, w_b = rng.normal(0, lat_std), rng.normal(0, slope_std_deg)
        e_c[i] = colour * e_c[i - 1] + math.sqrt(1 - colour**2) * w_c if i else w_c
        e_b[i] = colour * e_b[i - 1] + math.sqrt(1 - colour**2) * w_b if i else w_b
    meas = [_fit_meas(d[i] + e_c[i] + pivot_mm * math.radians(e_b[i]), psi[i] - e_b[i], pivot_mm=pivot_mm,
                      lat_std=lat_std, slope_std_deg=slope_std_deg, curvature=kappa_1pm,
                      kappa=kappa_1pm + rng.normal(0, 0.001), kappa_std=0.001)
            for i in range(n)]
    return t, d, psi, meas


@pytest.mark.parametrize("v_mps", [0.43, 1.4, 4.2])
@pytest.mark.parametrize("colour", [0.0, 0.7])
@pytest.mark.parametrize("seed", range(3))
def test_fit_measurements_never_worse_than_raw(v_mps: float, colour: float, seed: int) -> None:
    """Known truth, the fit's error structure (offset error = lateral error + 5 m × slope error), a weaving
    tractor at 1.56, 5 and 15 km/h, white or time-correlated errors: the filtered offset and heading are never
    worse than the raw ones, and clearly better when the errors are white."""
    rng = np.random.default_rng(10 * seed + int(10 * v_mps))
    t, d, psi, meas = _kinematic_drive(rng, v_mps, colour=colour)
    f = OffsetFilter(lever_arm_mm=-1500.0)
    outs = [f.step(float(t[i]), meas[i], speed_mps=v_mps) for i in range(len(t))]
    off = np.array([o.offset_mm for o in outs])
    head = np.array([o.heading_deg for o in outs])
    raw_o = np.array([m.offset_mm for m in meas])
    raw_h = np.array([m.heading_deg for m in meas])
    assert all(o.state == TRACKING for o in outs)
    assert _rmse(off - d) <= _rmse(raw_o - d)
    assert _rmse(head - psi) <= _rmse(raw_h - psi)
    if colour == 0.0:
        assert _rmse(off - d) <= 0.7 * _rmse(raw_o - d)


def test_heading_error_is_not_taken_for_offset() -> None:
    """The offset at an implement 5 m behind the plants' centre inherits 5 m × the slope error: with the fit's
    correlation the filter removes most of it; treating the two errors as independent it cannot."""
    errs = {}
    for correlated in (True, False):
        rng = np.random.default_rng(5)
        t, d, _, meas = _kinematic_drive(rng, 1.4)
        if not correlated:
            meas = [replace(m, offset_heading_corr=0.0) for m in meas]
        f = OffsetFilter(lever_arm_mm=-1500.0)
        out = np.array([f.step(float(t[i]), meas[i], speed_mps=1.4).offset_mm for i in range(len(t))])
        errs[correlated] = _rmse(out[15:] - d[15:])
    assert errs[True] < 0.8 * errs[False]


def test_a_line_on_a_bend_is_doubted_until_the_curve_comes() -> None:
    """A far-looking camera's first frames on a 500 m bend: the fit took a line, which at an implement 6 m behind
    the plants' centre is ½·κ·L² = 36 mm off (and κ·L = 0.69° in heading); then the curve is chosen. The filter
    follows the curve within a few frames instead of averaging the bad start in."""
    rng = np.random.default_rng(3)
    kappa, pivot = 0.002, 6000.0
    t, d, psi, meas = _kinematic_drive(rng, 1.4, n=45, pivot_mm=pivot, kappa_1pm=kappa)
    bias_o, bias_h = 0.5 * kappa * (pivot / 1000.0) ** 2 * 1000.0, -math.degrees(kappa * pivot / 1000.0)
    meas = [replace(m, offset_mm=m.offset_mm + bias_o, heading_deg=m.heading_deg + bias_h, curvature_1pm=0.0)
            if i < 3 else m for i, m in enumerate(meas)]
    f = OffsetFilter(lever_arm_mm=-1500.0)
    out = np.array([f.step(float(t[i]), meas[i], speed_mps=1.4).offset_mm for i in range(len(t))])
    raw = np.array([m.offset_mm for m in meas])
    assert np.mean(raw[:3] - d[:3]) > 25.0
    assert abs(np.mean(out[8:] - d[8:])) < 3.0  # the bad start is not averaged in
    assert _rmse(out[8:] - d[8:]) < 0.7 * _rmse(raw[8:] - d[8:])
    assert _rmse(out - d) <= _rmse(raw - d)


def test_steering_state_recovers_the_bend() -> None:
    """An unsteered tractor on a 200 m bend: the heading relative to the row turns by −κ per metre, which the
    filter's steering state ``c`` (deg/m) recovers; the curvature tracker recovers κ."""
    rng = np.random.default_rng(8)
    kappa = 0.005
    t, d, _, meas = _kinematic_drive(rng, 2.0, n=150, kappa_1pm=kappa, steer=False)
    f = OffsetFilter(lever_arm_mm=-1500.0)
    outs, steer = [], []
    for i in range(len(t)):
        outs.append(f.step(float(t[i]), meas[i], speed_mps=2.0))
        steer.append(f.x[2])
    assert np.mean(steer[50:]) == pytest.approx(-math.degrees(kappa), rel=0.1)  # −0.29 deg/m
    assert outs[-1].curvature_1pm == pytest.approx(kappa, abs=1e-3)
    off = np.array([o.offset_mm for o in outs])
    raw = np.array([m.offset_mm for m in meas])
    assert _rmse(off[30:] - d[30:]) < 0.6 * _rmse(raw[30:] - d[30:])


@pytest.mark.parametrize(("radius_m", "speed_mps"), [(200.0, 4.17), (-200.0, 4.17), (500.0, 1.4)])
def test_an_implement_behind_the_origin_in_a_steady_bend_has_a_steady_offset(radius_m: float, speed_mps: float) -> None:
    """A tractor following a bend exactly, the implement 1.5 m behind it 50 mm right of the row: its relative
    heading is the constant ``−κ·L`` and its offset the constant 50 mm. Measured exactly (with a fit's stated
    noise), the filter must say 50 mm; without the row's own turn in the motion model it drifted by ``κ·L·s`` a
    frame and settled 2 mm off (R 200 m at 15 km/h)."""
    kappa, lever = 1.0 / radius_m, -1500.0
    psi = math.degrees(-kappa * lever / 1000.0)
    f = OffsetFilter(lever_arm_mm=lever)
    lh = 4000.0 * math.pi / 180.0  # a fit whose points' centre is 4 m ahead of the implement
    sd_o, sd_h = math.hypot(3.0, lh * 0.03), 0.03
    m = replace(_m(50.0, psi, kappa=kappa, kappa_std=1e-4), curvature_1pm=kappa, offset_std_mm=sd_o,
                heading_std_deg=sd_h, offset_heading_corr=lh * sd_h / sd_o)
    errs = [f.step(i / 15, m, speed_mps=speed_mps).offset_mm - 50.0 for i in range(60)]
    assert max(abs(e) for e in errs[10:]) < 0.2


def test_a_coasting_heading_beyond_the_fits_search_range_is_a_lost_row() -> None:
    """Coasting extrapolates the steering rate. Measurements that turned fast (here 1° a frame at 4 m/s) leave
    a rate that, unchecked, ran the heading past anything the row fit searches (±20°): the fit, told to look
    there, put the target on the next row. Beyond ``max_heading_deg`` the row is reported lost instead.

    The last four measurements here outrun the track (rejected), which with the challenge on drops it at the
    third: that mechanism is tested on its own above, so it is off here."""
    f = OffsetFilter(FilterConfig(challenge_count=10**6))
    for i in range(15):
        f.step(i / 15, _m(10.0 * i, heading=1.0 * i), speed_mps=4.0)
    outs = [f.step(1.0 + i / 15, None, speed_mps=4.0) for i in range(1, 14)]
    coasting = [o for o in outs if o.state == COASTING]
    assert coasting and all(abs(o.heading_deg) <= 20.0 for o in coasting)
    assert outs[-1].state == LOST and "beyond" in next(o.reason for o in outs if o.state == LOST)
    assert any(o.state == LOST for o in outs[:12])  # before the 1-s coast limit ran out
    wide = OffsetFilter(FilterConfig(max_heading_deg=90.0, challenge_count=10**6))  # the check off: the old one
    for i in range(15):
        wide.step(i / 15, _m(10.0 * i, heading=1.0 * i), speed_mps=4.0)
    headings = [wide.step(1.0 + i / 15, None, speed_mps=4.0).heading_deg for i in range(1, 12)]
    assert max(abs(h) for h in headings) > 20.0


def test_a_track_started_on_weak_frames_gives_way_to_consistent_measurements() -> None:
    """A V1 drive of the look sweep: the track started on weak frames 110–170 mm off, coasted on their lateral
    rate, rejected a second of confident measurements of the true row and drifted into the gate of the
    neighbouring row. Three confident measurements in a row that agree with each other now drop it (the fit
    that made them was told to look near the track), and the next one starts a new track."""
    def run(cfg: FilterConfig) -> list:
        f = OffsetFilter(cfg, row_spacing_mm=600.0)
        f.step(0.0, _m(150.0, conf=0.26), speed_mps=1.39)
        f.step(1 / 15, _m(200.0, heading=2.0, conf=0.26), speed_mps=1.39)
        return [f.step((2 + i) / 15, _m(5.0 + (i % 3), conf=0.8), speed_mps=1.39) for i in range(15)]

    outs = run(FilterConfig())
    drop = next(i for i, o in enumerate(outs) if "agreed with each other" in o.reason)
    assert drop == 2 and outs[drop].state == LOST and math.isnan(outs[drop].offset_mm)  # the third agreeing one
    assert all(o.state == TRACKING and abs(o.offset_mm - 6.0) < 5.0 for o in outs[drop + 1:])
    assert not any(o.accepted for o in outs[:drop + 1])
    old = run(FilterConfig(challenge_count=10**6))  # the challenge off: the old behaviour
    assert not any(o.accepted for o in old[:8]) and all(o.offset_mm > 170.0 for o in old[:8])
    # replacing a track asks for more than starting one: measurements below challenge_confidence only coast it
    unsure = run(FilterConfig(challenge_confidence=0.81))
    assert not any(o.state == LOST for o in unsure) and not any(o.accepted for o in unsure[:8])


def test_no_drop_when_the_rejected_measurements_disagree_or_the_track_is_confirmed() -> None:
    f = OffsetFilter(row_spacing_mm=600.0)
    for i in range(30):
        f.step(i / 30, _m(20.0), speed_mps=1.0)
    # phantoms that disagree with each other (a row to either side, then a wild one): rejected, never a restart
    for i, z in enumerate([-580.0, 620.0, 300.0, -300.0]):
        out = f.step(1.0 + i / 30, _m(z), speed_mps=1.0)
        assert not out.accepted and out.state == COASTING
    # the same phantom twice, then a measurement of the track: the chain is broken, the track stays
    f.step(1.2, _m(20.0), speed_mps=1.0)
    for i, z in enumerate([-580.0, -580.0, 20.0, -580.0, -580.0]):
        out = f.step(1.3 + i / 30, _m(z), speed_mps=1.0)
        assert out.state in (TRACKING, COASTING)
    assert out.state == COASTING and out.offset_mm == pytest.approx(20.0, abs=3.0)


def test_a_curvature_the_fit_would_not_believe_is_not_tracked() -> None:
    f = OffsetFilter()
    f.step(0.0, _m(20.0, kappa=-0.07, kappa_std=0.004), speed_mps=1.4)  # a 14 m radius: specks, not rows
    assert f.curvature_prior() is None
    f.step(1 / 15, _m(20.0, kappa=0.004, kappa_std=0.002), speed_mps=1.4)
    assert f.curvature_prior()[0] == pytest.approx(0.004)


def _fitted(offset: float, std_mm: float = 3.0) -> OffsetMeasurement:
    return OffsetMeasurement(offset, 0.0, 0.8, 10, 3, 10.0, offset_std_mm=std_mm, heading_std_deg=0.1,
                             offset_heading_corr=0.0)


@pytest.mark.parametrize(("speed_mps", "fps", "expect"), [
    (1.39, 30.0, "one frame"),   # 46 mm a frame: six frames see the same plants
    (0.0, 30.0, "one frame"),    # standing still: more frames of the same plants say nothing new
    (4.17, 15.0, "kalman"),      # 278 mm a frame, near the correlation length: P, barely inflated
    (None, 30.0, "kalman"),      # no speed: the distance is unknown, P stands
])
def test_the_stated_error_counts_frames_of_the_same_plants_once(speed_mps, fps: float, expect: str) -> None:
    """A row fit of 3 mm, repeated over the same plants, is not known to 3/√N mm: the base look's drives put
    the offset 4–10 mm off where the filter stated 1.2–2 mm (55 % of the look sweep's frames within 2σ)."""
    def run(cfg: FilterConfig):
        f = OffsetFilter(cfg)
        for i in range(90):
            out = f.step(i / fps, _fitted(20.0), speed_mps=speed_mps)
        return out, math.sqrt(f.p[0, 0])

    out, kalman = run(FilterConfig(systematic_offset_mm=0.0))  # the floor apart (the next test)
    assert kalman < 2.5  # what P says after 90 frames, below the one frame's 3 mm
    if expect == "one frame":
        assert out.offset_std_mm == pytest.approx(3.0, rel=1e-6)
    else:
        assert kalman <= out.offset_std_mm <= 1.1 * kalman
    off, kalman_off = run(FilterConfig(error_correlation_mm=0.0, systematic_offset_mm=0.0))  # the inflation off: P alone, as before
    assert off.offset_std_mm == pytest.approx(kalman_off) and off.offset_mm == pytest.approx(out.offset_mm)


def test_the_stated_error_holds_an_error_every_frame_shares() -> None:
    """Every frame of a drive 9 mm off (the look sweep's d435 base drive settled there, stating 2.3 mm): no count
    of frames shows that error, so the stated error carries it as a floor, and the estimate does not move."""
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 1.0, 120)
    def run(cfg: FilterConfig):
        f = OffsetFilter(cfg)
        for i in range(120):
            out = f.step(i / 30.0, _fitted(20.0 - 9.0 + noise[i], std_mm=2.3), speed_mps=1.39)
        return out

    old, new = run(FilterConfig(systematic_offset_mm=0.0)), run(FilterConfig())
    assert new.offset_mm == old.offset_mm  # the estimate is unchanged to the bit
    err = abs(new.offset_mm - 20.0)
    assert err > 2.0 * old.offset_std_mm  # without the floor the truth lies far outside 2σ
    assert err <= 2.0 * new.offset_std_mm
    assert new.offset_std_mm == pytest.approx(math.hypot(old.offset_std_mm, 5.0), rel=1e-9)
