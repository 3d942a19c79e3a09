"""The tractor's turn between frames, from a yaw log: a gyro's rate or an INS/GNSS heading, read once, checked.

The ground map (:mod:`cropline.rows.ground_map`) carries plant points behind the view by the tractor's motion. The
forward distance is the speed (``--speed-kmh``); the turn comes from a log of the same drive:

    time_s,yaw_rate_dps          # a gyro (°/s, positive turning right: clockwise seen from above)
    0.000,0.12
    0.010,0.15

or ``time_s,heading_deg`` (a heading: INS, dual-antenna GNSS; positive clockwise, wraps at 360 are unwrapped).
Times are seconds on the video's clock (frame ``k`` at ``k / fps``, or the source's timestamps). What a frame gets
is the **mean rate over the interval since the previous frame**: the rate samples are integrated (trapezoids)
into a heading, and the heading's change over the interval is divided by its length. Using a rate sampled at the
frame would turn each carried point by ``ω̇·dt²/2`` a frame, which is 0.15° on a 15 km/h weave. Outside the log's time
range there is no rate (``None``), and the map is cleared.

Checked when read, with the file, the line and the column named: a header with ``time_s`` and exactly one of
``yaw_rate_dps`` / ``heading_deg``; at least 2 rows; finite numbers; strictly increasing times; rates within
±360 °/s; heading steps within ±90° between samples after unwrapping (a log with gaps or the wrong unit fails
here rather than bending the map).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.errors import InputError
from cropline.fileio import read_text

MAX_RATE_DPS = 360.0
MAX_HEADING_STEP_DEG = 90.0


@dataclass(frozen=True)
class YawLog:
    """A drive's heading over time (degrees, unwrapped, clockwise positive), from rates or headings."""

    time_s: np.ndarray
    heading_deg: np.ndarray
    source: str = ""

    def heading_at(self, time_s: float) -> float | None:
        """The heading at ``time_s`` (linear between samples); ``None`` outside the log."""
        if not (math.isfinite(time_s) and self.time_s[0] <= time_s <= self.time_s[-1]):
            return None
        return float(np.interp(time_s, self.time_s, self.heading_deg))

    def mean_rate_dps(self, t0_s: float, t1_s: float) -> float | None:
        """The mean yaw rate over ``[t0_s, t1_s]`` (°/s); ``None`` when either end is outside the log or
        ``t1_s <= t0_s``."""
        a, b = self.heading_at(t0_s), self.heading_at(t1_s)
        if a is None or b is None or not t1_s > t0_s:
            return None
        return (b - a) / (t1_s - t0_s)


class YawRates:
    """A frame-by-frame view of a :class:`YawLog`: ``rate(time_s)`` is the mean rate since the previous call's
    time (``None`` for the first frame, and for frames outside the log)."""

    def __init__(self, log: YawLog) -> None:
        self.log = log
        self._last: float | None = None

    def __call__(self, time_s: float) -> float | None:
        last, self._last = self._last, time_s
        return None if last is None else self.log.mean_rate_dps(last, time_s)


def _number(text: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {text!r}", path=path, line=line, field=column) from None
    if not math.isfinite(value):
        raise InputError(f"not a finite number: {text!r}", path=path, line=line, field=column)
    return value


def read_yaw_log(path: str | Path) -> YawLog:
    """Read and check a yaw log (see the module docstring); :class:`~cropline.errors.InputError` naming the file,
    line and column on anything wrong."""
    path = Path(path)
    text = read_text(path, "CSV", name="the yaw log")
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise InputError("empty; expected a header time_s,yaw_rate_dps or time_s,heading_deg", path=path, line=1)
    header = [h.strip() for h in rows[0]]
    kinds = [c for c in ("yaw_rate_dps", "heading_deg") if c in header]
    if "time_s" not in header or len(kinds) != 1:
        raise InputError(f"expected a header with time_s and one of yaw_rate_dps, heading_deg; got {','.join(header)}",
                         path=path, line=1)
    kind = kinds[0]
    it, iv = header.index("time_s"), header.index(kind)
    times, values = [], []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) <= max(it, iv):
            raise InputError(f"expected {len(header)} columns, got {len(row)}", path=path, line=line)
        t = _number(row[it].strip(), path, line, "time_s")
        v = _number(row[iv].strip(), path, line, kind)
        if times and not t > times[-1]:
            raise InputError(f"times must increase: {t:g} after {times[-1]:g}", path=path, line=line, field="time_s")
        if kind == "yaw_rate_dps" and abs(v) > MAX_RATE_DPS:
            raise InputError(f"{v:g} °/s is outside ±{MAX_RATE_DPS:g} °/s", path=path, line=line, field=kind)
        times.append(t)
        values.append(v)
    if len(times) < 2:
        raise InputError(f"needs at least 2 samples, got {len(times)}", path=path, field=kind)
    t = np.array(times)
    v = np.array(values)
    if kind == "yaw_rate_dps":
        heading = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    else:
        heading = np.degrees(np.unwrap(np.radians(v)))
        step = np.abs(np.diff(heading))
        if step.max() > MAX_HEADING_STEP_DEG:
            k = int(np.argmax(step))
            raise InputError(f"the heading jumps {step[k]:.1f}° between two samples (over "
                             f"{MAX_HEADING_STEP_DEG:g}°: a gap, or not degrees)", path=path, line=k + 3,
                             field=kind)
    return YawLog(t, heading, source=str(path))
