"""The simulator refuses runs that would take hours (``--speeds 0.0001``) instead of grinding through them."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from cropline.errors import InputError
from cropline.sim.field import PerceptionConfig, scenario
from cropline.sim.sim import LOOPS, MAX_SIM_DURATION_S, MAX_SIM_STEPS, check_run_bounds, run_field, sweep


@pytest.mark.parametrize(("speed_kmh", "words"), [(0.0001, "7200 s"), (0.01, "plant steps")])
def test_too_slow_runs_are_refused_at_once(speed_kmh: float, words: str) -> None:
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=words) as info:
        run_field(scenario("paper", speed_kmh), LOOPS["best"])
    assert time.perf_counter() - t0 < 1.0
    assert f"{speed_kmh:g} km/h" in str(info.value)  # the value, next to the bound


def test_sweep_checks_every_speed_before_the_first_run() -> None:
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="0.0001 km/h"):
        sweep([2.25, 0.0001], [LOOPS["paper"]], runs=1, base=scenario("paper", 2.25))
    assert time.perf_counter() - t0 < 1.0


def test_bounds() -> None:
    assert MAX_SIM_DURATION_S == 7200 and MAX_SIM_STEPS == 10_000_000
    check_run_bounds(scenario("paper", 0.63))  # the paper's slowest speed: 114 s
    with pytest.raises(InputError, match="perception frames"):
        check_run_bounds(scenario("paper", 0.63), replace(PerceptionConfig(), frame_rate_hz=1e6))
    with pytest.raises(InputError, match="run length"):
        check_run_bounds(scenario("paper", 2.25), run_length_m=float("nan"))
