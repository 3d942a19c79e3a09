"""GNSS and vision + GNSS fusion as offset sources of the simulator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cropline.sim.field import scenario
from cropline.sim.sim import LOOPS, run_field


def test_gnss_loop_tracks_to_the_receiver_and_map_error() -> None:
    f = scenario("drift", 5.0, run_length_m=12.0)
    gnss = run_field(f, LOOPS["gnss"], seed=1)
    assert np.isfinite(gnss.sent_offset_mm).all()
    assert gnss.rmse_mm < 35.0  # σ 12.5 mm receiver + 15 mm row-vs-map Gauss–Markov
    perfect = replace(LOOPS["gnss"], host=replace(LOOPS["gnss"].host, gnss_sigma_mm=0.0, gnss_map_sigma_mm=0.0))
    exact = run_field(f, perfect, seed=1)
    assert exact.rmse_mm < gnss.rmse_mm and exact.rmse_mm < 8.0


def test_fusion_loop_runs_and_stays_in_the_band_on_a_curve() -> None:
    r = run_field(scenario("curved500", 10.0, run_length_m=15.0, score_seen_ground_only=True), LOOPS["fusion"],
                  seed=2)
    assert r.within_band_pct > 85.0
