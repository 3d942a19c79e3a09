"""``benchmarks/offset_gain.py``: the settled error of a run and the gain slope over drives."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from offset_gain import settled_error_mm, slope  # noqa: E402


def test_the_slope_recovers_a_gain_error_and_its_spread() -> None:
    """A pipeline that reports 93 % of every offset, plus a 2 mm bias and noise: slope −0.07 within its s.e."""
    rng = np.random.default_rng(0)
    x = np.repeat([-150.0, -75.0, 0.0, 75.0, 150.0], 4)
    y = 2.0 - 0.07 * x + rng.normal(0.0, 1.0, len(x))
    b, se, a = slope(x, y)
    assert abs(b + 0.07) < 3 * se and 0 < se < 0.01
    assert a == pytest.approx(2.0, abs=1.0)
    assert all(np.isnan(v) for v in slope(np.zeros(5), y[:5]))  # one offset only: no slope


def test_the_settled_error_skips_the_first_quarter(tmp_path: Path) -> None:
    """The first quarter (the filter and the map filling) is left out; frames without a raw offset are skipped."""
    drive, run = tmp_path / "drive", tmp_path / "run"
    drive.mkdir(), run.mkdir()
    (drive / "ground_truth.csv").write_text("frame,offset_mm\n" + "".join(f"{i},100\n" for i in range(8)))
    raw = [160, 150, 104, 104, 104, "", 104, 104]  # 8 frames, one empty: 7 measured, the last 6 settled
    (run / "offsets.csv").write_text("frame,raw_offset_mm\n" + "".join(f"{i},{v}\n" for i, v in enumerate(raw)))
    err, truth = settled_error_mm(run, drive)
    assert truth == 100.0
    assert err == pytest.approx((50 + 4 * 5) / 6)  # frames 1..7 without 5: errors 50, 4, 4, 4, 4, 4
