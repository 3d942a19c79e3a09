"""PID, single-neuron PID, valve mappings, setpoint rule, and the plants they drive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.control.nnpid import NnPidConfig, SingleNeuronPid
from cropline.control.pid import PAPER_KD, PAPER_KI, PAPER_KP, Pid, PidConfig
from cropline.control.protocol import ValveState
from cropline.control.setpoint import DeadbandRateLimiter, RateRule
from cropline.control.valve import ProportionalConfig, ProportionalValveMapper, RelayConfig, RelayValveMapper
from cropline.sim.plant import CylinderConfig, HitchConfig, HitchPlant, RelayCylinderPlant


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


def test_cylinder_speeds_follow_flow_over_area() -> None:
    c = CylinderConfig()
    assert c.extend_speed_mm_s == pytest.approx(6e6 / 60 / (math.pi / 4 * 50**2))  # 50.9 mm/s
    assert c.retract_speed_mm_s == pytest.approx(6e6 / 60 / (math.pi / 4 * (50**2 - 25**2)))  # 67.9 mm/s
    p = RelayCylinderPlant(c)
    for _ in range(1000):
        p.step(ValveState.EXTEND, 0.001)
    # 1 s: 40 ms switching delay, then a 30 ms lag → 50.9 × (1 − 0.04 − 0.03) ≈ 47.3 mm
    assert p.position_mm - 75.0 == pytest.approx(c.extend_speed_mm_s * (1 - 0.04 - 0.03), abs=0.5)


def test_cylinder_switching_delay_and_stroke_ends() -> None:
    p = RelayCylinderPlant(CylinderConfig(switch_on_delay_s=0.04, flow_time_constant_s=0.0))
    for _ in range(39):
        p.step(1, 0.001)
    assert p.position_mm == 75.0 and p.spool == ValveState.NEUTRAL
    p.step(1, 0.001)
    assert p.spool == ValveState.EXTEND
    for _ in range(5000):
        p.step(1, 0.001)
    assert p.position_mm == 150.0 and p.velocity_mm_s == 0.0
    with pytest.raises(ValueError):
        p.step(2, 0.001)


def test_cylinder_sensor_quantises_to_the_adc_step() -> None:
    p = RelayCylinderPlant(CylinderConfig(sensor_noise_mm=0.0))
    lsb = 150.0 / 4095
    reading = p.measure(np.random.default_rng(0))
    assert reading / lsb == pytest.approx(round(reading / lsb)) and abs(reading - 75.0) <= lsb / 2 + 1e-9


def test_hitch_kinematics_and_limits() -> None:
    h = HitchPlant(HitchConfig(), angle_deg=30.0)
    assert h.lateral_mm == pytest.approx(250.0)  # 500 mm × sin 30°
    h = HitchPlant(HitchConfig(spool_deadzone=0.0, centring_leak_per_s=0.0))
    for _ in range(10_000):
        h.step(1.0, 0.001)
    assert h.angle_deg == 30.0  # held at the swing limit
    h = HitchPlant(HitchConfig(centring_leak_per_s=0.0))
    for _ in range(1000):
        h.step(0.04, 0.001)  # inside the 5 % overlap: no flow
    assert abs(h.angle_deg) < 1e-9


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


def test_single_neuron_pid_drives_the_hitch_and_keeps_weights_positive() -> None:
    rng = np.random.default_rng(0)
    plant, nn = HitchPlant(), SingleNeuronPid(NnPidConfig())
    u = 0.0
    for k in range(8000):
        if k % 10 == 0:
            u = nn.update(20.0, plant.measure(rng))
        plant.step(u, 0.001)
    assert abs(plant.angle_deg - 20.0) < 0.3
    assert np.all(nn.weights >= NnPidConfig().min_weight)
    assert not np.allclose(nn.weights, NnPidConfig().weights)  # it did learn
