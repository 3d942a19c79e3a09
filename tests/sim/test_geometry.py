"""Curved and wavy rows, the rigid implement's off-tracking, and loops on them."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.sim.field import FieldConfig, make_path, scenario
from cropline.sim.noise import SYNTHETIC_FIT
from cropline.sim.sim import LOOPS, PerceptionConfig, run_field


def _path(**kw):
    return make_path(FieldConfig(speed_kmh=5.0, initial_offset_mm=0.0, **kw), np.random.default_rng(0))


def test_rigid_implement_off_tracks_inside_a_curve_by_l2_over_2r() -> None:
    p = _path(row_radius_m=200.0, implement_lever_mm=2000.0)
    assert p.offset_at_zero_shift_mm(10.0) == pytest.approx(-2000.0**2 / (2 * 200_000.0), abs=0.5)
    trailed = _path(row_radius_m=200.0)
    assert trailed.offset_at_zero_shift_mm(10.0) == pytest.approx(0.0, abs=0.5)


def test_the_camera_sees_the_curve_as_an_offset_of_d2_over_2r() -> None:
    p = _path(row_radius_m=500.0)
    assert p.camera_offset_mm(5.0, 6330.0) == pytest.approx(-6330.0**2 / (2 * 500_000.0), abs=1.0)
    # a camera on the implement frame (D = 1.5 m) sees far less of it
    assert p.camera_offset_mm(5.0, 1500.0) == pytest.approx(-1500.0**2 / (2 * 500_000.0), abs=0.5)


def test_wavy_row_moves_the_row_not_the_tractor() -> None:
    p = _path(row_wave_amplitude_mm=15.0, row_wave_length_m=10.0)
    assert np.ptp(p.y_row_mm) == pytest.approx(30.0, abs=0.5)
    assert np.ptp(p.y_tractor_mm) == 0.0


@pytest.mark.parametrize("sc", ["curved500"])
def test_world_loop_beats_the_paper_loop_on_a_curve_at_15_kmh(sc) -> None:
    f = scenario(sc, 15.0, run_length_m=15.0, score_seen_ground_only=True)
    perc = PerceptionConfig(error_model=SYNTHETIC_FIT)
    world = run_field(f, LOOPS["world"], perception=perc, seed=3)
    paper = run_field(f, LOOPS["paper"], perception=perc, seed=3)
    assert world.within_band_pct >= 90.0
    assert world.rmse_mm < 0.5 * paper.rmse_mm


def test_lower_link_sway_moves_the_implement_and_only_an_implement_camera_sees_it() -> None:
    cab = make_path(FieldConfig(speed_kmh=5.0, initial_offset_mm=0.0, sway_mm=8.0), np.random.default_rng(0))
    imp = make_path(FieldConfig(speed_kmh=5.0, initial_offset_mm=0.0, sway_mm=8.0, lookahead_mm=1500.0,
                                camera_mount="implement"), np.random.default_rng(0))
    assert np.std(cab.y_implement_mm - cab.y_tractor_mm) == pytest.approx(8.0, rel=0.3)
    x = 5.0
    sway = float(np.interp(x, cab.x_m, cab.sway_mm))
    assert abs(sway) > 0.5
    assert cab.camera_offset_mm(x, 6330.0) == pytest.approx(0.0, abs=1e-6)
    assert imp.camera_offset_mm(x, 1500.0) == pytest.approx(float(np.interp(x, imp.x_m, imp.sway_mm)), abs=1e-6)
