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

**Live** (:class:`YawStream`, ``cropline offset --yaw-stream udp:0.0.0.0:5600`` or ``serial:/dev/ttyACM0@115200``):
a gyro sends one rate per line, in °/s (positive turning right), e.g. ``0.125\n``, over UDP (one or more lines a
datagram, the last needing no newline) or a serial line (the line the reading joins mid-way is dropped). A
sender's clock is not the camera's, so each rate is timed when it arrives and each frame at its capture (both on
``time.perf_counter``); a frame gets the mean of the rates over the interval since the previous frame, each rate
held until the next one arrives. A line that is not one finite number within ±360 °/s is counted and dropped (a
noisy serial line must not stop the run). When the stream was silent for over :data:`STREAM_MAX_GAP_S` within the
interval (the gyro stopped, a cable came out) the frame gets no rate, and the map is cleared, as outside a log.
Arrival timing needs a live source (a camera, or ``--play-live``): a file read as fast as it decodes has no real
time to meet the rates in.
"""

from __future__ import annotations

import collections
import csv
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.errors import InputError
from cropline.fileio import read_text

MAX_RATE_DPS = 360.0
MAX_HEADING_STEP_DEG = 90.0
#: A streamed rate is held at most this long (s): a silent gyro gives no rate rather than a stale one.
STREAM_MAX_GAP_S = 0.25
#: How much of a stream is kept (s) while no frame takes it (each frame drops what it has used).
STREAM_HISTORY_S = 10.0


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

    def __call__(self, time_s: float, capture_s: float | None = None) -> float | None:
        """The mean rate since the previous call, by frame time (``capture_s``, the capture instant, is not
        needed: a log is on the video's clock)."""
        last, self._last = self._last, time_s
        return None if last is None else self.log.mean_rate_dps(last, time_s)


@dataclass
class YawStreamStats:
    """What a :class:`YawStream` received, for the run's summary."""

    lines: int = 0  # rates taken
    rejected: int = 0  # lines that were not one finite rate within ±MAX_RATE_DPS
    frames_without_rate: int = 0  # frames whose interval the stream did not cover


class YawStream:
    """Yaw rates streamed live from a gyro (see the module docstring), read by a background thread.

    ``link``: an open :class:`~cropline.control.transport.Transport` to read text lines from
    (:func:`~cropline.control.transport.open_listener` makes one from ``udp:HOST:PORT`` or ``serial:PORT[@BAUD]``);
    ``None`` reads nothing (the rates come through :meth:`feed`, as in tests). ``clock`` must be the clock the
    frames' capture instants are on (``time.perf_counter``).
    """

    def __init__(self, link=None, *, max_gap_s: float = STREAM_MAX_GAP_S, history_s: float = STREAM_HISTORY_S,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.link = link
        self.max_gap_s = float(max_gap_s)
        self.history_s = float(history_s)
        self.clock = clock
        self.stats = YawStreamStats()
        self._samples: collections.deque[tuple[float, float]] = collections.deque()
        self._lock = threading.Lock()
        self._last: float | None = None
        self._stop = threading.Event()
        self._thread = None
        if link is not None:
            self._thread = threading.Thread(target=self._run, name="cropline-yaw-stream", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            lines = self.link.read_lines(0.05)
            if lines:
                self.feed(lines, self.clock())

    def feed(self, lines: list[bytes] | str, arrival_s: float | None = None) -> None:
        """Take text lines (``bytes`` each, or one ``str`` of lines) that arrived at ``arrival_s`` (default now)."""
        t = self.clock() if arrival_s is None else float(arrival_s)
        if isinstance(lines, str):
            lines = [line.encode("utf-8", "replace") for line in lines.splitlines()]
        for line in lines:
            text = line.strip()
            if not text:
                continue
            try:
                rate = float(text.decode("ascii"))
            except (UnicodeDecodeError, ValueError):
                rate = math.nan
            if not (math.isfinite(rate) and abs(rate) <= MAX_RATE_DPS):
                self.stats.rejected += 1
                continue
            with self._lock:
                if self._samples and t < self._samples[-1][0]:
                    t = self._samples[-1][0]  # arrivals never go back in time
                self._samples.append((t, rate))
                while self._samples and self._samples[0][0] < t - self.history_s:
                    self._samples.popleft()
            self.stats.lines += 1

    def mean_rate_dps(self, t0_s: float, t1_s: float) -> float | None:
        """The mean of the held rates over ``[t0_s, t1_s]`` (the arrival clock); ``None`` where the interval is
        empty or a gap in the stream longer than ``max_gap_s`` touches it (before the first rate too)."""
        if not (math.isfinite(t0_s) and math.isfinite(t1_s) and t1_s > t0_s):
            return None
        with self._lock:
            samples = np.array(self._samples, dtype=np.float64).reshape(-1, 2)
        ts, rs = samples[:, 0], samples[:, 1]
        first = int(np.searchsorted(ts, t0_s, side="right")) - 1  # the rate held at t0
        last = int(np.searchsorted(ts, t1_s, side="right")) - 1  # ... and at t1
        if first < 0:
            return None
        edges = np.concatenate(([t0_s], ts[first + 1:last + 1], [t1_s]))
        if t0_s - ts[first] > self.max_gap_s or np.max(np.diff(edges)) > self.max_gap_s:
            return None
        return float(np.sum(rs[first:last + 1] * np.diff(edges)) / (t1_s - t0_s))

    def __call__(self, time_s: float, capture_s: float | None = None) -> float | None:
        """The mean rate since the previous call's capture instant (``capture_s``; now when not given)."""
        t = self.clock() if capture_s is None else float(capture_s)
        last, self._last = self._last, t
        rate = None if last is None else self.mean_rate_dps(last, t)
        if rate is None and last is not None:
            self.stats.frames_without_rate += 1
        with self._lock:  # the next interval starts at t: only the rate held there and later ones are needed
            while len(self._samples) > 1 and self._samples[1][0] <= t:
                self._samples.popleft()
        return rate

    def close(self) -> None:
        """Stop the reader and close the link; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self.link is not None:
            self.link.close()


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
