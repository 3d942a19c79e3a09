"""A run's statistics in bounded memory (cropline.offset.runstats) and the plot of a long run."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cropline.offset import run as run_module
from cropline.offset import runstats
from cropline.offset.run import CSV_COLUMNS, _read_plot_columns
from cropline.offset.runstats import RunningMoments, StreamQuantiles


def _fill(values) -> StreamQuantiles:
    q = StreamQuantiles()
    for v in values:
        q.add(float(v))
    return q


def test_quantiles_are_numpys_exactly_while_the_values_fit():
    values = np.random.default_rng(1).lognormal(2.0, 0.7, 5000)
    q = _fill(values)
    assert q.exact
    for p in (0.0, 0.5, 0.9, 0.99, 1.0):
        assert q.quantile(p) == np.percentile(values, 100 * p)
    assert q.mean == pytest.approx(values.mean(), rel=1e-12) and q.max == values.max()


@pytest.mark.parametrize("kind", ["lognormal", "with_zeros", "uniform"])
def test_quantiles_stay_within_a_quarter_percent_in_bounded_memory(monkeypatch, kind):
    monkeypatch.setattr(runstats, "EXACT_LIMIT", 1000)
    rng = np.random.default_rng(2)
    values = {"lognormal": rng.lognormal(2.0, 0.5, 20000),
              "with_zeros": np.concatenate([np.zeros(3000), rng.exponential(5.0, 17000)]),
              "uniform": rng.uniform(0.0, 100.0, 20000)}[kind]
    rng.shuffle(values)
    q = _fill(values)
    assert not q.exact and q._exact is None  # the values themselves are gone
    for p in (0.1, 0.5, 0.9, 0.99):
        exact = np.percentile(values, 100 * p)
        assert q.quantile(p) == pytest.approx(exact, rel=0.0026, abs=1e-9), p
    assert q.count == len(values) and q.max == values.max()
    assert q.mean == pytest.approx(values.mean(), rel=1e-12)


def test_nan_is_ignored_and_empty_is_nan():
    q = _fill([1.0, math.nan, 3.0])
    assert q.count == 2 and q.quantile(0.5) == 2.0
    assert math.isnan(StreamQuantiles().quantile(0.5)) and math.isnan(StreamQuantiles().mean)


def test_running_moments_match_numpy():
    values = np.random.default_rng(3).normal(-20.0, 7.0, 3000)
    m = RunningMoments()
    for v in values:
        m.add(float(v))
    assert m.mean == pytest.approx(values.mean(), abs=1e-9)
    assert m.std == pytest.approx(values.std(), rel=1e-10)
    assert m.diff_std == pytest.approx(np.std(np.diff(values)), rel=1e-10)
    assert math.isnan(RunningMoments().std)


def test_a_long_run_is_plotted_from_a_thinned_read(tmp_path, monkeypatch):
    monkeypatch.setattr(run_module, "PLOT_MAX_FRAMES", 100)
    path = tmp_path / "offsets.csv"
    n = 1000
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for i in range(n):
            row = dict.fromkeys(CSV_COLUMNS, "")
            row.update(frame=i, time_s=i / 30, offset_mm=i, raw_offset_mm=-i, state="lost" if i % 3 else "tracking")
            w.writerow([row[c] for c in CSV_COLUMNS])
    cols, stride = _read_plot_columns(path)
    assert stride == 8  # 1000 rows kept under 2 × 100
    assert len(cols["time_s"]) == math.ceil(n / stride) <= 200
    np.testing.assert_array_equal(cols["offset_mm"], np.arange(0, n, stride))
    np.testing.assert_array_equal(cols["lost"], (np.arange(0, n, stride) % 3 != 0).astype(float))
    assert np.isnan(cols["paper_offset_mm"]).all()
    run_module.plot_run(path, tmp_path / "plot.png", "long run")
    assert (tmp_path / "plot.png").stat().st_size > 10_000
