"""Hand each frame's filtered offset to the hydraulic controller over a :mod:`cropline.control` transport.

Two ways to time it:

* default — the offset is the fitted row extended to the implement (straight rows), so it is valid *now* and goes
  out with ``apply_delay_s = 0``;
* ``delay_compensation`` — the offset is taken where the camera sees the row best, at the view centre ``D`` ahead of
  the implement, and goes out with the paper's Eq. 12 wait ``T_w = D/V − T_s`` (``T_s`` the frame's measured
  processing time) so the controller applies it when the implement reaches that ground. This is right for rows
  that bend or for a tractor that wanders, where extending a straight line would be wrong. The offset at the view
  centre follows the rows' curve when the filter tracks one (``FilterOutput.curvature_1pm``):
  ``d + D·tan ψ − ½·κ·D²``.

Fail-safe: calling a :class:`HandOff` never raises (short of ``KeyboardInterrupt``). A value the wire cannot carry
(NaN/inf confidence, a negative or huge speed, a NaN time, an offset beyond ±2 km, an apply delay beyond 65.5 s…)
goes out in a frame flagged ``INVALID_VALUE | LOW_CONFIDENCE`` — "do not act" — with the value replaced (see
:func:`cropline.control.protocol.safe_offset_message`), and is counted (``invalid_values``, ``last_invalid_reason``).
A link error (``False`` from the transport, or any exception from it) drops the frame, is counted, and the next
frame first tries to reconnect — at once, then at most every ``reconnect_interval_s``. :meth:`HandOff.stats` has
every counter for the run's summary.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
import time
from collections import Counter
from dataclasses import dataclass, field

from cropline.control.delay import actuation_delay_s
from cropline.control.protocol import OffsetFlags, OffsetMessage, encode, safe_offset_message
from cropline.control.transport import Transport
from cropline.offset.pipeline import FrameResult

log = logging.getLogger(__name__)

#: What goes out when a frame cannot be built at all: no offset, do not act.
_FALLBACK_FLAGS = OffsetFlags.ROW_LOST | OffsetFlags.LOW_CONFIDENCE | OffsetFlags.INVALID_VALUE


def _finite(value: object) -> bool:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError, OverflowError):
        return False


#: The hand-off's defaults: below this confidence, or above this stated offset error (1σ, mm), do not act.
MIN_CONFIDENCE = 0.2
MAX_OFFSET_STD_MM = 25.0


def acts_on(state: str, confidence: float, offset_std_mm: float, min_confidence: float = MIN_CONFIDENCE,
            max_offset_std_mm: float = MAX_OFFSET_STD_MM) -> bool:
    """Whether a filtered frame may be acted on: tracking (not coasting), at least ``min_confidence``, and a stated
    offset error of at most ``max_offset_std_mm``. NaN fails both tests: a number that is not there is not
    trusted. The one definition for :class:`HandOff` and for the benchmarks that count acted-on frames."""
    try:
        return bool(state == "tracking" and confidence >= min_confidence and offset_std_mm <= max_offset_std_mm)
    except (TypeError, ValueError):  # not a number at all: not trusted either
        return False


@dataclass
class HandOff:
    """Callable per frame (``run_offset(send=HandOff(...))``); returns whether the frame left on the link.

    Attributes:
        transport: an open link (``open_transport("udp:127.0.0.1:5005")``).
        speed_mps: forward speed (``None``: unknown; delay compensation then falls back to "now").
        min_confidence: below this the frame goes out flagged ``LOW_CONFIDENCE`` (the controller holds).
        max_offset_std_mm: a frame whose stated offset error (1σ, ``FilterOutput.offset_std_mm``) is above this
            (or not a number) goes out flagged ``LOW_CONFIDENCE`` as well: at 25 mm, 2σ fills the 50 mm that a
            weeder's tools keep from the row. Confidence measures the evidence behind a fit (plants, rows, their
            contrast), not how far the offset may be off: on the look sweep a curved first frame went out at
            confidence 0.8 and a stated 58 mm, 124 mm off. See :func:`acts_on`.
        delay_compensation: see the module docstring.
        view_lookahead_mm: ``D``, implement → view-centre distance along the tractor (used with delay compensation).
        implement_xy_tractor_mm: the implement's reference point.
        reconnect_interval_s: after a failed send, the next frame tries to reconnect; later tries are at most this
            often.

    Counters (see :meth:`stats`): ``frames``, ``sent``, ``dropped``, ``send_errors``, ``encode_errors``,
    ``do_not_act``, ``invalid_values`` (+ ``invalid_fields``, ``last_invalid_reason``), ``reconnect_attempts``,
    ``reconnects``, ``last_error``.
    """

    transport: Transport
    speed_mps: float | None = None
    min_confidence: float = MIN_CONFIDENCE
    max_offset_std_mm: float = MAX_OFFSET_STD_MM
    delay_compensation: bool = False
    view_lookahead_mm: float = 0.0
    implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)
    seq: int = 0
    reconnect_interval_s: float = 0.5
    frames: int = field(default=0, init=False)
    sent: int = field(default=0, init=False)
    dropped: int = field(default=0, init=False)
    send_errors: int = field(default=0, init=False)
    encode_errors: int = field(default=0, init=False)
    do_not_act: int = field(default=0, init=False)
    invalid_values: int = field(default=0, init=False)
    invalid_fields: Counter = field(default_factory=Counter, init=False)
    last_invalid_reason: str = field(default="", init=False)
    reconnect_attempts: int = field(default=0, init=False)
    reconnects: int = field(default=0, init=False)
    last_error: str = field(default="", init=False)
    _link_down: bool = field(default=False, init=False, repr=False)
    _next_reconnect_s: float = field(default=0.0, init=False, repr=False)

    def _next_seq(self) -> int:
        try:
            seq = int(self.seq) % 2**32
        except (TypeError, ValueError, OverflowError):
            seq = 0
        self.seq = seq + 1
        return seq

    def _invalid(self, reasons: list[str]) -> None:
        self.invalid_values += 1
        self.last_invalid_reason = "; ".join(reasons)
        for reason in reasons:
            name = reason.split("=", 1)[0]
            first = name not in self.invalid_fields
            self.invalid_fields[name] += 1
            (log.warning if first else log.debug)("hand-off: %s; the frame goes out flagged do-not-act", reason)

    def message(self, result: FrameResult) -> OffsetMessage:
        """The frame for ``result``: always encodable; flagged do-not-act where it must not be acted on."""
        out = result.output
        flags = OffsetFlags(0)
        reasons: list[str] = []
        offset, heading, wait = out.offset_mm, out.heading_deg, 0.0
        confidence = out.confidence
        if out.state == "lost" or not _finite(offset):
            flags |= OffsetFlags.ROW_LOST
        elif not acts_on(out.state, confidence, getattr(out, "offset_std_mm", math.nan), self.min_confidence,
                         self.max_offset_std_mm):
            flags |= OffsetFlags.LOW_CONFIDENCE
        speed = math.nan if self.speed_mps is None else self.speed_mps
        if self.delay_compensation and not flags & OffsetFlags.ROW_LOST and self.speed_mps:
            if self.view_lookahead_mm:
                if _finite(heading):
                    # the row's offset at the view centre, D ahead of the implement: d + D·tan(heading) − ½κD²
                    d_mm = self.view_lookahead_mm
                    offset = offset + d_mm * math.tan(math.radians(heading))
                    kappa = getattr(out, "curvature_1pm", math.nan)
                    if _finite(kappa):
                        offset -= 0.5 * kappa / 1000.0 * d_mm * d_mm
                else:
                    flags |= OffsetFlags.LOW_CONFIDENCE
                    reasons.append("heading_deg=nan cannot shift the offset to the view centre (delay compensation)")
            try:
                latency_s = sum(result.latency_ms.values()) / 1000.0
                wait = actuation_delay_s(self.view_lookahead_mm, self.speed_mps, latency_s).wait_s
            except (TypeError, ValueError, AttributeError) as exc:
                reasons.append(f"apply_delay_s cannot be computed ({exc})")
                wait = 0.0
            # a wait beyond the wire's 65.534 s (a near-stopped tractor: inf) is flagged do-not-act and clamped
        msg, invalid = safe_offset_message(offset_mm=offset, heading_deg=heading, confidence=confidence,
                                           speed_mps=speed, seq=self._next_seq(), timestamp_s=result.time_s,
                                           flags=flags, apply_delay_s=wait)
        reasons += invalid
        if reasons:
            if not invalid:  # a reason from here, not from the encoder's ranges: flag it the same way
                msg = dataclasses.replace(msg, flags=msg.flags | OffsetFlags.INVALID_VALUE | OffsetFlags.LOW_CONFIDENCE)
            self._invalid(reasons)
        return msg

    def _fallback(self, result: object, reason: str) -> OffsetMessage:
        self._invalid([f"frame={reason}"])
        t = getattr(result, "time_s", 0.0)
        t = float(t) if _finite(t) and 0 <= float(t) <= 1e13 else 0.0
        return OffsetMessage(offset_mm=math.nan, heading_deg=math.nan, confidence=0.0, speed_mps=math.nan,
                             seq=self._next_seq(), timestamp_s=t, flags=_FALLBACK_FLAGS)

    def _maybe_reconnect(self) -> None:
        if not self._link_down:
            return
        now = time.monotonic()
        if now < self._next_reconnect_s:
            return
        self._next_reconnect_s = now + self.reconnect_interval_s
        self.reconnect_attempts += 1
        try:
            reconnect = getattr(self.transport, "reconnect", None)
            up = bool(reconnect()) if callable(reconnect) else True
        except Exception as exc:  # noqa: BLE001 - a link that fails to come back must not stop the run
            self.last_error = f"reconnect: {type(exc).__name__}: {exc}"
            up = False
        if up:
            self.reconnects += 1
            self._link_down = False

    def __call__(self, result: FrameResult) -> bool:
        """Build, encode and send the frame for ``result``; never raises. True when it left on the link."""
        self.frames += 1
        try:
            msg = self.message(result)
        except Exception as exc:  # noqa: BLE001 - a result the hand-off cannot read still yields a hold frame
            msg = self._fallback(result, f"{type(exc).__name__}: {exc}")
        try:
            frame = encode(msg)
        except Exception as exc:  # noqa: BLE001 - safe_offset_message should make this unreachable
            self.encode_errors += 1
            self.last_error = f"encode: {exc}"
            msg = self._fallback(result, f"could not be encoded ({exc})")
            frame = encode(msg)
        if msg.holds:
            self.do_not_act += 1
        self._maybe_reconnect()
        try:
            send_frame = getattr(self.transport, "send_frame", None)
            ok = bool(send_frame(frame) if callable(send_frame) else self.transport.send(msg))
            if not ok:
                stats = getattr(self.transport, "stats", None)
                self.last_error = getattr(stats, "last_error", "") or "link down"
        except Exception as exc:  # noqa: BLE001 - OSError, a serial disconnect, anything: the run goes on
            self.send_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            ok = False
        if ok:
            self.sent += 1
        else:
            self.dropped += 1
            if not self._link_down:  # first failure: the next frame tries to reconnect at once
                self._link_down = True
                self._next_reconnect_s = 0.0
                log.warning("hand-off: frame not sent (%s); reconnecting on the next frame", self.last_error)
        return ok

    def stats(self) -> dict:
        """Link and encoding statistics for the run's summary (plain JSON-able values).

        Keys: ``frames`` (calls), ``sent``, ``dropped`` (not sent: link down, write failed or raised),
        ``send_errors`` (sends that raised, part of ``dropped``), ``reconnect_attempts``, ``reconnects``
        (successful), ``do_not_act`` (frames flagged ROW_LOST / LOW_CONFIDENCE / OFFSET_INVALID / NEUTRAL /
        INVALID_VALUE), ``invalid_values`` (frames with a replaced value), ``invalid_fields`` (per field),
        ``last_invalid_reason``, ``encode_errors`` (should stay 0), ``last_error``, ``link`` (the transport's spec)
        and ``transport`` (its own counters, when it has them).
        """
        out = {
            "frames": self.frames, "sent": self.sent, "dropped": self.dropped, "send_errors": self.send_errors,
            "reconnect_attempts": self.reconnect_attempts, "reconnects": self.reconnects,
            "do_not_act": self.do_not_act, "invalid_values": self.invalid_values,
            "invalid_fields": dict(self.invalid_fields), "last_invalid_reason": self.last_invalid_reason,
            "encode_errors": self.encode_errors, "last_error": self.last_error,
            "link": str(getattr(self.transport, "spec", "") or type(self.transport).__name__),
        }
        t = getattr(self.transport, "stats", None)
        if t is not None and not callable(t):
            out["transport"] = {k: getattr(t, k) for k in ("sent", "dropped", "received", "disconnects", "reconnects",
                                                           "last_error") if hasattr(t, k)}
        return out
