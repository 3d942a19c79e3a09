"""The turn between two frames from the plants both saw (cropline.rows.odometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cropline.rows.ground_map import move_points
from cropline.rows.odometry import turn_between


def _plants(seed: int, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = rng.integers(-4, 5, n)
    return np.column_stack((k * 600.0 + rng.normal(0, 12, n), rng.uniform(500, 12_000, n)))


@pytest.mark.parametrize(("turn_deg", "ds_mm"), [(0.0, 93.0), (0.15, 93.0), (-0.4, 278.0), (1.0, 30.0)])
def test_recovers_the_turn_from_noisy_plants_with_strays(turn_deg: float, ds_mm: float) -> None:
    """Seen again after the move, each plant with 5 mm of new noise; a fifth of the current points are new
    strays (weeds, split strips cut elsewhere) and a tenth of the old plants have left the view."""
    rng = np.random.default_rng(1)
    prev = _plants(0)
    cur = move_points(prev, ds_mm, math.radians(turn_deg)) + rng.normal(0, 5.0, prev.shape)
    cur = np.vstack((cur[30:], np.column_stack((rng.uniform(-2700, 2700, 60), rng.uniform(500, 12_000, 60)))))
    t = turn_between(prev, cur, ds_mm)
    assert t is not None and t.n_matches > 200
    assert math.degrees(t.dtheta_rad) == pytest.approx(turn_deg, abs=0.01)
    assert 0 < math.degrees(t.std_rad) < 0.01


def test_too_few_plants_seen_twice_give_no_turn() -> None:
    prev = _plants(2, n=40)
    far = prev + [0.0, 5000.0]  # nothing where the plants should be
    assert turn_between(prev, far, 93.0) is None
    assert turn_between(prev[:5], prev[:5], 93.0) is None
    assert turn_between(np.full((30, 2), np.nan), prev, 93.0) is None


_COORD = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.floats(-2e4, 2e4))


@settings(max_examples=150, deadline=None)
@given(prev=st.lists(st.tuples(_COORD, _COORD), max_size=40), cur=st.lists(st.tuples(_COORD, _COORD), max_size=40),
       ds=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 500)),
       guess=st.floats(allow_nan=True, allow_infinity=True))
def test_any_points_give_a_finite_turn_or_none(prev, cur, ds, guess) -> None:
    """Whatever the two frames hold (NaN, inf, 1e308, repeats, nothing), the turn is finite or absent, never an
    exception: it feeds the ground map, which must never stop a run."""
    t = turn_between(np.array(prev, dtype=np.float64).reshape(-1, 2), np.array(cur, dtype=np.float64).reshape(-1, 2),
                     ds, guess_rad=guess)
    assert t is None or (math.isfinite(t.dtheta_rad) and math.isfinite(t.std_rad) and t.n_matches >= 12)
