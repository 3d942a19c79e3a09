"""The valve controller's loop, in Python: what the STM32 runs, used by the simulator and as firmware reference.

One :meth:`CylinderController.tick` per control period (default 10 ms):

1. read the link: every :class:`~cropline.control.protocol.OffsetMessage` goes to the watchdog; one that may be
   acted on (finite, plausible, confident, row found) and is due (``apply_delay_s`` counted from reception)
   becomes the position setpoint ``centre − offset_mm``, clamped to the stroke minus the end margin;
2. read the position sensor;
3. the controller (PID or single-neuron PID, output in %) computes a command;
4. the watchdog judges the period; on a fault the valve goes neutral *this* period and the controller is reset
   (a stale integral must not act when the offsets come back);
5. the relay (or proportional) valve mapping turns the command into what the valve does, limited at the ends.

Setpoint sign: positive offset = implement right of the row, so the cylinder (extension moves the implement
right) must retract: ``setpoint_mm = stroke/2 − offset_mm``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

from cropline.control.nnpid import NnPidConfig, SingleNeuronPid
from cropline.control.pid import Pid, PidConfig
from cropline.control.protocol import FaultCode, Message, OffsetMessage, StatusMessage, ValveState
from cropline.control.valve import ProportionalConfig, ProportionalValveMapper, RelayConfig, RelayValveMapper
from cropline.control.watchdog import Verdict, Watchdog, WatchdogConfig


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the firmware needs to know.

    Attributes:
        period_s: control period (assumed 10 ms; the paper does not say).
        algorithm: ``"pid"`` or ``"nnpid"`` (the single neuron, output scaled to %).
        pid: PID gains etc. (units: % per mm; see :mod:`cropline.control.pid`).
        nnpid: single-neuron settings (error in mm, output fraction → ×100 %).
        valve: ``"relay"`` or ``"proportional"``.
        relay, proportional: the valve mappings.
        watchdog: the safety thresholds (its stroke range is the cylinder's).
    """

    period_s: float = 0.01
    algorithm: str = "pid"
    pid: PidConfig = field(default_factory=PidConfig)
    nnpid: NnPidConfig = field(default_factory=NnPidConfig)
    valve: str = "relay"
    relay: RelayConfig = field(default_factory=RelayConfig)
    proportional: ProportionalConfig = field(default_factory=ProportionalConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    def __post_init__(self) -> None:
        if self.algorithm not in ("pid", "nnpid"):
            raise ValueError(f"ControllerConfig.algorithm: {self.algorithm!r} is not 'pid' or 'nnpid'")
        if self.valve not in ("relay", "proportional"):
            raise ValueError(f"ControllerConfig.valve: {self.valve!r} is not 'relay' or 'proportional'")


@dataclass(frozen=True)
class TickResult:
    """What one period decided.

    Attributes:
        valve_command: −1..1 at the valve (relay: −1, 0 or 1).
        setpoint_mm: cylinder position aimed at (NaN before the first usable offset).
        verdict: the watchdog's verdict.
        applied_seq: ``seq`` of an offset that became the setpoint this period (None: no new one).
    """

    valve_command: float
    setpoint_mm: float
    verdict: Verdict
    applied_seq: int | None


class CylinderController:
    """The position loop of the first paper's rig (or any actuator reporting a position in mm)."""

    def __init__(self, config: ControllerConfig | None = None, *, log_events: bool = True) -> None:
        self.config = config or ControllerConfig()
        c = self.config
        self.watchdog = Watchdog(c.watchdog, log_events=log_events)
        self.pid = Pid(c.pid, c.period_s)
        self.nnpid = SingleNeuronPid(c.nnpid)
        self.relay = RelayValveMapper(c.relay)
        self.proportional = ProportionalValveMapper(c.proportional)
        self.setpoint_mm = math.nan
        self.ack_seq = 0
        self._pending: deque[tuple[float, OffsetMessage]] = deque()
        self._was_neutral = True
        self._status_seq = 0
        self.last = TickResult(0.0, math.nan, Verdict(0, FaultCode.OFFSET_TIMEOUT), None)

    @property
    def centre_mm(self) -> float:
        w = self.config.watchdog
        return (w.stroke_min_mm + w.stroke_max_mm) / 2

    def receive(self, messages: Iterable[Message], now_s: float) -> None:
        """Hand over what the link delivered this period (non-offset messages are ignored)."""
        for msg in messages:
            if isinstance(msg, OffsetMessage):
                self._pending.append((now_s + max(msg.apply_delay_s, 0.0), msg))

    def _apply_due(self, now_s: float) -> int | None:
        applied = None
        w = self.config.watchdog
        while self._pending and self._pending[0][0] <= now_s + 1e-12:
            _, msg = self._pending.popleft()
            self.watchdog.on_offset(msg, now_s)
            if self.watchdog.offset_fault_bits(now_s):
                continue
            lo, hi = w.stroke_min_mm + w.end_margin_mm, w.stroke_max_mm - w.end_margin_mm
            want = self.centre_mm - msg.offset_mm
            self.setpoint_mm = min(max(want, lo), hi)
            self.watchdog.note_clamped(want != self.setpoint_mm)
            self.ack_seq = msg.seq
            applied = msg.seq
        return applied

    def tick(self, now_s: float, position_mm: float) -> TickResult:
        """One control period at time ``now_s`` with the sensor reading ``position_mm``."""
        c = self.config
        applied = self._apply_due(now_s)
        verdict = self.watchdog.check(now_s, position_mm)
        if verdict.neutral or not math.isfinite(self.setpoint_mm):
            if not self._was_neutral:
                self.pid.reset()
                self.nnpid.reset()
            self._was_neutral = True
            self.relay.force_neutral(now_s)
            self.last = TickResult(0.0, self.setpoint_mm, verdict, applied)
            return self.last
        self._was_neutral = False
        if c.algorithm == "pid":
            command_pct = self.pid.update(self.setpoint_mm, position_mm)
        else:
            command_pct = 100.0 * self.nnpid.update(self.setpoint_mm, position_mm)
        if c.valve == "relay":
            state = self.relay.update(command_pct, now_s)
            command = verdict.gate(float(state))
            if command == 0.0 and state != ValveState.NEUTRAL:
                self.relay.force_neutral(now_s)
        else:
            command = verdict.gate(self.proportional.update(command_pct, now_s))
        self.last = TickResult(command, self.setpoint_mm, verdict, applied)
        return self.last

    def status(self, now_s: float, position_mm: float) -> StatusMessage:
        """The status frame to send back to the host."""
        self._status_seq = (self._status_seq + 1) % 2**32
        cmd = self.last.valve_command
        return StatusMessage(seq=self._status_seq, ack_seq=self.ack_seq, timestamp_s=max(now_s, 0.0),
                             position_mm=position_mm, setpoint_mm=self.setpoint_mm, valve_command=cmd,
                             valve_state=ValveState(int(math.copysign(1, cmd)) if cmd else 0),
                             faults=self.last.verdict.faults)
