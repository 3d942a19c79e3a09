"""The controller's safety gate: neutral valve whenever the offset cannot be trusted or the cylinder is at an end.

It runs every control period *after* the controller has computed its command and *before* the valve sees it, so a
fault puts the valve in neutral within one period of being detectable. A relay valve in neutral blocks both
cylinder ports: the implement holds where it is, which is the safe state for a weeder (it does not swing into
the crop row the way a floating cylinder might).

Reasons for neutral, each a :class:`~cropline.control.protocol.FaultCode` bit:

- ``OFFSET_TIMEOUT``: no offset frame for ``offset_timeout_s`` (camera stopped, serial unplugged, host crashed);
- ``OFFSET_INVALID``: the offset is NaN or implausible (``|offset| > max_offset_mm``);
- ``LOW_CONFIDENCE`` / ``ROW_LOST``: the host flags it, or confidence < ``min_confidence``;
- ``NEUTRAL_REQUESTED``: the host asks (headland);
- ``SENSOR_FAULT``: the position reading is NaN or outside the sensor's range;
- ``STROKE_END_LOW`` / ``STROKE_END_HIGH``: only the command that would push further into the end is refused.

``SETPOINT_CLAMPED`` is reported, not a reason for neutral: the controller drives to the nearest end and stops.
Every change of the active reasons is logged once (logger ``cropline.control.watchdog``) with the reason in words,
and kept in :attr:`Watchdog.events` for the run report.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from cropline.control.protocol import FaultCode, OffsetFlags, OffsetMessage

log = logging.getLogger(__name__)

_NEUTRAL_FAULTS = (FaultCode.OFFSET_TIMEOUT | FaultCode.OFFSET_INVALID | FaultCode.LOW_CONFIDENCE | FaultCode.ROW_LOST
                   | FaultCode.NEUTRAL_REQUESTED | FaultCode.SENSOR_FAULT)
_NEUTRAL_BITS = int(_NEUTRAL_FAULTS)
_TIMEOUT, _INVALID, _LOW_CONF, _ROW_LOST = (int(FaultCode.OFFSET_TIMEOUT), int(FaultCode.OFFSET_INVALID),
                                            int(FaultCode.LOW_CONFIDENCE), int(FaultCode.ROW_LOST))
_NEUTRAL_REQ, _SENSOR, _CLAMPED = int(FaultCode.NEUTRAL_REQUESTED), int(FaultCode.SENSOR_FAULT), int(FaultCode.SETPOINT_CLAMPED)
_END_LOW, _END_HIGH = int(FaultCode.STROKE_END_LOW), int(FaultCode.STROKE_END_HIGH)
_F_INVALID, _F_ROW_LOST = int(OffsetFlags.OFFSET_INVALID), int(OffsetFlags.ROW_LOST)
_F_LOW_CONF, _F_NEUTRAL = int(OffsetFlags.LOW_CONFIDENCE), int(OffsetFlags.NEUTRAL)


@dataclass(frozen=True)
class WatchdogConfig:
    """Thresholds.

    Attributes:
        offset_timeout_s: longest gap between offset frames, s (default: 3 frames at 10 fps).
        min_confidence: below this confidence the offset is not acted on.
        max_offset_mm: a larger |offset| is taken as a perception failure, not a row (the paper's rig can shift
            only ±75 mm; a few hundred mm means a neighbouring row or a weed patch was picked up).
        stroke_min_mm, stroke_max_mm: the position sensor's usable range (cylinder extension), mm.
        end_margin_mm: the valve is not driven further into an end once within this of it, mm.
        sensor_range_margin_mm: a reading this far outside the stroke is a sensor fault, mm.
    """

    offset_timeout_s: float = 0.3
    min_confidence: float = 0.3
    max_offset_mm: float = 300.0
    stroke_min_mm: float = 0.0
    stroke_max_mm: float = 150.0
    end_margin_mm: float = 2.0
    sensor_range_margin_mm: float = 5.0


@dataclass(frozen=True)
class WatchdogEvent:
    """One change of the active faults: when, which, and the logged sentence."""

    time_s: float
    faults: FaultCode
    reason: str


@dataclass(frozen=True)
class Verdict:
    """The gate's decision for one period.

    Attributes:
        allow: sign of the command the valve may follow: ``+1`` extend only, ``-1`` retract only, ``0`` neither,
            ``2`` both (no restriction).
        faults: all active :class:`FaultCode` bits (including informational ones).
    """

    allow: int
    faults: FaultCode

    @property
    def neutral(self) -> bool:
        return self.allow == 0

    def gate(self, command: float) -> float:
        """``command`` if allowed, else 0 (neutral)."""
        if self.allow == 2 or (self.allow == 1 and command > 0) or (self.allow == -1 and command < 0):
            return command
        return 0.0


class Watchdog:
    """Tracks the latest offset and judges each control period; see the module docstring."""

    def __init__(self, config: WatchdogConfig | None = None, *, log_events: bool = True) -> None:
        self.config = config or WatchdogConfig()
        self.log_events = log_events  # False: keep events in .events only (the simulator runs hundreds of these)
        self.last_offset: OffsetMessage | None = None
        self.last_offset_time_s = -math.inf
        self.faults = FaultCode(0)
        self._bits = 0
        self.events: list[WatchdogEvent] = []
        self._clamped = False

    def on_offset(self, message: OffsetMessage, now_s: float) -> None:
        """Record a received offset frame (whatever its content: validity is judged in :meth:`check`)."""
        self.last_offset = message
        self.last_offset_time_s = now_s

    def offset_faults(self, now_s: float) -> FaultCode:
        """Faults of the latest offset alone (timeout, NaN, implausible, confidence, row lost, neutral request)."""
        return FaultCode(self.offset_fault_bits(now_s))

    def offset_fault_bits(self, now_s: float) -> int:
        # plain ints: this runs every control period, and IntFlag arithmetic is slow in CPython
        c = self.config
        msg = self.last_offset
        if msg is None or now_s - self.last_offset_time_s > c.offset_timeout_s:
            return _TIMEOUT
        flags = int(msg.flags)
        f = 0
        if not math.isfinite(msg.offset_mm) or flags & _F_INVALID or abs(msg.offset_mm) > c.max_offset_mm:
            f |= _INVALID
        if flags & _F_ROW_LOST:
            f |= _ROW_LOST
        if flags & _F_LOW_CONF or not msg.confidence >= c.min_confidence:
            f |= _LOW_CONF
        if flags & _F_NEUTRAL:
            f |= _NEUTRAL_REQ
        return f

    def note_clamped(self, clamped: bool) -> None:
        """The controller tells the watchdog whether it had to clamp the setpoint to the stroke this period."""
        self._clamped = clamped

    def check(self, now_s: float, position_mm: float) -> Verdict:
        """Judge this period from the offset state and the measured position (cylinder extension, mm)."""
        c = self.config
        f = self.offset_fault_bits(now_s)
        allow = 2
        if not math.isfinite(position_mm) or not (c.stroke_min_mm - c.sensor_range_margin_mm <= position_mm
                                                   <= c.stroke_max_mm + c.sensor_range_margin_mm):
            f |= _SENSOR
        else:
            if position_mm <= c.stroke_min_mm + c.end_margin_mm:
                f |= _END_LOW
                allow = 1
            if position_mm >= c.stroke_max_mm - c.end_margin_mm:
                f |= _END_HIGH
                allow = -1 if allow == 2 else 0
        if self._clamped:
            f |= _CLAMPED
        if f & _NEUTRAL_BITS:
            allow = 0
        if f != self._bits:
            faults = FaultCode(f)
            self._log_change(now_s, faults, position_mm)
            self.faults = faults
            self._bits = f
        return Verdict(allow=allow, faults=self.faults)

    def _log_change(self, now_s: float, new: FaultCode, position_mm: float) -> None:
        c = self.config
        added = new & ~self.faults
        cleared = self.faults & ~new
        words = []
        msg = self.last_offset
        for bit in FaultCode:
            if not added & bit:
                continue
            if bit == FaultCode.OFFSET_TIMEOUT:
                gap = now_s - self.last_offset_time_s
                words.append("no offset received yet" if msg is None else
                             f"no offset for {gap:.3f} s (timeout {c.offset_timeout_s:.3f} s)")
            elif bit == FaultCode.OFFSET_INVALID:
                words.append(f"invalid offset {msg.offset_mm if msg else math.nan:.1f} mm "
                             f"(NaN or beyond ±{c.max_offset_mm:.0f} mm)")
            elif bit == FaultCode.LOW_CONFIDENCE:
                words.append(f"low confidence {msg.confidence if msg else math.nan:.2f} (< {c.min_confidence:.2f})")
            elif bit == FaultCode.ROW_LOST:
                words.append("row lost")
            elif bit == FaultCode.NEUTRAL_REQUESTED:
                words.append("host requested neutral")
            elif bit == FaultCode.SENSOR_FAULT:
                words.append(f"position sensor reads {position_mm:.1f} mm (outside the stroke)")
            elif bit == FaultCode.STROKE_END_LOW:
                words.append(f"cylinder at the retracted end ({position_mm:.1f} mm): retract refused")
            elif bit == FaultCode.STROKE_END_HIGH:
                words.append(f"cylinder at the extended end ({position_mm:.1f} mm): extend refused")
            elif bit == FaultCode.SETPOINT_CLAMPED:
                words.append("offset asks for a position beyond the stroke: clamped to the end")
        neutral = bool(new & _NEUTRAL_FAULTS)
        if words:
            reason = ("valve neutral: " if neutral else "") + "; ".join(words)
        else:
            reason = f"cleared: {cleared.name}" + ("" if neutral else "; valve follows the controller again")
        if self.log_events:
            log.log(logging.WARNING if added else logging.INFO, "t=%.3f s: %s", now_s, reason)
        self.events.append(WatchdogEvent(time_s=now_s, faults=new, reason=reason))
