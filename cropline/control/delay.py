"""Delay compensation: act on an offset when the implement reaches the ground the camera saw.

The camera looks ``D`` ahead of the implement (the paper's "camera-view centre → implement" distance; about 6.3 m
for the paper's rig: the view centre is 4.33 m ahead of the cab-top camera, see ``cropline geometry footprint``,
and the weeder is taken to work about 2 m behind the camera). An offset measured now is right for the implement
only after the tractor has driven ``D`` further. The paper's Eq. 12 turns that into a wait, counted from the
moment the offset is ready::

    T_w = D / V − T_s        (T_s: recognition + computation + link time)

:func:`actuation_delay_s` is that formula. :class:`OffsetScheduler` does the same by travelled distance instead of
time (``odometer_m`` from wheel odometry, GNSS or ``V·t``), which stays right when the speed changes between
capture and arrival, and it can average all offsets whose ground lies within a window around the implement —
a zero-lag smoother that is possible only because the camera sees the ground before the implement gets there.

Use on the host, per frame (odometer from any speed source)::

    sched = OffsetScheduler(lookahead_mm=6330.0)
    sched.push(offset_mm, capture_odometer_m=odo_at_capture, capture_time_s=t_capture)
    due = sched.query(odometer_m=odo_now)      # ScheduledOffset or None (nothing seen yet)
    if due is not None: tx.send(OffsetMessage(offset_mm=due.offset_mm, ...))

or, when the controller does the waiting, send each offset at once with ``apply_delay_s=actuation_delay_s(...)``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

#: Below this speed the tractor is taken as stopped: an offset never comes due by time, only by distance.
MIN_SPEED_MPS = 0.02
#: Offsets whose ground is further behind the implement than this are forgotten (mm of travel).
DEFAULT_MEMORY_MM = 2_000.0


@dataclass(frozen=True)
class ActuationDelay:
    """Eq. 12 evaluated for one offset.

    Attributes:
        wait_s: how long to hold the offset after it is ready, ``max(D/V − T_s, 0)``, seconds; ``inf`` when the
            tractor is (nearly) stopped.
        late_s: how much later than ideal it acts, ``max(T_s − D/V, 0)``: > 0 when the pipeline is slower than the
            look-ahead at this speed (the implement has already passed that ground by ``late_s·V``).
        travel_s: ``D/V``, seconds from capture until the implement reaches the seen ground.
    """

    wait_s: float
    late_s: float
    travel_s: float


def actuation_delay_s(lookahead_mm: float, speed_mps: float, latency_s: float) -> ActuationDelay:
    """The paper's Eq. 12, ``T_w = D/V − T_s``, with ``D`` in mm, ``V`` in m/s, ``T_s`` in s.

    >>> round(actuation_delay_s(6330.0, 0.625, 0.15).wait_s, 3)
    9.978
    """
    if not lookahead_mm >= 0:
        raise ValueError(f"lookahead_mm must be >= 0, got {lookahead_mm}")
    if not latency_s >= 0:
        raise ValueError(f"latency_s must be >= 0, got {latency_s}")
    if not speed_mps > MIN_SPEED_MPS:
        return ActuationDelay(wait_s=math.inf, late_s=0.0, travel_s=math.inf)
    travel = lookahead_mm / 1000.0 / speed_mps
    return ActuationDelay(wait_s=max(travel - latency_s, 0.0), late_s=max(latency_s - travel, 0.0), travel_s=travel)


@dataclass(frozen=True)
class ScheduledOffset:
    """What the implement should do now.

    Attributes:
        offset_mm: offset of the implement from the row at its current ground position, mm (sign as everywhere:
            positive = implement right of the row). A robust mean over the smoothing window.
        ground_m: odometer reading (m) of the ground this offset describes (the window centre).
        n: how many offsets went into it.
        capture_time_s: capture time of the newest offset used, host clock.
        extrapolated: True when no seen ground covers the implement yet (start of a run) and the nearest seen
            ground ahead was used instead.
        gap_m: how far the implement is from the seen ground used (0 when the window covers it; > 0 when a gap
            in the seen ground — dropped frames, a lost row — made it fall back on the last offset behind).
    """

    offset_mm: float
    ground_m: float
    n: int
    capture_time_s: float
    extrapolated: bool = False
    gap_m: float = 0.0


class OffsetScheduler:
    """Holds offsets keyed by the ground they describe and answers "what offset applies here, now".

    Args:
        lookahead_mm: ``D``, camera-view centre to implement, mm.
        window_mm: width of the ground window used around the implement (0: the single most recent offset whose
            ground the implement has reached — the paper's plain Eq. 12 behaviour). ``query`` may override it
            (e.g. a window that grows with speed so that it always holds enough frames).
        fit: ``"mean"`` (average of the window) or ``"linear"`` (least-squares line through the window's
            offsets against ground position, evaluated at the implement: no bias on a steady drift, so the window
            can be longer for the same lag).
        reject_k: drop offsets further than ``reject_k`` robust standard deviations (1.4826·MAD) from the
            window's median before fitting — mis-detected rows; 0 keeps everything.
        extrapolate: before the implement reaches the first seen ground, use the mean of the first window of seen
            ground (assumes the row continues as first seen; the paper's parallel-start runs satisfy that).
        memory_mm: forget offsets whose ground is this far behind the implement.
    """

    def __init__(self, lookahead_mm: float, *, window_mm: float = 0.0, fit: str = "mean", reject_k: float = 0.0,
                 extrapolate: bool = False, memory_mm: float = DEFAULT_MEMORY_MM) -> None:
        if not lookahead_mm >= 0 or not window_mm >= 0 or not reject_k >= 0:
            raise ValueError("OffsetScheduler: lookahead_mm, window_mm and reject_k must be >= 0")
        if fit not in ("mean", "linear"):
            raise ValueError(f"OffsetScheduler: fit must be 'mean' or 'linear', got {fit!r}")
        self.lookahead_m = lookahead_mm / 1000.0
        self.window_m = window_mm / 1000.0
        self.fit = fit
        self.reject_k = reject_k
        self.extrapolate = extrapolate
        self.memory_m = memory_mm / 1000.0
        self._ground: list[float] = []  # sorted odometer positions of the seen ground
        self._offset: list[float] = []
        self._time: list[float] = []

    def push(self, offset_mm: float, *, capture_odometer_m: float, capture_time_s: float = math.nan) -> None:
        """Record an offset measured when the odometer read ``capture_odometer_m``; NaN offsets are ignored."""
        if not math.isfinite(offset_mm):
            return
        ground = capture_odometer_m + self.lookahead_m
        i = bisect.bisect_right(self._ground, ground)
        self._ground.insert(i, ground)
        self._offset.insert(i, float(offset_mm))
        self._time.insert(i, capture_time_s)

    def query(self, odometer_m: float, *, window_mm: float | None = None) -> ScheduledOffset | None:
        """The offset for the implement at ``odometer_m`` (None: nothing seen covers or precedes it)."""
        window = self.window_m if window_mm is None else window_mm / 1000.0
        self._forget(odometer_m, window)
        if not self._ground:
            return None
        if window > 0:
            lo = bisect.bisect_left(self._ground, odometer_m - window / 2)
            hi = bisect.bisect_right(self._ground, odometer_m + window / 2)
        else:
            hi = bisect.bisect_right(self._ground, odometer_m)
            lo = max(hi - 1, 0)
        extrapolated = False
        fit = self.fit
        gap = 0.0 if window > 0 or hi == 0 else odometer_m - self._ground[hi - 1]
        if hi <= lo:
            behind = bisect.bisect_right(self._ground, odometer_m)
            if behind > 0:  # a gap in the seen ground (dropped frames): hold the last offset behind the implement
                lo, hi = behind - 1, behind
                gap = odometer_m - self._ground[behind - 1]
            elif self.extrapolate:  # start of a run: nothing seen reaches back to the implement yet
                lo, hi = 0, bisect.bisect_right(self._ground, self._ground[0] + window)
                extrapolated, fit = True, "mean"
            else:
                return None
        ground = np.asarray(self._ground[lo:hi])
        values = np.asarray(self._offset[lo:hi])
        if self.reject_k > 0 and len(values) >= 4:
            med = np.median(values)
            scale = 1.4826 * np.median(np.abs(values - med))
            keep = np.abs(values - med) <= self.reject_k * max(scale, 1e-9)
            ground, values = ground[keep], values[keep]
        # a line only where the window has seen ground on both sides of the implement; at the edge of the seen
        # ground (start of a run, after a gap) a line would extrapolate its own noise
        both_sides = ground.size and ground[0] <= odometer_m - window / 4 and ground[-1] >= odometer_m + window / 4
        if fit == "linear" and len(values) >= 3 and both_sides:
            slope, intercept = np.polyfit(ground - odometer_m, values, 1)
            estimate = float(intercept)
        else:
            estimate = float(values.mean())
        times = [t for t in self._time[lo:hi] if not math.isnan(t)]
        return ScheduledOffset(offset_mm=estimate, ground_m=float(odometer_m), n=len(values),
                               capture_time_s=max(times, default=math.nan), extrapolated=extrapolated, gap_m=gap)

    def _forget(self, odometer_m: float, window_m: float) -> None:
        # keep at least one offset: it is what a gap in the seen ground falls back on
        memory = max(self.memory_m, window_m)
        cut = min(bisect.bisect_left(self._ground, odometer_m - memory), len(self._ground) - 1)
        if cut > 0:
            del self._ground[:cut], self._offset[:cut], self._time[:cut]

    def __len__(self) -> int:
        return len(self._ground)
