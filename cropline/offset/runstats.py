"""Statistics of a run in bounded memory: a field run lasts hours, and a per-frame list of every latency and offset
grew by ~300 bytes a frame (650 MB over 10 h at 60 fps, on a board with a few GB shared with the GPU).

* :class:`StreamQuantiles` keeps the values themselves up to :data:`EXACT_LIMIT` (so any replay of a recording is
  exactly what ``np.percentile`` gives), then folds them into a histogram with bins 0.5 % wide: a quantile is
  then within 0.25 % of the exact one. The mean and the maximum stay exact.
* :class:`RunningMoments` is Welford's mean and (population) variance, plus the same of successive differences
  (the frame-to-frame jitter), exact to rounding.
"""

from __future__ import annotations

import math
from array import array

import numpy as np

#: Values kept exactly, per statistic (8 bytes each: 0.8 MB); beyond that, the histogram.
EXACT_LIMIT = 100_000
_BIN_WIDTH = 0.005  # relative width of a histogram bin (log scale)
_LOW, _HIGH = 1e-6, 1e9  # values below _LOW count as 0; the bins cover [_LOW, _HIGH), the last bin holds the rest
_LOG_STEP = math.log1p(_BIN_WIDTH)
_N_BINS = int(math.ceil(math.log(_HIGH / _LOW) / _LOG_STEP))


class StreamQuantiles:
    """Quantiles, mean and maximum of a stream of non-negative numbers (NaN ignored)."""

    def __init__(self) -> None:
        self._exact: array | None = array("d")
        self._bins: array | None = None  # int64 counts per bin, once folded
        self._zeros = 0
        self.count = 0
        self._sum = 0.0
        self.max = -math.inf

    def add(self, value: float) -> None:
        if value != value:  # NaN
            return
        self.count += 1
        self._sum += value
        if value > self.max:
            self.max = value
        if self._exact is not None:
            self._exact.append(value)
            if len(self._exact) > EXACT_LIMIT:
                self._fold()
        elif value < _LOW:
            self._zeros += 1
        else:  # one value: plain Python (a NumPy call per frame and statistic would cost more than the binning)
            self._bins[min(int(math.log(value / _LOW) / _LOG_STEP), _N_BINS - 1)] += 1

    def __len__(self) -> int:
        return self.count

    @property
    def mean(self) -> float:
        return self._sum / self.count if self.count else math.nan

    @property
    def exact(self) -> bool:
        """Whether :meth:`quantile` is still ``np.percentile`` of every value."""
        return self._exact is not None

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (``0 <= q <= 1``): exact while :attr:`exact`, else a bin's geometric centre."""
        if not self.count:
            return math.nan
        if self._exact is not None:
            return float(np.percentile(np.frombuffer(self._exact, dtype=np.float64), 100.0 * q))
        # np.percentile's linear rule between the order statistics either side of the rank, each read as its
        # bin's geometric centre (within 0.25 % of it), so the blend is within 0.25 % of the exact one
        rank = q * (self.count - 1)
        lo = math.floor(rank)
        cumulative = np.cumsum(np.frombuffer(self._bins, dtype=np.int64)) + self._zeros

        def value(r: int) -> float:
            if r < self._zeros:
                return 0.0
            i = min(int(np.searchsorted(cumulative, r, side="right")), _N_BINS - 1)
            return min(_LOW * (1.0 + _BIN_WIDTH) ** (i + 0.5), self.max)

        low = value(lo)
        return float(low if rank == lo else low + (rank - lo) * (value(lo + 1) - low))

    def _fold(self) -> None:
        values = np.frombuffer(self._exact, dtype=np.float64)
        small = values < _LOW
        self._zeros += int(small.sum())
        idx = np.minimum((np.log(values[~small] / _LOW) / _LOG_STEP).astype(np.int64), _N_BINS - 1)
        self._bins = array("q", np.bincount(idx, minlength=_N_BINS).astype(np.int64).tobytes())
        self._exact = None


class RunningMoments:
    """Mean and population standard deviation of a stream, and the same of its successive differences."""

    def __init__(self) -> None:
        self.count = 0
        self._mean = self._m2 = 0.0
        self._last: float | None = None
        self._diffs = 0
        self._d_mean = self._d_m2 = 0.0

    def add(self, value: float) -> None:
        self.count += 1
        delta = value - self._mean
        self._mean += delta / self.count
        self._m2 += delta * (value - self._mean)
        if self._last is not None:
            d = value - self._last
            self._diffs += 1
            dd = d - self._d_mean
            self._d_mean += dd / self._diffs
            self._d_m2 += dd * (d - self._d_mean)
        self._last = value

    @property
    def mean(self) -> float:
        return self._mean if self.count else math.nan

    @property
    def std(self) -> float:
        return math.sqrt(self._m2 / self.count) if self.count else math.nan

    @property
    def diff_std(self) -> float:
        """Standard deviation of the successive differences (``np.std(np.diff(values))``)."""
        return math.sqrt(self._d_m2 / self._diffs) if self._diffs else math.nan
