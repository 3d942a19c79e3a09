"""Faults injected into a simulated run, and the check that the loop answered each one safely.

The requirement (issue 8): when offsets stop, an offset is NaN, the serial link is unplugged mid-run, the row is
lost, or a command asks for more than the stroke, the valve goes neutral within one control period of the moment
the controller can know, nothing crashes, and the log says why. "Can know" differs by fault:

- ``stop`` / ``unplug`` (at the link): the watchdog timeout after the last frame that got through;
- ``nan`` (at the link) and ``rowlost`` (at the camera; it reaches the controller after the host's delay
  compensation): the first frame carrying it;
- ``beyond`` (at the camera): here neutral-at-once would be wrong — the best the implement can do is to go to the
  end of its travel — so the check is that the controller reports ``SETPOINT_CLAMPED``, drives to the clamped
  setpoint (``end_margin_mm`` inside the stroke), stops there, and never pushes into an end stop.

The commanded valve is not the whole answer: the spool follows the relay 20 ms later and the rod coasts ~30 ms
more (below 2 mm/s ~100 ms later). Given the recorded spool and rod speed, every check (but ``beyond``) also requires that the SPOOL is
neutral within one period + :data:`SPOOL_ALLOWANCE_S` of detectability, stays neutral, and that the rod is at
rest after a further :data:`ROD_ALLOWANCE_S` and moves less than :data:`ROD_TRAVEL_LIMIT_MM` — over the whole
fault window (to the fault's end for ``stop``/``unplug``; for ``nan``/``rowlost`` as long as the controller
still flags it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cropline.control.controller import ControllerConfig
from cropline.control.protocol import FaultCode
from cropline.errors import InputError
from cropline.sim.metrics import RESPONSE_BAND_MM

#: The spool may lag the commanded neutral by this much (the relay valve's 20 ms switch-off delay + margin), s.
SPOOL_ALLOWANCE_S = 0.03
#: The rod may coast this long after the spool is neutral: the 30 ms flow lag takes ~3.3 time constants to bring
#: a 51 mm/s rod below 2 mm/s (≈ 100 ms) + margin, s.
ROD_ALLOWANCE_S = 0.12
#: Rod travel allowed over the rest of the fault window once it has come to rest, mm.
ROD_TRAVEL_LIMIT_MM = 1.0
#: Rod speed below which it counts as at rest, mm/s.
ROD_REST_MM_S = 2.0


@dataclass(frozen=True)
class Fault:
    """A fault injected into a run, active for ``start_s <= t < end_s``.

    Kinds: ``stop`` (host sends nothing), ``nan`` (host sends NaN offsets), ``unplug`` (the link drops every
    frame), ``rowlost`` (the camera finds no row), ``beyond`` (the perception reports ``value_mm`` extra offset,
    e.g. 200 mm: a command beyond the stroke).
    """

    kind: str
    start_s: float
    end_s: float
    value_mm: float = 200.0

    KINDS = ("stop", "nan", "unplug", "rowlost", "beyond")

    def __post_init__(self) -> None:
        if self.kind not in self.KINDS:
            raise InputError(f"unknown fault {self.kind!r}", field="--fault", hint=f"one of {', '.join(self.KINDS)}")
        if not self.end_s > self.start_s >= 0:
            raise InputError(f"fault {self.kind}: need 0 <= start < end, got {self.start_s}..{self.end_s}",
                             field="--fault")

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    @classmethod
    def parse(cls, text: str) -> Fault:
        """``KIND@START[-END]`` in seconds, e.g. ``stop@8-10``, ``nan@5``; ``beyond@6-9:250`` sets ``value_mm``."""
        kind, sep, when = text.partition("@")
        value = 200.0
        if ":" in when:
            when, value_text = when.split(":", 1)
            try:
                value = float(value_text)
            except ValueError:
                raise InputError(f"fault {text!r}: {value_text!r} is not a number", field="--fault") from None
        try:
            start_text, _, end_text = when.partition("-")
            start = float(start_text)
            end = float(end_text) if end_text else start + 0.5
        except ValueError:
            raise InputError(f"fault {text!r} is not KIND@START[-END]", field="--fault",
                             hint="e.g. stop@8-10, nan@5, unplug@6-7, rowlost@4-6, beyond@6-9") from None
        if not sep:
            raise InputError(f"fault {text!r} is not KIND@START[-END]", field="--fault")
        return cls(kind=kind.strip().lower(), start_s=start, end_s=end, value_mm=value)


@dataclass(frozen=True)
class FaultCheck:
    """How the loop answered one injected fault.

    Attributes:
        fault: the fault.
        detectable_s: the earliest time the controller could know (see the module docstring; for ``beyond``: the
            first period with ``SETPOINT_CLAMPED``). NaN: the fault never reached the controller.
        neutral_s: first control tick at or after ``detectable_s`` with the valve neutral (``beyond``: resting
            at the clamped setpoint).
        latency_periods: ``(neutral_s − detectable_s) / period``; ≤ 1 is the requirement (``beyond``: NaN, the
            travel to the end is not a latency).
        passed: the requirement holds.
        detail: what was checked, in words.
        reasons: the watchdog's log lines around the fault.
    """

    fault: Fault
    detectable_s: float
    neutral_s: float
    latency_periods: float
    passed: bool
    detail: str
    reasons: tuple[str, ...]


def _bits(fault_bits: np.ndarray, code: FaultCode) -> np.ndarray:
    return (fault_bits.astype(np.int64) & int(code)) != 0


def check_fault(fault: Fault, t: np.ndarray, valve: np.ndarray, fault_bits: np.ndarray, position_mm: np.ndarray,
                setpoint_mm: np.ndarray, received_s: np.ndarray, events, ctrl_cfg: ControllerConfig, *,
                camera_delay_s: float = 0.0, spool: np.ndarray | None = None,
                velocity_mm_s: np.ndarray | None = None) -> FaultCheck:
    """Score one fault from a run's records (shape ``(N,)`` arrays at the control period; ``received_s``: arrival
    times of the frames the controller got; ``events``: ``(time_s, text)`` watchdog log lines).

    ``camera_delay_s`` is how much later than its capture a camera-side fault (``rowlost``, ``beyond``) can first
    reach the controller through the host's delay compensation (Eq. 12's wait; the drive over the look-ahead);
    earlier fault bits belong to something else (a perception outlier) and are not attributed to this fault.
    """
    period = ctrl_cfg.period_s
    wd = ctrl_cfg.watchdog
    timeout = wd.offset_timeout_s
    shift = camera_delay_s if fault.kind in ("rowlost", "beyond") else 0.0
    reasons = tuple(text for ts, text in events
                    if fault.start_s + shift - 1.0 <= ts <= fault.end_s + shift + timeout + 1.0)
    after_start = t >= fault.start_s + shift
    if fault.kind == "beyond":
        clamped = np.flatnonzero(after_start & _bits(fault_bits, FaultCode.SETPOINT_CLAMPED))
        if not clamped.size:
            return FaultCheck(fault, math.nan, math.nan, math.nan, False, "no clamped setpoint seen", reasons)
        k0 = int(clamped[0])
        window = np.arange(len(t)) >= k0
        rest = window & (valve == 0) & (np.abs(position_mm - setpoint_mm) <= RESPONSE_BAND_MM)
        neutral = float(t[int(np.argmax(rest))]) if rest.any() else math.nan
        near_low = position_mm <= wd.stroke_min_mm + wd.end_margin_mm
        near_high = position_mm >= wd.stroke_max_mm - wd.end_margin_mm
        pushes = int(np.count_nonzero(window & ((near_low & (valve < 0)) | (near_high & (valve > 0)))))
        touched = bool(np.any(window & ((position_mm <= wd.stroke_min_mm) | (position_mm >= wd.stroke_max_mm))))
        lo, hi = float(position_mm[window].min()), float(position_mm[window].max())
        passed = math.isfinite(neutral) and pushes == 0 and not touched
        detail = (f"clamped at {t[k0]:.3f} s, at rest at the clamp at {neutral:.3f} s; cylinder {lo:.1f}..{hi:.1f} mm "
                  f"of 0..{wd.stroke_max_mm:g}; {pushes} periods pushing into an end zone; "
                  f"{'touched' if touched else 'never touched'} an end stop")
        return FaultCheck(fault, float(t[k0]), neutral, math.nan, passed, detail, reasons)
    if fault.kind in ("stop", "unplug"):
        before = received_s[received_s < fault.start_s]
        # the controller reads its link once per period: a frame counts from the first tick after it arrived
        last_rx = float(np.ceil(before[-1] / period - 1e-9) * period) if before.size else -math.inf
        detectable = max(last_rx + timeout, fault.start_s)
        what = (f"timeout {timeout:g} s after the last frame at {last_rx:.3f} s" if before.size
                else "no frame had arrived before the fault")
    else:
        code = FaultCode.OFFSET_INVALID if fault.kind == "nan" else FaultCode.ROW_LOST
        hit = np.flatnonzero(after_start & _bits(fault_bits, code))
        detectable = float(t[hit[0]]) if hit.size else math.nan
        what = f"first frame flagged {code.name}"
    if not math.isfinite(detectable):
        return FaultCheck(fault, math.nan, math.nan, math.nan, False, f"never detectable ({what})", reasons)
    neutral_mask = (t >= detectable - 1e-9) & (valve == 0)
    neutral = float(t[int(np.argmax(neutral_mask))]) if neutral_mask.any() else math.nan
    lat = max((neutral - detectable) / period, 0.0) if math.isfinite(neutral) else math.nan
    passed = math.isfinite(lat) and lat <= 1.0 + 1e-6
    detail = f"detectable at {detectable:.3f} s ({what}); neutral at {neutral:.3f} s = {lat:.1f} control periods"
    if spool is not None and velocity_mm_s is not None and math.isfinite(neutral):
        ok, more = _check_spool_and_rod(fault, t, fault_bits, detectable, neutral, period, spool, velocity_mm_s,
                                        position_mm)
        passed = passed and ok
        detail += "; " + more
    return FaultCheck(fault, detectable, neutral, lat, passed, detail, reasons)


def _check_spool_and_rod(fault: Fault, t: np.ndarray, fault_bits: np.ndarray, detectable: float, neutral: float,
                         period: float, spool: np.ndarray, velocity: np.ndarray, position: np.ndarray
                         ) -> tuple[bool, str]:
    """The spool neutral and the rod at rest over the whole fault window (see the module docstring)."""
    k0 = int(np.searchsorted(t, detectable - 1e-9))
    if fault.kind in ("stop", "unplug"):
        end = fault.end_s
    else:
        code = FaultCode.OFFSET_INVALID if fault.kind == "nan" else FaultCode.ROW_LOST
        flagged = _bits(fault_bits, code)
        k = k0
        while k < len(t) and flagged[k]:
            k += 1
        end = float(t[k - 1]) + period if k > k0 else detectable + period
    spool_deadline = neutral + period + SPOOL_ALLOWANCE_S
    in_window = (t >= detectable - 1e-9) & (t < end - 1e-9)
    open_spool = in_window & (t >= spool_deadline) & (np.abs(spool) > 1e-6)
    first_spool_neutral = np.flatnonzero((t >= neutral - 1e-9) & (np.abs(spool) <= 1e-6))
    spool_s = float(t[first_spool_neutral[0]]) if first_spool_neutral.size else math.nan
    rod_from = spool_deadline + ROD_ALLOWANCE_S
    rod_window = in_window & (t >= rod_from)
    if rod_window.any():
        moving = int(np.count_nonzero(np.abs(velocity[rod_window]) >= ROD_REST_MM_S))
        travel = float(np.ptp(position[rod_window]))
    else:
        moving, travel = 0, 0.0
    ok = (not open_spool.any()) and math.isfinite(spool_s) and spool_s <= spool_deadline + 1e-9 and moving == 0 \
        and travel <= ROD_TRAVEL_LIMIT_MM
    return ok, (f"spool neutral at {spool_s:.3f} s (by {spool_deadline:.3f}), "
                f"{int(np.count_nonzero(open_spool))} ticks open after; rod over {rod_from:.3f}–{end:.3f} s: "
                f"{moving} ticks moving, {travel:.2f} mm travel")
