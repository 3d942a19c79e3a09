"""The force-based side-shift: stick-slip, centre types, relief, proportional valve."""

from __future__ import annotations

import pytest

from cropline.sim.plant import SideShiftConfig, SideShiftPlant


def _run(plant: SideShiftPlant, command: float, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.001))):
        plant.step(command, 0.001)


def test_a_force_below_the_breakaway_moves_nothing() -> None:
    p = SideShiftPlant(SideShiftConfig(centre="float", static_friction_n=600.0, kinetic_friction_n=400.0))
    p.side_load_n = 590.0
    _run(p, 0.0, 1.0)
    assert p.position_mm == 75.0 and p.velocity_mm_s == 0.0
    p.side_load_n = 700.0  # above the breakaway: it slips
    _run(p, 0.0, 0.2)
    assert p.position_mm > 75.5


def test_closed_centre_holds_against_the_soil_load_float_does_not() -> None:
    held = SideShiftPlant(SideShiftConfig(centre="closed"))
    free = SideShiftPlant(SideShiftConfig(centre="float"))
    for p in (held, free):
        p.side_load_n = 1500.0
        _run(p, 0.0, 1.0)
    assert abs(held.position_mm - 75.0) < 0.5
    assert free.position_mm > 100.0


def test_relay_speed_is_flow_over_area_and_a_flow_control_valve_limits_it() -> None:
    fast = SideShiftPlant(SideShiftConfig(supply_flow_lpm=40.0))
    slow = SideShiftPlant(SideShiftConfig(supply_flow_lpm=40.0, flow_control_lpm=6.0))
    for p in (fast, slow):
        _run(p, 1.0, 0.2)
    assert fast.velocity_mm_s == pytest.approx(SideShiftConfig(supply_flow_lpm=40.0).extend_speed_mm_s, rel=0.1)
    assert slow.velocity_mm_s == pytest.approx(SideShiftConfig(supply_flow_lpm=6.0).extend_speed_mm_s, rel=0.1)


def test_relief_pressure_stalls_the_rod_against_a_large_load() -> None:
    weak = SideShiftConfig(relief_mpa=0.2)  # 0.2 MPa on 1963 mm² is 393 N < 600 N breakaway
    p = SideShiftPlant(weak)
    _run(p, 1.0, 0.5)
    assert abs(p.position_mm - 75.0) < 0.01


def test_proportional_valve_meters_the_speed_and_has_a_deadzone() -> None:
    half = SideShiftPlant(SideShiftConfig(valve="proportional", supply_flow_lpm=20.0))
    dead = SideShiftPlant(SideShiftConfig(valve="proportional", supply_flow_lpm=20.0, deadzone=0.05))
    _run(half, 0.525, 0.3)
    _run(dead, 0.04, 0.3)
    full = SideShiftConfig(supply_flow_lpm=20.0).extend_speed_mm_s
    assert half.velocity_mm_s == pytest.approx(0.5 * full, rel=0.1)
    assert abs(dead.position_mm - 75.0) < 0.01


def test_faults_are_scored_on_the_spool_and_the_rod_over_the_whole_window() -> None:
    from cropline.sim.faults import Fault
    from cropline.sim.field import scenario
    from cropline.sim.sim import BEST_LOOP, run_field

    faults = [Fault.parse("stop@3-4.5"), Fault.parse("nan@6")]
    r = run_field(scenario("paper", 2.25, run_length_m=5.0), BEST_LOOP, seed=0, faults=faults,
                  cylinder=SideShiftConfig(centre="closed"))
    for c in r.fault_checks:
        assert c.passed, c.detail
        assert "spool neutral" in c.detail and "travel" in c.detail
    # a float centre under a steady soil load lets the frame drift while "neutral": the rod check catches it
    r = run_field(scenario("paper", 2.25, run_length_m=5.0), BEST_LOOP, seed=0, faults=faults[:1],
                  cylinder=SideShiftConfig(centre="float", soil_load_mean_n=1500.0, soil_load_sigma_n=0.0))
    assert not r.fault_checks[0].passed and "moving" in r.fault_checks[0].detail
