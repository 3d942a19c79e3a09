"""How the papers score a loop, as functions of recorded arrays.

- :func:`alignment_accuracy` — the first paper's Eq. 13, ``A = 1 − d_i/d``: ``d`` the implement's offset from the
  row before the run, ``d_i`` the residual after it (both taken as magnitudes). Range (−∞, 1]; 1 is perfect,
  0 means no better than not correcting at all.
- :func:`response_time_s` — the first paper's Eq. 14, ``t = t_a − t_b``: ``t_b`` when the offset left the vision
  computer, ``t_a`` when the cylinder position "almost no longer changes". cropline reads that as: the first
  time after the valve has opened for it when the valve is back in neutral, the rod has stopped (|v| below
  ``rest_speed_mm_s``) and the position is within ``band_mm`` of the setpoint.
- :func:`step_metrics` — the second paper's controller test: percent overshoot of a step and its steady-state
  error (mean |error| over the final ``steady_window_s``).
- :func:`correction_actions` / :func:`mean_response_s` — Eq. 14 over *every* correction action of a run (the
  paper's ``T̄_i``), with the actions that never settle counted, not dropped.
- :func:`within_band_pct` — % of plants passed within the hoe's safe band (±:data:`SAFE_BAND_MM`).
- :func:`tracking_stats` — RMSE and 95th percentile of |offset| (mm), and :func:`switch_count` — relay
  activations (neutral → open transitions), which wear relays and solenoids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Settling band for the response time, mm: the rod must come to rest this close to its setpoint.
RESPONSE_BAND_MM = 5.0
#: Below this rod speed the cylinder counts as stopped, mm/s.
REST_SPEED_MM_S = 2.0
#: Window at the end of a step over which the steady-state error is averaged, s.
STEADY_WINDOW_S = 2.0


def alignment_accuracy(initial_offset_mm: float, final_offset_mm: float) -> float:
    """Eq. 13, ``1 − |d_i|/|d|`` as a fraction (×100 for the paper's %)."""
    if initial_offset_mm == 0:
        raise ValueError("alignment accuracy needs a non-zero initial offset d")
    return 1.0 - abs(final_offset_mm) / abs(initial_offset_mm)


def response_time_s(time_s: np.ndarray, position_mm: np.ndarray, velocity_mm_s: np.ndarray, valve: np.ndarray,
                    setpoint_mm: np.ndarray, sent_s: float, *, band_mm: float = RESPONSE_BAND_MM,
                    rest_speed_mm_s: float = REST_SPEED_MM_S) -> float:
    """Time from ``sent_s`` until the cylinder has moved and rests within ``band_mm`` of its setpoint (NaN: never).

    "Rests" means valve command neutral and |rod speed| < ``rest_speed_mm_s``; the setpoint is the one in force at
    that moment (later frames refine it while the rod is travelling). Arrays share one time base, shape ``(N,)``:
    time (s), true position (mm), rod speed (mm/s), valve command, setpoint (mm).
    """
    after = time_s >= sent_s
    moved = after & (valve != 0)
    if not moved.any():
        return math.nan
    after &= time_s >= time_s[int(np.argmax(moved))]
    rest = after & (valve == 0) & (np.abs(velocity_mm_s) < rest_speed_mm_s) & (np.abs(position_mm - setpoint_mm) <= band_mm)
    if not rest.any():
        return math.nan
    return float(time_s[int(np.argmax(rest))] - sent_s)


#: Eq. 14's "almost no longer changes": the rod must stay below :data:`REST_SPEED_MM_S` with the valve neutral
#: for this long before a correction counts as complete (chosen: longer than a PWM off-time of the tuned relay).
REST_HOLD_S = 0.15
#: The hoe's safe band for the "% of plants passed within" score, mm (chosen: ±20 mm, a weeding hoe's typical
#: clearance to the crop row at V4; neither paper gives one).
SAFE_BAND_MM = 20.0


@dataclass(frozen=True)
class Correction:
    """One correction action of Eq. 14: ``t_b`` the offset output that started it, ``t_a`` when the cylinder
    "almost no longer changes" (NaN: it never did before the run ended), ``opened_s`` when the valve first opened
    for it, ``move_mm`` how far the rod went."""

    t_b: float
    t_a: float
    opened_s: float
    move_mm: float

    @property
    def response_s(self) -> float:
        return self.t_a - self.t_b


def correction_actions(time_s: np.ndarray, position_mm: np.ndarray, velocity_mm_s: np.ndarray, valve: np.ndarray,
                       sent_s: np.ndarray, *, rest_speed_mm_s: float = REST_SPEED_MM_S,
                       rest_hold_s: float = REST_HOLD_S, neutral_below: float = 0.0) -> list[Correction]:
    """Every correction action of a run, as Eq. 14 counts them.

    An action starts when the valve opens with the cylinder at rest (the first opening of the run, or the first
    after the previous action's ``t_a``); ``t_b`` is the output time of the last offset frame sent at or before
    that opening (the paper's GUI timestamp); ``t_a`` is the start of the first stretch of at least
    ``rest_hold_s`` with the valve neutral and |rod speed| < ``rest_speed_mm_s`` (the paper's "the cylinder
    position starts to almost no longer change", read by the MCU's RTC). Pulses that reopen the valve before the
    rod has rested that long belong to the same action. Arrays share one time base, shape ``(N,)``.
    ``neutral_below``: a valve command with |command| ≤ this counts as neutral (a proportional valve's overlap,
    which passes no flow; 0 for a relay).
    """
    t = np.asarray(time_s, dtype=np.float64)
    v = np.asarray(valve, dtype=np.float64)
    v = np.where(np.abs(v) > neutral_below, v, 0.0)
    pos = np.asarray(position_mm, dtype=np.float64)
    at_rest = (v == 0) & (np.abs(np.asarray(velocity_mm_s)) < rest_speed_mm_s)
    sent = np.sort(np.asarray(sent_s, dtype=np.float64))
    # start index of each maximal run of at-rest samples lasting >= rest_hold_s
    out: list[Correction] = []
    n = len(t)
    i = 0
    while i < n:
        opened = np.flatnonzero(v[i:] != 0)
        if not opened.size:
            break
        k = i + int(opened[0])
        prior = sent[sent <= t[k] + 1e-9]
        t_b = float(prior[-1]) if prior.size else float(t[k])
        j = k
        t_a, end = math.nan, n
        while j < n:
            rest = np.flatnonzero(at_rest[j:])
            if not rest.size:
                break
            r0 = j + int(rest[0])
            moving = np.flatnonzero(~at_rest[r0:])
            r1 = r0 + int(moving[0]) if moving.size else n
            if t[r1 - 1] - t[r0] >= rest_hold_s - 1e-9 or (r1 == n and t[n - 1] - t[r0] >= rest_hold_s - 1e-9):
                t_a, end = float(t[r0]), r1
                break
            j = r1
        seg = pos[k:end] if end > k else pos[k:k + 1]
        out.append(Correction(t_b=t_b, t_a=t_a, opened_s=float(t[k]), move_mm=float(seg.max() - seg.min())))
        if not math.isfinite(t_a):
            break
        i = end
    return out


def mean_response_s(actions: list[Correction]) -> tuple[float, int, int]:
    """Eq. 14's ``T̄_i = (1/n)·Σ t_i`` over the actions that completed; returns (T̄_i, n completed, n not completed).
    T̄_i is NaN when none completed."""
    done = [a.response_s for a in actions if math.isfinite(a.t_a)]
    return (float(np.mean(done)) if done else math.nan), len(done), len(actions) - len(done)


def within_band_pct(offset_mm: np.ndarray, band_mm: float = SAFE_BAND_MM) -> float:
    """Percent of the samples (plants) with |offset| <= ``band_mm``; NaNs count as outside; NaN when empty."""
    v = np.asarray(offset_mm, dtype=np.float64)
    if v.size == 0:
        return math.nan
    return float(100.0 * np.count_nonzero(np.abs(np.nan_to_num(v, nan=np.inf)) <= band_mm) / v.size)


def tracking_stats(offset_mm: np.ndarray) -> tuple[float, float]:
    """(RMSE, p95 of |offset|) in mm of a shape ``(N,)`` array; NaNs ignored; (NaN, NaN) when empty."""
    v = np.asarray(offset_mm, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(v * v))), float(np.percentile(np.abs(v), 95))


def switch_count(valve: np.ndarray) -> int:
    """Number of valve openings: transitions from 0 to non-zero in a shape ``(N,)`` command series."""
    v = np.asarray(valve)
    on = v != 0
    return int(np.count_nonzero(on[1:] & ~on[:-1]) + (1 if on.size and on[0] else 0))


@dataclass(frozen=True)
class StepMetrics:
    """One step of the second paper's controller test.

    Attributes:
        target: the step's target (deg); start: where it began (deg).
        overshoot_pct: max excursion beyond the target, % of the step size (0 if none).
        steady_state_error: mean |target − value| over the last ``STEADY_WINDOW_S`` (deg).
        max_steady_state_error: max |target − value| over that window (deg).
        rise_time_s: time from 10 % to 90 % of the step (NaN if not reached).
        settling_time_s: time after which the value stays within 2 % of the step size (or 1°, whichever is
            larger) of the target (NaN if never).
    """

    target: float
    start: float
    overshoot_pct: float
    steady_state_error: float
    max_steady_state_error: float
    rise_time_s: float
    settling_time_s: float


def step_metrics(time_s: np.ndarray, value: np.ndarray, start: float, target: float, *,
                 steady_window_s: float = STEADY_WINDOW_S) -> StepMetrics:
    """Score a step response ``value(time)`` (shape ``(N,)`` each) from ``start`` to ``target``."""
    t = np.asarray(time_s, dtype=np.float64)
    y = np.asarray(value, dtype=np.float64)
    step = target - start
    if step == 0:
        raise ValueError("step_metrics: target equals start")
    progress = (y - start) / step  # 0 at start, 1 at target
    overshoot = max(float(progress.max()) - 1.0, 0.0) * 100.0
    tail = t >= t[-1] - steady_window_s
    err = np.abs(y[tail] - target)

    def first(mask: np.ndarray) -> float:
        return float(t[int(np.argmax(mask))]) if mask.any() else math.nan

    rise = first(progress >= 0.9) - first(progress >= 0.1)
    band = max(0.02 * abs(step), 1.0)
    outside = np.abs(y - target) > band
    settling = math.nan if outside[-1] else float(t[len(t) - int(np.argmax(outside[::-1]))] - t[0]) if outside.any() else 0.0
    return StepMetrics(target=target, start=start, overshoot_pct=overshoot, steady_state_error=float(err.mean()),
                       max_steady_state_error=float(err.max()), rise_time_s=rise, settling_time_s=settling)
