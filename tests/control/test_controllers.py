"""The controller side: PID, valve mappings and the second paper's setpoint rule."""

from __future__ import annotations

import math

import pytest

from cropline.control.pid import PAPER_KD, PAPER_KI, PAPER_KP, Pid, PidConfig
from cropline.control.protocol import ValveState
from cropline.control.setpoint import DeadbandRateLimiter, RateRule
from cropline.control.valve import ProportionalConfig, ProportionalValveMapper, RelayConfig, RelayValveMapper


def test_paper_gains_are_the_defaults() -> None:
    c = PidConfig()
    assert (c.kp, c.ki, c.kd) == (PAPER_KP, PAPER_KI, PAPER_KD) == (6.82, 0.35, 0.04)


def test_pid_terms_and_units() -> None:
    pid = Pid(PidConfig(kp=2.0, ki=0.5, kd=0.0), period_s=0.1)
    assert pid.update(10.0, 0.0) == pytest.approx(2.0 * 10 + 0.5 * 10 * 0.1)  # % from mm and mm·s
    pid = Pid(PidConfig(kp=0.0, ki=0.0, kd=1.0, derivative_filter_s=0.0), period_s=0.1)
    pid.update(0.0, 0.0)
    assert pid.update(0.0, 1.0) == pytest.approx(-10.0)  # derivative on the measurement: 10 mm/s × 1 %·s/mm


def test_pid_anti_windup_stops_the_integral_while_saturated() -> None:
    pid = Pid(PidConfig(kp=10.0, ki=5.0, kd=0.0), period_s=0.01)
    for _ in range(1000):
        out = pid.update(100.0, 0.0)  # 100 mm error: output pinned at 100 %
    assert out == 100.0
    assert pid.integral_pct == 0.0  # no windup: it never integrated while saturated
    free = Pid(PidConfig(kp=0.0, ki=5.0, kd=0.0, integral_limit_pct=1e9, output_limit_pct=1e9), period_s=0.01)
    for _ in range(1000):
        free.update(100.0, 0.0)
    assert free.integral_pct == pytest.approx(5.0 * 100 * 10.0)


def test_relay_deadband_hysteresis_and_min_pulse() -> None:
    m = RelayValveMapper(RelayConfig(on_pct=10.0, off_pct=4.0, min_pulse_s=0.05))
    assert m.update(9.9, 0.00) == ValveState.NEUTRAL
    assert m.update(10.0, 0.01) == ValveState.EXTEND
    assert m.update(5.0, 0.06) == ValveState.EXTEND  # inside the hysteresis: stays on
    assert m.update(3.9, 0.07) == ValveState.NEUTRAL
    assert m.update(-50.0, 0.08) == ValveState.RETRACT
    assert m.update(0.0, 0.10) == ValveState.RETRACT  # minimum pulse 50 ms not over yet
    assert m.update(0.0, 0.13) == ValveState.NEUTRAL
    assert m.force_neutral(0.131) == ValveState.NEUTRAL


def test_relay_min_neutral_before_reversing() -> None:
    m = RelayValveMapper(RelayConfig(on_pct=5.0, off_pct=5.0, min_neutral_s=0.1))
    assert m.update(50.0, 0.0) == ValveState.EXTEND
    assert m.update(-50.0, 0.01) == ValveState.NEUTRAL
    assert m.update(-50.0, 0.05) == ValveState.NEUTRAL  # would slam straight into retract
    assert m.update(-50.0, 0.12) == ValveState.RETRACT


def test_relay_pwm_duty_grows_with_command() -> None:
    cfg = RelayConfig(on_pct=10.0, off_pct=1.0, min_pulse_s=0.02, pwm_full_pct=50.0, pwm_period_s=0.1)

    def duty(command: float) -> float:
        m = RelayValveMapper(cfg)
        on = sum(m.update(command, k * 0.001) != ValveState.NEUTRAL for k in range(1000))
        return on / 1000

    d_low, d_mid, d_full = duty(12.0), duty(30.0), duty(60.0)
    assert 0.2 <= d_low < d_mid < d_full == 1.0
    assert d_mid == pytest.approx(0.2 + 0.8 * (30 - 10) / 40, abs=0.02)


def test_proportional_mapping() -> None:
    m = ProportionalValveMapper(ProportionalConfig(deadzone_compensation=0.05, threshold_pct=1.0))
    assert m.update(0.5) == 0.0
    assert m.update(50.0) == pytest.approx(0.55)
    assert m.update(-200.0) == -1.0


def test_paper_rate_rule() -> None:
    rule = RateRule.paper_hitch_deg()
    assert rule.rate(30.0, 0.5) == pytest.approx(math.degrees(0.212))
    assert rule.rate(30.0, 0.8) == pytest.approx(math.degrees(0.151))
    assert rule.rate(30.0, 1.2) == pytest.approx(math.degrees(0.087))
    lim = DeadbandRateLimiter(RateRule(deadband=5.0, bands=((0.0, math.inf, 10.0, 10.0),), full_scale=30.0,
                                       approach_time_s=0.0))
    assert lim.update(4.0, 0.5, 0.1) == 0.0  # inside the 5° deadband: ignored
    out = [lim.update(20.0, 0.5, 0.1) for _ in range(30)]
    assert out[0] == pytest.approx(1.0) and out[9] == pytest.approx(10.0) and out[-1] == 20.0
