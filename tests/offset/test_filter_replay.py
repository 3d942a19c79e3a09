"""``benchmarks/filter_replay.py``: a replayed drive gives the filter's own outputs, and variants are scored."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import filter_replay  # noqa: E402

from cropline.offset.filter import FilterConfig, OffsetFilter  # noqa: E402
from cropline.offset.measure import OffsetMeasurement  # noqa: E402


def _record(seed: int = 0, frames: int = 60) -> tuple[dict, np.ndarray]:
    """A captured drive as ``capture`` writes it: 5 km/h, 15 fps, the implement 30 mm off a straight row, measured
    with 8 mm and 0.2° of white noise (every tenth frame missing), with its truth."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 15.0
    truth = np.full(frames, 30.0)
    calls = []
    for i in range(frames):
        m = None if i % 10 == 9 else OffsetMeasurement(
            offset_mm=float(truth[i] + rng.normal(0, 8.0)), heading_deg=float(rng.normal(0, 0.2)), confidence=0.9, n_points=20,
            n_rows=3, rms_mm=10.0)
        calls.append({"t_s": float(t[i]), "speed_mps": 5 / 3.6, "reason": "no rows",
                      "m": None if m is None else dataclasses.asdict(m)})
    # the file is JSON: NaN fields go through as NaN tokens and come back as floats
    rec = json.loads(json.dumps({"drive": "d435_still", "row_spacing_mm": 600.0, "lever_arm_mm": -1500.0,
                                 "calls": calls, "truth_offset_mm": [float(v) for v in truth]}))
    return rec, truth


def test_replay_is_the_filter_itself() -> None:
    rec, truth = _record()
    fil, raw = filter_replay.replay(rec, FilterConfig())
    f = OffsetFilter(FilterConfig(), row_spacing_mm=600.0, lever_arm_mm=-1500.0)
    expected = []
    for call, g in zip(rec["calls"], truth, strict=True):
        m = None if call["m"] is None else OffsetMeasurement(**call["m"])
        out = f.step(call["t_s"], m, speed_mps=call["speed_mps"], reason_if_none=call["reason"])
        if m is not None:
            expected.append(out.offset_mm - g)
    np.testing.assert_array_equal(fil, expected)
    assert len(raw) == 54  # the six frames without a measurement are not scored
    # white noise about a steady offset: the filter must beat the raw measurement here
    assert filter_replay._rms(fil) < 0.8 * filter_replay._rms(raw)


def test_score_and_table_per_camera() -> None:
    records = {"d435_a": _record(0)[0], "d435_b": _record(1)[0], "c1024_a": _record(2)[0]}
    rows = filter_replay.score(records, FilterConfig())
    assert set(rows) == set(records)
    line = filter_replay.summary_row("default", rows)
    assert line.startswith("| default | ") and line.count("|") == 4  # two cameras: c1024, d435
    assert "0 of 1" in line and "0 of 2" in line
    table = filter_replay.error_structure(records)
    assert "| c1024 | 1 |" in table and "| d435 | 2 |" in table


def test_set_parses_fields_and_refuses_unknown_ones() -> None:
    assert filter_replay._parse_set(["slip_process_mm=20", "fit_adapt=[1, 1]", "adaptive=false"]) == {
        "slip_process_mm": 20.0, "fit_adapt": (1, 1), "adaptive": False}
    with pytest.raises(SystemExit, match="no field 'slip'"):
        filter_replay._parse_set(["slip=3"])
