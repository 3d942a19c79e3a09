"""From a controller output (percent) to what the valve can do.

The first paper drives a 3-position 4-way solenoid valve through relays: the spool is either retract, neutral or
extend, so a PID output has to be turned into on/off decisions. :class:`RelayValveMapper` does that with

- a deadband with hysteresis: switch on above ``on_pct``, back to neutral below ``off_pct`` (< ``on_pct``), so
  sensor noise around the target does not click the relays;
- a minimum pulse: a solenoid needs tens of milliseconds to shift the spool, so a shorter pulse moves nothing
  but wears the relay; once on, the valve stays on for at least ``min_pulse_s``;
- a minimum neutral time before reversing (``min_neutral_s``), which protects the relays and the hoses from
  direct extend↔retract slams;
- optional pulse-width modulation inside ``pwm_full_pct``: the duty cycle over ``pwm_period_s`` grows with the
  command, which makes the relay valve behave roughly proportionally near the target.

:class:`ProportionalValveMapper` is for the second paper's electro-hydraulic proportional valve: a spool fraction
in [−1, 1] with optional compensation of the spool's overlap (deadzone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cropline.control.protocol import ValveState


@dataclass(frozen=True)
class RelayConfig:
    """Relay valve mapping.

    Attributes:
        on_pct: |command| above which the valve opens, % (the deadband).
        off_pct: |command| below which an open valve closes, % (≤ ``on_pct``; the gap is the hysteresis).
        min_pulse_s: shortest time the valve stays open once opened, s.
        min_neutral_s: shortest time in neutral between opposite directions, s.
        pwm_full_pct: above this |command| the valve is fully on; between ``on_pct`` and this it is pulsed with
            a duty cycle rising linearly from ``min_pulse_s/pwm_period_s`` to 1. ``None``: no PWM (plain on/off).
        pwm_period_s: PWM period, s.
    """

    on_pct: float = 10.0
    off_pct: float = 10.0
    min_pulse_s: float = 0.0
    min_neutral_s: float = 0.0
    pwm_full_pct: float | None = None
    pwm_period_s: float = 0.1

    def __post_init__(self) -> None:
        if not 0 <= self.off_pct <= self.on_pct:
            raise ValueError(f"RelayConfig: need 0 <= off_pct <= on_pct, got off {self.off_pct}, on {self.on_pct}")
        if self.pwm_full_pct is not None and self.pwm_full_pct <= self.on_pct:
            raise ValueError("RelayConfig: pwm_full_pct must be above on_pct")


class RelayValveMapper:
    """Stateful map from command % to :class:`~cropline.control.protocol.ValveState`; call once per period."""

    def __init__(self, config: RelayConfig | None = None) -> None:
        self.config = config or RelayConfig()
        self.reset()

    def reset(self) -> None:
        self.state = ValveState.NEUTRAL
        self._since_s = -math.inf  # when the current state began
        self._last_dir = ValveState.NEUTRAL  # direction of the last pulse
        self._pwm_start_s = -math.inf
        self._pulse_end_s = -math.inf

    def force_neutral(self, now_s: float) -> ValveState:
        """Neutral now, whatever the minimum pulse says (the watchdog's path)."""
        return self._set(ValveState.NEUTRAL, now_s)

    def _duty(self, mag: float) -> float:
        c = self.config
        min_duty = min(c.min_pulse_s / c.pwm_period_s, 1.0)
        return min_duty + (1 - min_duty) * (mag - c.on_pct) / (c.pwm_full_pct - c.on_pct)

    def update(self, command_pct: float, now_s: float) -> ValveState:
        c = self.config
        eps = 1e-9
        mag = abs(command_pct)
        want_dir = ValveState.EXTEND if command_pct > 0 else ValveState.RETRACT
        held = now_s - self._since_s
        pwm = c.pwm_full_pct is not None
        if self.state != ValveState.NEUTRAL:
            if held < c.min_pulse_s - eps:
                return self.state
            if self.state == want_dir and mag >= c.off_pct:
                if not pwm or mag >= c.pwm_full_pct:
                    self._pulse_end_s = math.inf
                    return self.state
                if self._pulse_end_s == math.inf:  # fell from full-on into the PWM band: start its off-time now
                    self._pwm_start_s = now_s - self._duty(mag) * c.pwm_period_s
                    self._pulse_end_s = now_s
                if now_s < self._pulse_end_s - eps:
                    return self.state
            return self._set(ValveState.NEUTRAL, now_s)
        if mag < c.on_pct:
            return self.state
        if self._last_dir not in (want_dir, ValveState.NEUTRAL) and held < c.min_neutral_s - eps:
            return self.state
        if pwm and mag < c.pwm_full_pct:
            if now_s < self._pwm_start_s + c.pwm_period_s - eps:
                return self.state  # wait for the next PWM period
            self._pwm_start_s = now_s
            self._pulse_end_s = now_s + self._duty(mag) * c.pwm_period_s
        else:
            self._pulse_end_s = math.inf
        return self._set(want_dir, now_s)

    def _set(self, state: ValveState, now_s: float) -> ValveState:
        if state != self.state:
            if self.state != ValveState.NEUTRAL:
                self._last_dir = self.state
            self.state = state
            self._since_s = now_s
        return self.state


@dataclass(frozen=True)
class ProportionalConfig:
    """Proportional valve mapping.

    Attributes:
        deadzone_compensation: added to |command| (as a spool fraction) when |command| > ``threshold`` to jump
            over the spool's overlap; 0 disables it.
        threshold_pct: below this |command| the spool is centred, %.
    """

    deadzone_compensation: float = 0.0
    threshold_pct: float = 0.5


class ProportionalValveMapper:
    """Command % → spool fraction in [−1, 1]."""

    def __init__(self, config: ProportionalConfig | None = None) -> None:
        self.config = config or ProportionalConfig()

    def update(self, command_pct: float, now_s: float = 0.0) -> float:
        c = self.config
        if abs(command_pct) < c.threshold_pct:
            return 0.0
        frac = command_pct / 100.0
        frac += math.copysign(c.deadzone_compensation, frac)
        return max(-1.0, min(1.0, frac))
