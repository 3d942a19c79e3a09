"""The speed-source relay cylinder and the four-bar hitch (:mod:`cropline.sim.plant`), and the single-neuron PID
driving the hitch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.control.nnpid import NnPidConfig, SingleNeuronPid
from cropline.control.protocol import ValveState
from cropline.sim.plant import CylinderConfig, HitchConfig, HitchPlant, RelayCylinderPlant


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
