"""The adaptive IMM filter: the previous filter where that was good, never worse than raw, curvature tracked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.offset.filter import LOST, MODELS, TRACKING, FilterConfig, OffsetFilter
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
def test_adaptive_matches_previous_filter_when_steady(seed: int) -> None:
    """Steady straight driving, where the previous filter was already good: the bank stays within a tolerance."""
    rng = np.random.default_rng(seed)
    t, d, _, meas = _drive("steady", rng)
    new, old = OffsetFilter(), _LegacyFilter(FilterConfig())
    a = np.array([new.step(float(t[i]), meas[i], speed_mps=0.6).offset_mm for i in range(len(t))])
    b = np.array([old.step(float(t[i]), meas[i], 0.6) for i in range(len(t))])
    skip = 15
    assert _rmse(a[skip:] - b[skip:]) < 2.5  # mm between the two filters' outputs
    assert _rmse(a[skip:] - d[skip:]) <= 1.1 * _rmse(b[skip:] - d[skip:]) + 0.3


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
