"""What the second paper's step test can and cannot tell apart, on a hitch with the paper's rod speed."""

from __future__ import annotations

import math

from cropline.control.nnpid import NnPidConfig
from cropline.sim.steptest import PAPER_ROD_HITCH, run_step_test

TARGETS = (20.0,)


def test_a_plain_pid_passes_the_papers_figures_too_so_the_test_cannot_tell_them_apart() -> None:
    for controller in ("pid", "nnpid"):
        r = run_step_test(controller, speed_mps=0.7, targets_deg=TARGETS, hitch=PAPER_ROD_HITCH, duration_s=8.0)
        assert r.max_steady_state_error_deg < 0.932 and r.mean_steady_state_error_deg < 0.9, controller


def test_the_low_overshoot_comes_from_the_integral_band_not_the_neuron() -> None:
    kw = dict(speed_mps=0.7, targets_deg=TARGETS, hitch=PAPER_ROD_HITCH, duration_s=8.0)
    banded = run_step_test("nnpid", **kw)
    unbanded = run_step_test("nnpid", nnpid=NnPidConfig(integral_band=math.inf), **kw)
    assert banded.max_overshoot_pct < 1.0 < unbanded.max_overshoot_pct
