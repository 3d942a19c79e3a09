"""The library stages on random, degenerate and extreme inputs (``benchmarks/fuzz_stages.py``, fewer cases): no
exception, no non-finite tracked offset, bounded outputs. Each stage broke on some of these before session 9."""

from __future__ import annotations

import sys
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import fuzz_stages  # noqa: E402


@pytest.mark.parametrize("stage", fuzz_stages.STAGES)
def test_stage_survives_hostile_inputs(stage):
    fails: Counter = Counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        getattr(fuzz_stages, f"fuzz_{stage}")(np.random.default_rng(1), 80, fails)
    assert not fails, fails.most_common(5)
